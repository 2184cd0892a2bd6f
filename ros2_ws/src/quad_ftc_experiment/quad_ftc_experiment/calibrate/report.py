"""``<out>/report.md`` of a calibration and its figures: the fitted values, the residuals, the
fitted against the recorded signals, the convergence."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from quad_ftc_experiment.analysis.plotting import pyplot

WINDOW_S = 2.0  # the span of the fitted-against-recorded figure [s]


def _fitted(fit, plant_values: dict) -> dict:
    """The fitted model's predictions over the flight (shooting horizons, rotor chain)."""
    if fit.objective is None:
        return {}
    problem = fit.objective.problem
    pred = problem.predictions(plant_values)
    index = pred['starts'][:, None] + np.arange(1, problem.horizon + 1)[None, :]
    return {
        'index': index.ravel(),
        'omega': pred['omega'].reshape(-1, 3),
        'reference': problem.reference_omega,
        'rotor_thrust': pred['rotor_thrust'],
    }


def figure_convergence(fit, out: Path) -> str | None:
    if not fit.history:
        return None
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for integer in fit.history[0]:
        best = [row[integer][0] for row in fit.history if integer in row]
        label = 'cost' if integer is None else f'command_delay_steps = {integer}'
        ax.semilogy(np.arange(1, len(best) + 1), best, label=label)
    return save_convergence(fig, ax, 'best prediction-error cost', out)


def save_convergence(fig, ax, ylabel: str, out: Path) -> str:
    """The convergence figure's axes, legend and file (``convergence.png``) for both modes."""
    plt = pyplot()
    ax.set_xlabel('CMA-ES generation')
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8)
    ax.grid(True, which='both', alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / 'convergence.png', dpi=110)
    plt.close(fig)
    return 'convergence.png'


def figure_residuals(fit, fitted: dict, out: Path) -> str | None:
    if not fitted:
        return None
    plt = pyplot()
    t = fit.flight.t[fitted['index']]
    e = fitted['omega'] - fitted['reference'][fitted['index']]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5), gridspec_kw={'width_ratios': [3, 1]})
    for axis, name in enumerate(('x', 'y', 'z')):
        axes[0].plot(t, e[:, axis], lw=0.5, label=f'omega_{name}')
        axes[1].hist(e[:, axis], bins=60, histtype='step', label=f'omega_{name}')
    axes[0].set_xlabel('t [s]')
    axes[0].set_ylabel('predicted - recorded rate [rad/s]')
    axes[0].legend(fontsize=8)
    axes[1].set_xlabel('residual [rad/s]')
    fig.tight_layout()
    fig.savefig(out / 'residuals.png', dpi=110)
    plt.close(fig)
    return 'residuals.png'


def _busiest_window(flight) -> tuple[float, float]:
    """The WINDOW_S span where the commands vary most (the excitation)."""
    n = max(int(WINDOW_S * flight.control_rate), 1)
    activity = np.abs(np.diff(flight.cmd, axis=0)).sum(axis=1)
    if len(activity) <= n:
        return float(flight.t[0]), float(flight.t[-1])
    sums = np.convolve(activity, np.ones(n), mode='valid')
    k = int(np.argmax(sums))
    return float(flight.t[k]), float(flight.t[min(k + n, len(flight.t) - 1)])


def figure_signals(fit, fitted: dict, out: Path) -> str | None:
    if not fitted:
        return None
    plt = pyplot()
    flight = fit.flight
    t0, t1 = _busiest_window(flight)
    rows = 2 if flight.rotor_thrust is not None else 1
    fig, axes = plt.subplots(rows, 1, figsize=(9, 3.2 * rows), squeeze=False)
    t_pred = flight.t[fitted['index']]
    keep = (t_pred >= t0) & (t_pred <= t1)
    seen = (flight.t >= t0) & (flight.t <= t1)
    ax = axes[0, 0]
    for axis, name in enumerate(('x', 'y', 'z')):
        ax.plot(flight.t[seen], fitted['reference'][seen, axis], lw=1.2, label=f'recorded {name}')
        ax.plot(t_pred[keep], fitted['omega'][keep, axis], '.', ms=1.5, label=f'fitted {name}')
    ax.set_ylabel('body rate [rad/s]')
    ax.legend(fontsize=7, ncol=3)
    if rows == 2:
        ax = axes[1, 0]
        for rotor in range(4):
            ax.plot(flight.t[seen], flight.rotor_thrust[seen, rotor], lw=1.2)
            ax.plot(flight.t[seen], fitted['rotor_thrust'][seen, rotor], '--', lw=0.8)
        ax.set_ylabel('rotor thrust [N] (recorded solid, fitted dashed)')
    axes[-1, 0].set_xlabel('t [s]')
    fig.tight_layout()
    fig.savefig(out / 'signals.png', dpi=110)
    plt.close(fig)
    return 'signals.png'


def _number(x) -> str:
    return '-' if x is None else f'{x:.4g}'


def _value_lines(doc: dict) -> list[str]:
    lines = [
        '| parameter | value | uncertainty (1 sd) | unit | method | bounds | start |',
        '|---|---|---|---|---|---|---|',
    ]
    for label, p in doc['parameters'].items():
        sd = 'exact' if p['uncertainty_method'].startswith('exact') else _number(p['uncertainty'])
        lines.append(
            f'| `{label}` | {p["value"]:.6g} | {sd} | {p["unit"]} | {p["method"].split(":")[0]} '
            f'| [{p["bounds"][0]:g}, {p["bounds"][1]:g}] | {p["start"]:g} |'
        )
    return lines


def write_report(out: Path, fit, doc: dict, plant_values: dict) -> Path:
    fitted = _fitted(fit, plant_values)
    figures = [
        ('Convergence', figure_convergence(fit, out)),
        ('Residuals of the shooting horizons at the fit', figure_residuals(fit, fitted, out)),
        ('Fitted against recorded', figure_signals(fit, fitted, out)),
    ]
    lines = [
        f'# Plant calibration of {fit.flight.path}',
        '',
        f'Topics used: {", ".join(doc["topics_used"])}; the horizons start from and are compared '
        f'with the rate of `{doc["reference_rate"]}`; horizon {doc["horizon_steps"]} control '
        f'steps. Engine: {doc["engine"] or "-"}; {doc["evaluations"]} cost evaluations in '
        f'{doc["generations"]} CMA-ES generations. Cost {_number(doc["start_cost"])} at the '
        f'start, {_number(doc["cost"])} at the fit.',
        '',
        *_value_lines(doc),
        '',
        'Uncertainty: shooting parameters from the cluster-robust (sandwich) Gauss-Newton '
        'covariance at the minimum (the horizons as clusters); the delay exact (its profile '
        'below); the sensor parameters from the standard error of their statistic.',
        '',
    ]
    if doc['delay_profile']:
        ratio = doc['delay_likelihood_ratio']
        lines += [
            '| command_delay_steps | cost after its fit | G ln(cost / lowest cost) |',
            '|---|---|---|',
        ]
        lines += [f'| {k} | {v:.6g} | {ratio[k]:.4g} |' for k, v in doc['delay_profile'].items()]
        lines += [
            '',
            'G ln(cost ratio), G the number of horizons: twice the log-likelihood ratio of the '
            'delay values for Gaussian residuals counting one independent residual per horizon '
            '(the residuals within a horizon are correlated: a conservative count); above about '
            '10 a value is ruled out.',
            '',
        ]
    for name, how in doc['statistics_methods'].items():
        lines.append(f'- `{name}`: {how}')
    lines.append('')
    for title, name in figures:
        if name:
            lines += [f'## {title}', '', f'![{title}]({name})', '']
    lines += ['The overlay: `plant_fit.yaml`; every number: `fit.json`.', '']
    path = out / 'report.md'
    path.write_text('\n'.join(lines))
    return path
