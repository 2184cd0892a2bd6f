"""Analyse recorded runs: the paper's Table 1 and Figs. 3-14 from rosbag2 bags.

Usage::

    scripts/analyze_bag.py BAG [BAG ...] [--out DIR] [--band 1.0] [--horizon 10]

``BAG`` is a bag directory (``<run>/<controller>/bag``), a ``.mcap`` file, or a run directory
holding ``<controller>/bag`` sub-directories. Writes into ``DIR`` (default: the common run
directory of the bags, else ``./analysis``):

* ``report.md``: Table 1 for each controller beside the paper's numbers, with the fault times read
  from the bag's ``fault/schedule`` and the metric definitions; recording statistics;
* ``metrics.json``: the same numbers, machine-readable;
* ``fig_<controller>_<what>.png`` for Figs. 3-10 (and 11-14 for SMC) and
  ``fig_overlay_<what>.png`` SMC-vs-IIFC overlays.

Table 1 is computed from the ground truth: the plant's true attitude (``ground_truth/odometry``)
against the controller's q_d, e = q_d^-1 (x) q_true (eq. 12). Beside it, labelled, the same rows
from what the controller measured (``control/attitude_error``, its e_q of eq. 12, which carries the
IMU's noise and bias). A bag without ground truth gets the measured table only, and the report says
so. The definitions of every row (``metrics.definitions``) are printed in the report.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys

import numpy as np

from quad_ftc_experiment.analysis import metrics
from quad_ftc_experiment.analysis.plotting import pyplot
from quad_ftc_experiment.bags.reader import Run, load_run, sequence_gaps
from quad_ftc_experiment.bags.run_info import SEQUENCE_GAPS_KEY, custom_data

# Run names of the shipped scenarios (scenarios/paper.yaml); other names are shown as they are.
CONTROLLER_LABEL = {
    'iifc': 'IIFC, held-thrust observer',
    'smc': 'standard SMC',
    'iifc_control_law': 'IIFC, observer as printed (beta through the control law)',
}
# Fixed colours (and a dash for the second observer, which often lies on top of the first) for the
# shipped run names, so a controller looks the same in every panel and every report.
_RUN_COLOR = {'iifc': 'tab:blue', 'iifc_control_law': 'tab:orange', 'smc': 'tab:red'}
_RUN_STYLE = {'iifc_control_law': (0, (4, 2))}
_PALETTE = (
    'tab:blue',
    'tab:red',
    'tab:green',
    'tab:cyan',
    'tab:orange',
    'tab:olive',
    'tab:purple',
    'tab:brown',
    'tab:pink',
    'tab:gray',
)
_COLOR_OF: dict = {}


def _base(key: str) -> str:
    """Run name of a run key: ``iifc`` for ``iifc`` and for ``iifc-rig`` (a scenario variant)."""
    return key.split('-', 1)[0]


def _label(key: str) -> str:
    base, _, variant = key.partition('-')
    label = CONTROLLER_LABEL.get(base, base)
    return f'{label} [{variant}]' if variant else label


def _color(key: str, default=None):
    """One colour per run key, in the order the report's runs come (:func:`all_figures` sets
    them)."""
    if key not in _COLOR_OF:
        _COLOR_OF[key] = _PALETTE[len(_COLOR_OF) % len(_PALETTE)]
    return _COLOR_OF[key]


# -- finding bags ---------------------------------------------------------------------------------
def find_bags(paths) -> list[Path]:
    """Expand run directories into their ``<controller>/bag`` bags; keep bag dirs and files."""
    out = []
    for p in map(Path, paths):
        if p.is_file() or (p / 'metadata.yaml').exists() or any(p.glob('*.mcap')):
            out.append(p)
            continue
        subs = (
            sorted(q.parent for q in p.glob('*/bag/*.mcap'))
            or sorted(q.parent for q in p.glob('*/*/bag/*.mcap'))
            or sorted(q.parent for q in p.glob('*/*.mcap'))
        )
        if not subs:
            raise FileNotFoundError(f'{p}: not a bag and no <controller>/bag inside')
        out.extend(_in_run_order(p, subs))
    return out


def _in_run_order(run_dir: Path, bags: list[Path]) -> list[Path]:
    """The launcher's run order (``summary.json``: the scenario's variants and controllers as
    listed) when the directory has one, so the report's columns read as the scenario does; bags it
    does not name follow in path order."""
    try:
        runs = json.loads((run_dir / 'summary.json').read_text())['runs']
        rank = {
            (run_dir / (r['variant'] or '') / r['controller'] / 'bag').resolve(): k
            for k, r in enumerate(runs)
        }
    except (OSError, ValueError, KeyError, TypeError):
        return bags
    return sorted(bags, key=lambda b: (rank.get(b.resolve(), len(rank)), str(b)))


def _variant_of(run: Run, bag: Path) -> str | None:
    """The scenario variant of a run: from the bag's run configuration, else the launcher's
    directory layout ``<out>/<variant>/<controller>/bag`` (with ``<out>/summary.json``)."""
    info = run.run_info
    if info is not None:
        return info.get('variant')
    b = bag if bag.is_dir() else bag.parent
    if b.name == 'bag' and (b.parent.parent.parent / 'summary.json').exists():
        return b.parent.parent.name
    return None


def default_out(bags: list[Path]) -> Path:
    runs = set()
    for b in bags:
        b = b if b.is_dir() else b.parent
        runs.add(b.parent.parent if b.name == 'bag' else b.parent)
    return runs.pop() if len(runs) == 1 else Path('analysis')


# -- per-run analysis -----------------------------------------------------------------------------
def desired_attitude(run: Run, t) -> list | np.ndarray:
    """q_d (wxyz) of the run's controller at the times ``t`` [s], from the bag's run
    configuration (:func:`quad_ftc_experiment.analysis.metrics.desired_attitudes_wxyz`: one q_d,
    or one per sample for a moving reference), else the paper's [1 0 0 0]."""
    info = run.run_info or {}
    return metrics.desired_attitudes_wxyz((info.get('parameters') or {}).get('controller'), t)


TRUTH_SOURCE = (
    "ground truth: ground_truth/odometry (the plant's true attitude) against q_d, e = q_d^-1 (x) q"
)
MEASURED_SOURCE = "measured: control/attitude_error (the controller's e_q of eq. 12, from the IMU)"


def attitude_errors(run: Run) -> dict:
    """``{'truth': (t, e_q_wxyz), 'measured': (t, e_q_wxyz)}``, each present when the bag has its
    topic."""
    out = {}
    tr = run.truth
    if len(tr):
        q_d = desired_attitude(run, tr.t)
        out['truth'] = (tr.t, metrics.error_quaternion_wxyz(tr.q_wxyz, q_d))
    ae = run.attitude_error
    if len(ae):
        out['measured'] = (ae.t, ae.e_q_wxyz)
    return out


def previous_value(t_src, v_src, t_query):
    """Sample-and-hold lookup of v_src(t_src) at t_query (nan before the first sample)."""
    t_src = np.asarray(t_src)
    v_src = np.asarray(v_src, dtype=float)
    if len(t_src) == 0:
        return np.full((len(t_query),) + v_src.shape[1:], np.nan)
    idx = np.searchsorted(t_src, t_query, side='right') - 1
    out = v_src[np.clip(idx, 0, None)].copy()
    out[idx < 0] = np.nan
    return out


def true_lambda(run: Run, t):
    """True lambda (N, 4) at t: the recorded fault/lambda, else from the schedule."""
    fl = run.fault_lambda
    if len(fl):
        return previous_value(fl.t, fl.lam, t)
    out = np.ones((len(t), 4))
    for e in run.fault_entries:  # LOE step entries only (others leave lambda at 1)
        if e.get('pattern') == 'loe':
            out[np.asarray(t) >= float(e['start']), int(e['rotor']) - 1] = float(e['lambda'])
    return out


def _table(t, eq, faults, band, horizon):
    euler = metrics.euler_zyx_deg(eq)
    angle = metrics.quat_error_angle_deg(eq)
    rows = (
        metrics.table1(t, euler, angle, faults, band=band, horizon=horizon)
        if len(t) and faults
        else []
    )
    return rows, {'t': t, 'eq': eq, 'euler': euler, 'angle': angle, 'rows': rows}


def analyze_run(run: Run, band: float, horizon: float) -> dict:
    faults = run.fault_times
    errors = attitude_errors(run)
    tables, arrays = {}, {}
    for source, (t, eq) in errors.items():
        rows, arrays[source] = _table(t, eq, faults, band, horizon)
        tables[source] = [r.to_dict() for r in rows]
    primary = 'truth' if 'truth' in errors else ('measured' if 'measured' in errors else None)
    a = arrays.get(primary) or {
        't': np.zeros(0),
        'eq': np.zeros((0, 4)),
        'euler': np.zeros((0, 3)),
        'angle': np.zeros(0),
        'rows': [],
    }
    t = a['t']
    meta = run.metadata or {}
    custom = custom_data(meta)
    info = run.run_info or {}
    measured_angle = arrays['measured']['angle'] if 'measured' in arrays else []
    sources = {'truth': TRUTH_SOURCE, 'measured': MEASURED_SOURCE}
    res = {
        'bag': str(run.path),
        'controller': run.controller,
        'controller_law': ((info.get('parameters') or {}).get('controller') or {}).get(
            'controller'
        ),
        'complete_bag': run.complete,
        'attitude_error_source': sources.get(primary, 'none'),
        'fault_schedule': json.loads(run.fault_schedule) if run.fault_schedule else None,
        'fault_times': faults,
        'duration_s': float(t[-1] - t[0]) if len(t) > 1 else 0.0,
        't_start_s': float(t[0]) if len(t) else None,
        't_end_s': float(t[-1]) if len(t) else None,
        'message_counts': dict(sorted(run.counts.items())),
        'recorder_sequence_gaps': custom.get(SEQUENCE_GAPS_KEY),
        'table1': tables.get(primary, []),
        'table1_measured': tables.get('measured', []) if primary == 'truth' else [],
        'max_error_angle_deg': float(np.nanmax(a['angle'])) if len(a['angle']) else None,
        'max_error_angle_measured_deg': (
            float(np.nanmax(measured_angle)) if len(measured_angle) else None
        ),
        'run_info': {k: v for k, v in info.items() if k not in ('parameters', 'scenario_yaml')}
        or None,
        'diagnostics_last': run.diagnostics,
    }
    res['coverage'], res['warnings'] = coverage(run)
    if primary != 'truth':
        res['warnings'].append(
            'no ground_truth/odometry in the bag: Table 1 from the measured attitude'
        )
    res['_arrays'] = a
    res['_arrays_measured'] = arrays.get('measured')
    return res


# Topics published once per control step in lockstep: a complete recording has them all over the
# same span of stamps (the controller's answer carries the IMU stamp).
PER_STEP = ('imu', 'rotors/thrust_cmd', 'control/attitude_error')


def coverage(run: Run) -> tuple[dict, list[str]]:
    """Per decoded topic: count and first/last stamp; warnings when the per-step topics disagree
    (a tail or head the recorder did not receive, e.g. a node that exited before its reliable
    writer delivered)."""
    cov = {
        name: {'count': len(s), 'first_s': float(s.t[0]), 'last_s': float(s.t[-1])}
        for name, s in sorted(run.series.items())
        if len(s)
    }
    warns = []
    present = [n for n in PER_STEP if n in cov]
    if len(present) > 1:
        last = {n: cov[n]['last_s'] for n in present}
        first = {n: cov[n]['first_s'] for n in present}
        if max(last.values()) - min(last.values()) > 1e-9:
            warns.append(
                'per-step topics end at different stamps (incomplete tail): '
                + ', '.join(f'{n} {v:.4f} s' for n, v in last.items())
            )
        if max(first.values()) - min(first.values()) > 1e-9:
            warns.append(
                'per-step topics start at different stamps (incomplete head): '
                + ', '.join(f'{n} {v:.4f} s' for n, v in first.items())
            )
        counts = {n: cov[n]['count'] for n in present}
        if len(set(counts.values())) > 1:
            warns.append(
                'per-step topics have different counts: '
                + ', '.join(f'{n} {v}' for n, v in counts.items())
            )
    bad = sequence_gaps(run.metadata)
    if bad:
        warns.append(f'recorder saw publisher sequence gaps (dropped messages): {bad}')
    if not run.complete:
        warns.append(
            'bag has no summary/metadata (recorder killed): read up to its last complete chunk'
        )
    return cov, warns


# -- figures --------------------------------------------------------------------------------------
def _mark_faults(ax, faults, label=True):
    for k, tf in enumerate(faults):
        ax.axvline(tf, color='0.4', ls='--', lw=0.9, label='fault' if (label and k == 0) else None)


def _decorate(ax, faults, ylabel, legend_loc='upper right'):
    """Fault lines, y label, grid and legend: the same on every time-series panel."""
    _mark_faults(ax, faults)
    ax.set_ylabel(ylabel, fontsize=8 if '\n' in ylabel else None)
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(loc=legend_loc, fontsize=7)


def _panels(plt, n, title, height=1.7):
    fig, axes = plt.subplots(n, 1, sharex=True, figsize=(8.0, 0.9 + height * n), squeeze=False)
    axes = axes[:, 0]
    fig.suptitle(title, fontsize=11)
    return fig, axes


def _save(fig, path: Path, plt) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


class _RunPanels:
    """One run's stacked time-series figures: each saved into ``out`` as
    ``fig_<run>_<name>.png`` and listed in ``figs`` (name -> file name) in drawing order."""

    def __init__(self, plt, out: Path, key: str, faults):
        self.plt, self.out, self.key, self.faults = plt, out, key, faults
        self.label = _label(key)
        self.figs: dict[str, str] = {}

    def draw(self, name, fignum, title, t, data, names, ylabels, extra=None) -> None:
        """One panel per column of ``data`` (N, len(names)) against ``t`` [s]; ``extra(ax, i)``
        adds a reference curve to panel i. Nothing for an empty series."""
        if len(t) == 0:
            return
        fig, axes = _panels(self.plt, len(names), f'Fig. {fignum} ({self.label}): {title}')
        for i, ax in enumerate(axes):
            ax.plot(t, data[:, i], lw=0.8, color=_color(self.key, 'k'), label=names[i])
            if extra is not None:
                extra(ax, i)
            _decorate(ax, self.faults, ylabels[i])
        axes[-1].set_xlabel('t [s]')
        self.figs[name] = _save(fig, self.out / f'fig_{self.key}_{name}.png', self.plt)


def figures_for_run(run: Run, res: dict, out: Path) -> dict[str, str]:
    """A run's figures, numbered as the paper's Figs. 3-10 (IIFC) and 11-14 (SMC), for the topics
    the bag has: ``{name: file name}`` in drawing order."""
    key = run.controller or 'run'
    panels = _RunPanels(pyplot(), out, key, res['fault_times'])
    smc = _base(key) == 'smc'
    _attitude_figures(panels, res['_arrays'], smc)
    _omega_tilde_figure(panels, run)
    _rotor_figures(panels, run, smc)
    if not smc:  # the SMC has no observer
        _observer_figures(panels, run)
    return panels.figs


def _attitude_figures(panels: _RunPanels, arrays: dict, smc: bool) -> None:
    """Figs. 3-4 (SMC: 11-12): the attitude error as Euler angles and as the quaternion e_q."""
    panels.draw(
        'attitude_euler',
        '11' if smc else '3',
        'attitude error in Euler angles (ZYX)',
        arrays['t'],
        arrays['euler'],
        ['roll φ', 'pitch θ', 'yaw ψ'],
        ['φ [deg]', 'θ [deg]', 'ψ [deg]'],
    )
    panels.draw(
        'attitude_quaternion',
        '12' if smc else '4',
        'attitude error quaternion e_q',
        arrays['t'],
        arrays['eq'],
        ['e0', 'ev1', 'ev2', 'ev3'],
        ['e0 [-]', 'ev1 [-]', 'ev2 [-]', 'ev3 [-]'],
    )


def _omega_tilde_figure(panels: _RunPanels, run: Run) -> None:
    """Fig. 5: the angular velocity error ω̃ of eq. (15), when the bag has it."""
    ot = run.omega_tilde
    if len(ot):
        panels.draw(
            'omega_tilde',
            '5',
            'angular velocity error ω̃ (eq. 15)',
            ot.t,
            ot.omega_tilde,
            ['ω̃1', 'ω̃2', 'ω̃3'],
            ['ω̃1 [rad/s]', 'ω̃2 [rad/s]', 'ω̃3 [rad/s]'],
        )


def _rotor_figures(panels: _RunPanels, run: Run, smc: bool) -> None:
    """Figs. 6-7 (SMC: 13-14): the actual rotor thrusts with the commanded ones in grey (the
    commanded alone when the bag has no rotor state), and the rotor speeds."""
    rs, cmd = run.rotors, run.thrust_cmd
    if len(rs) or len(cmd):
        src = rs if len(rs) else cmd
        data = rs.thrust if len(rs) else cmd.thrust

        def with_cmd(ax, i):
            if len(cmd) and len(rs):
                ax.plot(
                    cmd.t,
                    cmd.thrust[:, i],
                    lw=0.6,
                    color='0.55',
                    alpha=0.8,
                    label=f'f{i + 1} commanded',
                )

        panels.draw(
            'rotor_thrusts',
            '13' if smc else '6',
            'rotor thrusts (actual after lag, limits and fault; grey: commanded)',
            src.t,
            data,
            [f'f{i} actual' if len(rs) else f'f{i} commanded' for i in range(1, 5)],
            [f'f{i} [N]' for i in range(1, 5)],
            extra=with_cmd,
        )
    if len(rs):
        panels.draw(
            'rotor_speeds',
            '14' if smc else '7',
            'rotor speeds',
            rs.t,
            rs.speed,
            [f'n{i}' for i in range(1, 5)],
            [f'n{i} [rad/s]' for i in range(1, 5)],
        )


def _observer_figures(panels: _RunPanels, run: Run) -> None:
    """Figs. 8-10, the observer's: its estimation error e_ω, λ̂ against the true λ, and the
    off-the-manifold variables z = (λ̂ - λ) / r, for the topics the bag has."""
    eo = run.e_omega
    if len(eo):
        panels.draw(
            'e_omega',
            '8',
            'observer estimation error e_ω = ω̂ - ω',
            eo.t,
            eo.e_omega,
            ['e_ω1', 'e_ω2', 'e_ω3'],
            ['e_ω1 [rad/s]', 'e_ω2 [rad/s]', 'e_ω3 [rad/s]'],
        )
    lh = run.lambda_hat
    if len(lh):
        lam = true_lambda(run, lh.t)

        def with_truth(ax, i):
            ax.plot(lh.t, lam[:, i], lw=1.0, color='k', ls=':', label=f'λ{i + 1} true')

        panels.draw(
            'lambda_hat',
            '9',
            'fault estimate λ̂ against the true λ',
            lh.t,
            lh.lambda_hat,
            [f'λ̂{i}' for i in range(1, 5)],
            [f'λ{i} [-]' for i in range(1, 5)],
            extra=with_truth,
        )
        sc = run.scaling
        if len(sc):
            r = previous_value(sc.t, sc.r, lh.t)
            z = (lh.lambda_hat - lam) / r[:, None]
            panels.draw(
                'z',
                '10',
                'off-the-manifold variables z = (λ̂ - λ) / r',
                lh.t,
                z,
                [f'z{i}' for i in range(1, 5)],
                [f'z{i} [-]' for i in range(1, 5)],
            )


def overlay_figures(results: dict, runs: dict, out: Path) -> dict[str, str]:
    """SMC-vs-IIFC overlays (of every run when the report has neither name) and the error angle by
    scenario variant: ``{name: file name}``; none for fewer than two runs."""
    plt = pyplot()
    figs = {}
    ctrls = [c for c in ('iifc', 'smc') if c in results] or list(results)
    if len(ctrls) < 2:
        return figs
    faults = sorted({tf for c in ctrls for tf in results[c]['fault_times']})
    _add_overlays(figs, _attitude_overlays(results, runs), plt, out, ctrls, faults)
    by_variant = error_angle_by_variant(results, out, plt)
    if by_variant:
        figs['error_angle_by_variant'] = by_variant
    _add_overlays(figs, _rotor_overlays(runs), plt, out, ctrls, faults)
    return figs


def _attitude_overlays(results: dict, runs: dict) -> list[tuple]:
    """(name, title, getter, panel names, y labels) of the attitude overlays: the Euler angles,
    the error angle, ω̃. A getter gives a run's (t, data), or None when its bag lacks the topic."""

    def arr(c):
        return results[c]['_arrays']

    return [
        (
            'attitude_euler',
            'attitude error in Euler angles',
            lambda c: (arr(c)['t'], arr(c)['euler']),
            ['roll', 'pitch', 'yaw'],
            ['φ [deg]', 'θ [deg]', 'ψ [deg]'],
        ),
        (
            'error_angle',
            'attitude error angle 2 acos|e0|',
            lambda c: (arr(c)['t'], arr(c)['angle']),
            ['angle'],
            ['angle [deg]'],
        ),
        (
            'omega_tilde',
            'angular velocity error ω̃',
            lambda c: (
                (runs[c].omega_tilde.t, runs[c].omega_tilde.omega_tilde)
                if len(runs[c].omega_tilde)
                else None
            ),
            ['ω̃1', 'ω̃2', 'ω̃3'],
            ['ω̃1 [rad/s]', 'ω̃2 [rad/s]', 'ω̃3 [rad/s]'],
        ),
    ]


def _rotor_overlays(runs: dict) -> list[tuple]:
    """The rotor overlays, as :func:`_attitude_overlays`: actual thrusts and speeds."""
    return [
        (
            'rotor_thrusts',
            'actual rotor thrusts',
            lambda c: (runs[c].rotors.t, runs[c].rotors.thrust) if len(runs[c].rotors) else None,
            ['f1', 'f2', 'f3', 'f4'],
            [f'f{i} [N]' for i in range(1, 5)],
        ),
        (
            'rotor_speeds',
            'rotor speeds',
            lambda c: (runs[c].rotors.t, runs[c].rotors.speed) if len(runs[c].rotors) else None,
            ['n1', 'n2', 'n3', 'n4'],
            [f'n{i} [rad/s]' for i in range(1, 5)],
        ),
    ]


def _add_overlays(figs: dict, overlays: list[tuple], plt, out: Path, ctrls, faults) -> None:
    """Draw each overlay (``fig_overlay_<name>.png``) and list it in ``figs``; an overlay no run
    has data for is not saved."""
    for key, title, getter, names, ylabels in overlays:
        fig, axes = _panels(plt, len(names), f'SMC vs IIFC: {title}')
        any_data = False
        for c in ctrls:
            got = getter(c)
            if got is None:
                continue
            t, data = got
            if len(t) == 0:
                continue
            any_data = True
            for i, ax in enumerate(axes):
                ax.plot(
                    t,
                    data[:, i] if data.ndim > 1 else data,
                    lw=0.8,
                    color=_color(c),
                    label=_label(c),
                )
        if not any_data:
            plt.close(fig)
            continue
        for i, ax in enumerate(axes):
            _decorate(ax, faults, ylabels[i])
        axes[-1].set_xlabel('t [s]')
        figs[key] = _save(fig, out / f'fig_overlay_{key}.png', plt)


def error_angle_by_variant(results: dict, out: Path, plt, floor_deg: float = 1e-6) -> str | None:
    """``fig_error_angle_by_variant.png``: the error angle 2 acos|e0| of every run, one panel per
    scenario variant (keys ``<controller>-<variant>``), on a log axis because the runs span many
    decades (the proposed controller on the ideal plant far below a degree, the SMC on the rig at
    degrees). Values below ``floor_deg`` are drawn at the floor, which the axis label says. The
    signal is each run's Table 1 source (the ground truth when the bag has it); a controller has
    one colour in every panel. None when no key has a variant."""
    variants: dict[str, list[str]] = {}
    for key in results:
        base, _, variant = key.partition('-')
        if variant:
            variants.setdefault(variant, []).append(key)
    if not variants:
        return None
    truth = all(
        results[k]['attitude_error_source'] == TRUTH_SOURCE for ks in variants.values() for k in ks
    )
    source = 'ground truth' if truth else 'Table 1 source of each run (see report)'
    fig, axes = _panels(
        plt, len(variants), 'attitude error angle 2 acos|e0|, from the ' + source, height=1.9
    )
    faults = sorted({tf for r in results.values() for tf in r['fault_times']})
    for ax, (variant, keys) in zip(axes, variants.items()):
        for key in keys:
            a = results[key]['_arrays']
            if len(a['t']):
                base = _base(key)
                ax.semilogy(
                    a['t'],
                    np.maximum(a['angle'], floor_deg),
                    lw=0.7,
                    color=_RUN_COLOR.get(base) or _color(base),
                    ls=_RUN_STYLE.get(base, '-'),
                    label=CONTROLLER_LABEL.get(base, base),
                )
        _decorate(ax, faults, f'angle [deg]\n(floor {floor_deg:g})', legend_loc='lower right')
        ax.set_title(f'variant: {variant}', fontsize=9)
        ax.set_ylim(floor_deg, None)
    axes[-1].set_xlabel('t [s]')
    return _save(fig, out / 'fig_error_angle_by_variant.png', plt)


# -- report ---------------------------------------------------------------------------------------
def _f(x, spec: str) -> str:
    """Format a number of metrics.json ('inf', None for nan) for the report."""
    if isinstance(x, (int, float)) and not (isinstance(x, float) and math.isnan(x)):
        return format(x, spec) + '°'
    return 'n/a' if x is None else str(x)


def _paper_text(result: dict, row_name: str) -> str:
    """The paper's number for the row, for the run's control law (iifc or smc)."""
    law = result.get('controller_law') or _base(result.get('controller') or '')
    p = metrics.PAPER_TABLE1.get(law, {})
    return p[row_name][2] if row_name in p else '–'


def _table_lines(results: dict, ctrls: list, key: str) -> list[str]:
    header = ['Row']
    for c in ctrls:
        header += [f'{_label(c)}: this run', 'paper']
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    names = []
    for c in ctrls:
        for row in results[c][key]:
            if row['name'] not in names:
                names.append(row['name'])
    for name in names:
        cells = [name]
        for c in ctrls:
            row = next((x for x in results[c][key] if x['name'] == name), None)
            cells += [row['text'] if row else '–', _paper_text(results[c], name)]
        lines.append('| ' + ' | '.join(cells) + ' |')
    return lines


def first_second(rows: dict, what: str) -> str:
    """'1st / 2nd' of a kind of Table 1 row (``what``: 'MAX offset', ...) from
    ``{row name: text}``."""
    return f'{rows.get(f"1st {what}", "n/a")} / {rows.get(f"2nd {what}", "n/a")}'


def summary_lines(results: dict) -> list[str]:
    """Table 1 as one row per run (Markdown): the Table 1 source's values, then the measured
    attitude's MAX offsets beside them; the paper's two rows last. The same table heads
    report.md and is printed by analyze_bag, so a document can quote it verbatim."""
    head = (
        '| run | variant | 1st / 2nd MAX offset | 1st / 2nd RMS errors | 1st / 2nd regulating '
        'time | measured 1st / 2nd MAX offset |'
    )
    lines = [head, '|' + '---|' * head.count(' | ') + '---|']
    for key, r in results.items():
        base, _, variant = key.partition('-')
        txt = {row['name']: row['text'] for row in r['table1']}
        meas = {row['name']: row['text'] for row in r['table1_measured']}
        measured = first_second(meas, 'MAX offset') if meas else 'n/a'
        lines.append(
            f'| {base} | {variant or "-"} | {first_second(txt, "MAX offset")} '
            f'| {first_second(txt, "RMS errors")} | {first_second(txt, "Regulating time")} '
            f'| {measured} |'
        )
    # the paper's two rows beside every run: the reference for whichever controllers flew (it
    # flew only these two; the other controllers' columns of Table 1 below have no paper number)
    for law, paper_name in metrics.PAPER_CONTROLLER_NAMES.items():
        printed = {name: value[2] for name, value in metrics.PAPER_TABLE1[law].items()}
        lines.append(
            f'| paper: {paper_name} | Table 1 | {first_second(printed, "MAX offset")} '
            f'| {first_second(printed, "RMS errors")} '
            f'| {first_second(printed, "Regulating time")} | – |'
        )
    return lines


def write_report(results: dict, figs: dict, out: Path, band: float, horizon: float) -> Path:
    """``report.md``: the runs, the summary, Table 1 from the primary source and from the measured
    attitude, the details per fault and the definitions, the recording, the figures."""
    ctrls = list(results)
    all_truth = all(results[c]['attitude_error_source'] == TRUTH_SOURCE for c in ctrls)
    primary = (
        'the ground truth'
        if all_truth
        else ' / '.join(sorted({results[c]['attitude_error_source'] for c in ctrls}))
    )
    lines = ['# Table 1 reproduction: attitude control under actuator faults', '']
    lines += _run_list_lines(results)
    lines += _summary_section(results, figs, primary)
    lines += _table1_sections(results, primary, all_truth)
    lines += _detail_section(results, band, horizon)
    lines += (
        ['### Definitions', ''] + [f'- {d}' for d in metrics.definitions(band, horizon)] + ['']
    )
    lines += _recording_section(results)
    lines += _figures_section(figs)
    path = out / 'report.md'
    path.write_text('\n'.join(lines) + '\n')
    return path


def _run_list_lines(results: dict) -> list[str]:
    """One bullet per run: its bag, fault times, data span and Table 1 source."""
    lines = []
    for c, r in results.items():
        lines.append(
            f'- **{_label(c)}**: `{r["bag"]}`; '
            f'faults at {", ".join(f"{x:g} s" for x in r["fault_times"]) or "none"} '
            f'(from `fault/schedule`); data {r["t_start_s"]}–{r["t_end_s"]} s; '
            f'Table 1 from the {r["attitude_error_source"]}'
            + ('' if r['complete_bag'] else '; **bag incomplete (recorder killed)**')
        )
    return lines


def _summary_section(results: dict, figs: dict, primary: str) -> list[str]:
    """``## Summary``: :func:`summary_lines`, and the error angle by variant when drawn."""
    lines = [
        '',
        '## Summary',
        '',
        f'Table 1 per run, from {primary}; the last column from the '
        'measured attitude (control/attitude_error). Definitions below the tables.',
        '',
    ]
    lines += summary_lines(results)
    if 'error_angle_by_variant' in figs.get('overlay', {}):
        lines += ['', f'![error angle of every run]({figs["overlay"]["error_angle_by_variant"]})']
    return lines


def _table1_sections(results: dict, primary: str, all_truth: bool) -> list[str]:
    """Table 1 from the primary source beside the paper's numbers, then, when the runs have it,
    the same from the measured attitude."""
    ctrls = list(results)
    lines = [
        '',
        f'## Table 1, from {primary}',
        '',
        (
            "The plant's true attitude against q_d (what the vehicle did). "
            if all_truth
            else "Each run's Table 1 source is named in the list above. "
        )
        + "Columns: each run, and the paper's number for its controller.",
        '',
    ]
    lines += _table_lines(results, ctrls, 'table1')
    if any(results[c]['table1_measured'] for c in ctrls):
        lines += [
            '',
            '## Table 1, from the measured attitude',
            '',
            "The same rows from the controller's own error quaternion "
            "(control/attitude_error), which carries the IMU's attitude noise and gyro "
            'bias: what a rig without a reference sensor would report.',
            '',
        ]
        lines += _table_lines(results, ctrls, 'table1_measured')
    return lines


def _detail_section(results: dict, band: float, horizon: float) -> list[str]:
    """``### Details per fault``: each run's Table 1 rows with their windows and per-axis
    values."""
    lines = ['', '### Details per fault', '']
    for c, r in results.items():
        lines.append(f'**{_label(c)}**')
        lines.append('')
        for row in r['table1']:
            lines.append(_detail_line(row, band, horizon))
        lines.append('')
    return lines


def _detail_line(row: dict, band: float, horizon: float) -> str:
    """One Table 1 row (of metrics.json) in detail: the window and each axis for MAX and RMS,
    the band, horizon and regulating time without the horizon for a regulating time."""
    d = row['detail']
    w = row['window']
    if 'MAX' in row['name']:
        return (
            f'- {row["name"]} in [{w[0]:g}, {w[1]:g}) s: '
            f'roll {_f(d["roll"], ".2f")}, pitch {_f(d["pitch"], ".2f")}, '
            f'yaw {_f(d["yaw"], ".2f")}, error angle {_f(d["angle"], ".2f")}'
        )
    if 'Regulating' in row['name']:
        until = d['until_next_fault']
        until = (
            f'{until:.2f} s'
            if isinstance(until, (int, float))
            else 'not settled'
            if until == 'inf'
            else str(until)
        )
        return (
            f'- {row["name"]}: {row["text"]} (band {band:g}° on the error angle, '
            f'horizon {horizon:g} s); without the horizon, until the next fault '
            f'or end of data: {until}'
        )
    return (
        f'- {row["name"]} over [{w[0]:g}, {w[1]:g}] s: '
        f'roll {_f(d["roll"], ".4f")}, pitch {_f(d["pitch"], ".4f")}, '
        f'yaw {_f(d["yaw"], ".4f")}, error angle {_f(d["angle"], ".4f")}'
    )


def _recording_section(results: dict) -> list[str]:
    """``## Recording``: each run's message counts, recorder sequence gaps and warnings."""
    lines = ['## Recording', '']
    for c, r in results.items():
        counts = ', '.join(f'{k} {v}' for k, v in r['message_counts'].items())
        lines.append(
            f'- {_label(c)}: {sum(r["message_counts"].values())} '
            f'messages ({counts}); recorder sequence gaps: '
            f'{r["recorder_sequence_gaps"] or "not recorded"}'
        )
        for wmsg in r['warnings']:
            lines.append(f'  - **warning**: {wmsg}')
    return lines


def _figures_section(figs: dict) -> list[str]:
    """``## Figures``: every figure under a heading of its run and name."""
    lines = ['', '## Figures', '']
    for key, names in figs.items():
        for what, fname in names.items():
            lines.append(f'### {key}: {what}')
            lines.append('')
            lines.append(f'![{key} {what}]({fname})')
            lines.append('')
    return lines


_FORKED: tuple | None = None  # (runs, results, out) for the figure workers, inherited by fork


def _figures_in_worker(key: str) -> tuple[str, dict]:
    runs, results, out = _FORKED
    return key, figures_for_run(runs[key], results[key], out)


def all_figures(runs: dict, results: dict, out: Path, workers: int = 1) -> dict:
    """Every run's figures and the overlays; ``workers`` > 1: the runs' figures in that many forked
    processes while this one draws the overlays (matplotlib draws on one core). The same files
    either way."""
    global _FORKED
    import multiprocessing

    # colours by the runs' order in this report (not by what was drawn before in this process),
    # fixed before any worker forks, so every process draws a run in the colour the one-process
    # path gives it
    _COLOR_OF.clear()
    for key in runs:
        _color(key)
    figs: dict = {}
    if workers > 1 and len(runs) > 1 and 'fork' in multiprocessing.get_all_start_methods():
        # fork, not spawn: the workers inherit the arrays instead of a pickled copy
        _FORKED = (runs, results, out)
        try:
            with multiprocessing.get_context('fork').Pool(min(workers, len(runs))) as pool:
                pending = pool.map_async(_figures_in_worker, list(runs))
                ov = overlay_figures(results, runs, out)
                figs.update(pending.get())
        finally:
            _FORKED = None
        figs = {key: figs[key] for key in runs}  # the order of the one-process path
    else:
        for key, run in runs.items():
            figs[key] = figures_for_run(run, results[key], out)
        ov = overlay_figures(results, runs, out)
    if ov:
        figs['overlay'] = ov
    return figs


def analyze(
    bag_paths,
    out: Path | None = None,
    band: float = metrics.DEFAULT_BAND,
    horizon: float = metrics.DEFAULT_HORIZON,
    figures: bool = True,
    loaded: dict | None = None,
    workers: int = 1,
) -> dict:
    """Analyse bags; write report.md, metrics.json and figures into ``out``. Returns the results
    (JSON-able dict, keyed by controller). ``loaded``: runs the caller has loaded already, by
    resolved bag path (the launcher's summaries: loading a long bag again takes seconds), used as
    they are. ``workers``: processes for the figures (:func:`all_figures`)."""
    import copy

    bags = find_bags(bag_paths)
    out = Path(out) if out is not None else default_out(bags)
    out.mkdir(parents=True, exist_ok=True)
    runs, results = {}, {}
    for b in bags:
        got = (loaded or {}).get(Path(b).resolve())
        # a copy: .controller is renamed below
        run = copy.copy(got) if got is not None else load_run(b)
        key = (
            (run.run_info or {}).get('controller')
            or run.controller
            or Path(b).parent.name
            or 'run'
        )
        variant = _variant_of(run, Path(b))
        if variant:
            key = f'{key}-{variant}'
        base, k = key, 2
        while key in results:
            key, k = f'{base}_{k}', k + 1
        run.controller = key if variant else (run.controller or key)
        runs[key] = run
        results[key] = analyze_run(run, band, horizon)
    figs = all_figures(runs, results, out, workers) if figures else {}
    report = write_report(results, figs, out, band, horizon)
    clean = {
        k: {kk: vv for kk, vv in v.items() if not kk.startswith('_')} for k, v in results.items()
    }
    doc = {
        'runs': clean,
        'figures': figs,
        'paper_table1': {
            c: {
                n: {'value': metrics.json_number(v[0]), 'unit': v[1], 'text': v[2]}
                for n, v in rows.items()
            }
            for c, rows in metrics.PAPER_TABLE1.items()
        },
        'definitions': {
            'band_deg': band,
            'horizon_s': horizon,
            'rms_offsets_s': list(metrics.RMS_OFFSETS),
            'text': metrics.definitions(band, horizon),
            'table1': TRUTH_SOURCE,
            'table1_measured': MEASURED_SOURCE,
        },
    }
    (out / 'metrics.json').write_text(json.dumps(doc, indent=2, default=_json_default) + '\n')
    return {'out': str(out), 'report': str(report), 'runs': clean, 'figures': figs}


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, float) and (math.isinf(x) or math.isnan(x)):
        return str(x)
    return str(x)


def main(argv=None, loaded: dict | None = None) -> int:
    """The command line; ``loaded`` as for :func:`analyze` (in-process callers only). Ctrl-C ends
    it with exit code 130 and one line (quad_ftc_experiment.host.processes.run_command)."""
    from quad_ftc_experiment.host import processes

    return processes.run_command('analyze_bag', command_line, argv, loaded)


def command_line(argv, loaded: dict | None) -> int:
    """:func:`main` inside its signal handling."""
    ap = argparse.ArgumentParser(prog='analyze_bag.py', description=__doc__.split('\n\n')[0])
    ap.add_argument('bags', nargs='+', help='bag dirs, .mcap files or run dirs')
    ap.add_argument('--out', type=Path, default=None, help='output directory')
    ap.add_argument(
        '--band', type=float, default=metrics.DEFAULT_BAND, help='regulating band [deg]'
    )
    ap.add_argument(
        '--horizon',
        type=float,
        default=metrics.DEFAULT_HORIZON,
        help='regulating-time horizon [s]',
    )
    ap.add_argument('--no-figures', action='store_true')
    ap.add_argument(
        '--workers',
        type=int,
        default=1,
        metavar='N',
        help="draw the runs' figures in N processes (default 1)",
    )
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        if args.workers < 1:
            print(f'analyze_bag: error: --workers {args.workers}: 1 or more', file=sys.stderr)
            return 2
        res = analyze(
            args.bags,
            args.out,
            args.band,
            args.horizon,
            figures=not args.no_figures,
            loaded=loaded,
            workers=args.workers,
        )
    except FileNotFoundError as exc:
        print(f'analyze_bag: error: {exc}', file=sys.stderr)
        return 2
    for c, r in res['runs'].items():
        print(
            f'analyze_bag: {c}: '
            + '; '.join(f'{row["name"]} {row["text"]}' for row in r['table1'])
        )
        for wmsg in r['warnings']:
            print(f'analyze_bag: {c}: warning: {wmsg}')
    print('analyze_bag: summary (report.md, ## Summary):')
    for line in summary_lines(res['runs']):
        print(line)
    print(
        f'analyze_bag: wrote {res["report"]}, metrics.json and '
        f'{sum(len(v) for v in res["figures"].values())} figures to {res["out"]}'
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
