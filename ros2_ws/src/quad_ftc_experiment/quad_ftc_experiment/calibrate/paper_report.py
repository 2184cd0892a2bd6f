"""The outputs of ``calibrate --target paper``: the overlays (``plant_fit.yaml``,
``controller_fit.yaml``), ``fit.json`` and ``report.md`` with its figures (the fitted flights'
error angles, each term's error, the convergence)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import yaml

from quad_ftc_experiment.analysis.metrics import json_number
from quad_ftc_experiment.analysis.plotting import pyplot
from quad_ftc_experiment.calibrate import paper_target as pt
from quad_ftc_experiment.calibrate.report import save_convergence

UNCERTAINTY_METHOD = (
    "the final CMA-ES distribution's standard deviation (how far the search still spread: the "
    'flatness of the cost about the fit, not a statistical confidence); for a log parameter a '
    'factor'
)


def _plain(v):
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_plain(x) for x in v]
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v)
    return v


def write_overlays(out: Path, objective, x, spec_path: Path) -> list[Path]:
    """``plant_fit.yaml`` and ``controller_fit.yaml``: every parameter the fit sets, usable as
    ``--params-file`` after the profile's files."""
    paths = []
    for node, values in objective.node_values(x).items():
        path = out / f'{node}_fit.yaml'
        head = (
            f'# {node} parameters fitted to the paper (Table 1, Section 4) by '
            f'scripts/calibrate.py --target paper from {spec_path.name}\n'
            '# (fit.json: values, spreads).\n'
            f'# Overlay after {node}.yaml and the profile the spec names.\n'
        )
        doc = {node: {'ros__parameters': {k: _plain(v) for k, v in values.items()}}}
        path.write_text(head + yaml.safe_dump(doc, sort_keys=False))
        paths.append(path)
    return paths


def fit_document(target: dict, result: dict, items: list) -> dict:
    objective, x, sd = result['objective'], result['x'], result['sd']
    values = objective.values(x)
    params = {}
    for i, name in enumerate(objective.names):
        f = objective.factors[name]
        start, log = target['extra'][name]
        params[name] = {
            'value': float(values[i]) if f['kind'] != 'integer' else int(math.floor(values[i])),
            'uncertainty': float(10.0 ** sd[i]) if log else float(sd[i]),
            'uncertainty_kind': 'factor' if log else 'standard deviation',
            'bounds': f['bounds'],
            'start': start,
            'log': log,
            'kind': f['kind'],
            'sets': f['sets'],
        }
    table1 = [t for t in items if t.table1]
    return {
        'target': 'paper',
        'spec': str(target['path']),
        'parameters': params,
        'uncertainty_method': UNCERTAINTY_METHOD,
        'terms': [
            {
                'label': t.label,
                'simulated': json_number(t.simulated),
                'paper': t.target,
                'error': t.error,
                'weight': t.weight,
                'table1': t.table1,
            }
            for t in items
        ],  # fmt: skip
        'cost': result['cost'],
        'start_cost': result['start_cost'],
        'goal_met': all(abs(t.error) <= 1.0 for t in table1),
        'table1_within_goal': sum(abs(t.error) <= 1.0 for t in table1),
        'evaluations': result['evaluations'],
        'generations': len(result['history']),
        'engine': result['engine'],
    }


def figure_error_angles(flights: dict, out: Path) -> str:
    from quad_ftc_experiment.analysis import metrics
    from quad_ftc_experiment.sweep.case import desired_attitude

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for name, (flight, case) in flights.items():
        t = flight['t']
        e = metrics.error_quaternion_wxyz(
            flight['q_wxyz'], desired_attitude(case['parameters']['controller'], t)
        )
        ax.plot(t, metrics.quat_error_angle_deg(e), lw=0.7, label=name)
    ax.set_xlabel("t [s] (first fault at 10 s = the paper's 80 s)")
    ax.set_ylabel('error angle [deg]')
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / 'error_angle.png', dpi=110)
    plt.close(fig)
    return 'error_angle.png'


def figure_terms(items: list, out: Path) -> str:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 4))
    pos = np.arange(len(items))
    ax.barh(pos, [t.error for t in items], color=['C0' if t.table1 else 'C1' for t in items])
    ax.axvline(-1, color='k', lw=0.6, ls='--')
    ax.axvline(1, color='k', lw=0.6, ls='--')
    ax.set_yticks(pos, [t.label for t in items], fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel('normalised error e (|e| <= 1: within the goal; Table 1 blue, text orange)')
    fig.tight_layout()
    fig.savefig(out / 'terms.png', dpi=110)
    plt.close(fig)
    return 'terms.png'


def figure_convergence(history: list, out: Path) -> str | None:
    if not history:
        return None
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.2))
    ax.semilogy([row[None][0] for row in history], label='best so far')
    ax.semilogy([row[None][1] for row in history], label='generation median')
    return save_convergence(fig, ax, 'distance to the paper', out)


def _fmt(x) -> str:
    """A Table 1 cell: None (the paper's ">10 s") and inf (not settled) print alike."""
    if x is None or (isinstance(x, float) and math.isinf(x)):
        return '>10 s'
    return f'{x:.3g}'


def report_lines(doc: dict, items: list, figures: list) -> list[str]:
    lines = [
        '# Calibration to the paper (Table 1, Section 4)',
        '',
        f'Spec {doc["spec"]}; {doc["evaluations"]} candidates in {doc["generations"]} CMA-ES '
        f'generations on {doc["engine"]}. Distance {doc["cost"]:.4g} '
        f'(start {doc["start_cost"]:.4g}); {doc["table1_within_goal"]} of 12 Table 1 numbers '
        'within the goal '
        f'({"met" if doc["goal_met"] else "not met"}).',
        '',
        '| Table 1 row | proposed: paper | proposed: fit | standard SMC: paper '
        '| standard SMC: fit |',
        '|---|---|---|---|---|',
    ]
    by = {t.label: t for t in items}
    for key in pt.TABLE1:
        p, s = by[f'proposed: {key}'], by[f'standard SMC: {key}']
        lines.append(
            f'| {key} | {_fmt(p.target)} | {_fmt(p.simulated)} (e {p.error:+.2f}) | '
            f'{_fmt(s.target)} | {_fmt(s.simulated)} (e {s.error:+.2f}) |'
        )
    lines += ['', '| Section 4 swing (proposed) | paper [deg] | fit [deg] | e |']
    lines.append('|---|---|---|---|')
    for t in items:
        if not t.table1:
            name = t.label.split(': ')[1]
            lines.append(f'| {name} | {t.target:g} | {t.simulated:.3g} | {t.error:+.2f} |')
    lines += ['', '| parameter | value | spread | bounds | sets |', '|---|---|---|---|---|']
    for name, p in doc['parameters'].items():
        spread = f'x/ {p["uncertainty"]:.3g}' if p['log'] else f'+- {p["uncertainty"]:.3g}'
        sets = '; '.join(f'{n}: {", ".join(v)}' for n, v in p['sets'].items())
        lines.append(f'| {name} | {p["value"]:.4g} | {spread} | {p["bounds"]} | {sets} |')
    lines += ['', f'Spread: {doc["uncertainty_method"]}.', '']
    lines += [f'![{f}]({f})' for f in figures if f]
    return lines


def write_outputs(out: Path, target: dict, result: dict) -> dict:
    objective, x = result['objective'], result['x']
    flights = objective.flights(x)
    measures = {name: pt.flight_measures(f, case) for name, (f, case) in flights.items()}
    items = pt.terms(measures)
    write_overlays(out, objective, x, target['path'])
    doc = fit_document(target, result, items)
    (out / 'fit.json').write_text(json.dumps(doc, indent=1))
    figures = [
        figure_error_angles(flights, out),
        figure_terms(items, out),
        figure_convergence(result['history'], out),
    ]
    (out / 'report.md').write_text('\n'.join(report_lines(doc, items, figures)) + '\n')
    return doc
