"""Global sensitivity of the Table 1 metrics to the rig's non-idealities (Sobol indices, SALib),
flown headless on the sweep engine.

``scripts/sensitivity.py SPEC [--n N] [--workers N | --scheduler ADDRESS] [--out DIR]
[--resume]`` (``ros2 run quad_ftc_experiment sensitivity``). SPEC is a name in
``scenarios/sensitivity/`` or a path; it holds

* ``sweep``: a sweep spec of one point per controller (docs/sweeps.md: base scenario, one plant
  profile, the controllers, the faults, the success criterion), the flight every sample varies;
* ``factors``: each non-ideality as ``{bounds: [lo, hi], kind: scale | integer | value, sets:
  {node: [parameter, ...]}}``. A ``scale`` multiplies the profile's value of every parameter it
  sets (a vector element by element; both motor lags together, say), and divides it for a name
  written ``/parameter`` (a unit change that multiplies one gain divides another); an ``integer``
  sets the parameter to ``floor(x)`` of a draw uniform on [lo, hi) (hi excluded), e.g.
  ``command_delay_steps``; a ``value`` sets it to x (every element of a vector: a non-ideality the
  profile does not have, such as the gimbal's friction);
* ``n`` (a power of two), ``seed``, ``metrics`` (columns of the sweep's table: Table 1 per fault,
  ``max_offset_1_deg``, ``rms_2_deg``, ...).

Method: Saltelli's sampling for Sobol indices without second order (SALib.sample.sobol,
N (D + 2) flights per controller, D factors), every flight with the profile's noise seed (common
random numbers: the indices measure the factors, not the draw), and SALib.analyze.sobol with
bootstrap 95 % confidence intervals. The controllers keep their profile settings (the rig's
actuator model, gains): a factor the controller was tuned for at one value is felt at the others,
as on a real rig. The
rows go to ``<out>/cases.csv`` as they come (``--resume`` continues), the indices to
``<out>/sobol.json`` and ``<out>/report.md`` with a figure per controller.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
from pathlib import Path
import sys
import time

import numpy as np
import yaml

FACTOR_KINDS = ('scale', 'integer', 'value')
SPEC_KEYS = {'description', 'sweep', 'factors', 'n', 'seed', 'metrics'}


class SensitivitySpecError(ValueError):
    """A sensitivity spec is invalid (one line: the file, the key, what is accepted)."""


def spec_path(name_or_path: str) -> Path:
    from quad_ftc_experiment.config.yaml_file import named_spec

    return named_spec(name_or_path, 'sensitivity')


def load_spec(name_or_path: str, out: Path) -> dict:
    """The checked spec: its keys, the sweep spec (written to ``out/sweep_spec.yaml`` and loaded
    by the sweep's loader) and the SALib problem."""
    from quad_ftc_experiment.config.yaml_file import load_yaml
    from quad_ftc_experiment.sweep.spec import SweepSpecError
    from quad_ftc_experiment.sweep.spec import load_spec as load_sweep_spec

    path = spec_path(name_or_path)
    doc = load_yaml(path, SensitivitySpecError)
    if not isinstance(doc, dict) or set(doc) - SPEC_KEYS or not {'sweep', 'factors'} <= set(doc):
        raise SensitivitySpecError(
            f'{path}: expected the keys {sorted(SPEC_KEYS)} (sweep, factors)'
        )
    n = int(doc.get('n', 256))
    if n < 2 or n & (n - 1):
        raise SensitivitySpecError(f'{path}: n={n} is invalid; accepted: a power of two >= 2')
    factors = check_factors(path, doc['factors'])
    out.mkdir(parents=True, exist_ok=True)
    sweep_file = out / 'sweep_spec.yaml'
    sweep_file.write_text(yaml.safe_dump(doc['sweep'], sort_keys=False))
    try:
        sweep = load_sweep_spec(str(sweep_file))
    except SweepSpecError as exc:
        raise SensitivitySpecError(f'{path}: sweep: {exc}') from None
    metrics = list(doc.get('metrics') or ['max_offset_1_deg', 'max_offset_2_deg'])
    _check_rms_windows(path, sweep, metrics)
    problem = {
        'num_vars': len(factors),
        'names': list(factors),
        'bounds': [factors[f]['bounds'] for f in factors],
    }
    return {
        'path': path,
        'text': path.read_text(),
        'n': n,
        'seed': int(doc.get('seed', 0)),
        'factors': factors,
        'metrics': metrics,
        'sweep': sweep,
        'problem': problem,
    }


def _check_rms_windows(path: Path, sweep, metrics: list) -> None:
    """An RMS metric whose window (5 s after its fault on, analysis.metrics.RMS_OFFSETS) the
    flight does not reach would have no value in any flight: refused here, not after the study."""
    from quad_ftc_experiment.analysis.metrics import RMS_OFFSETS

    gaps = {}
    if sweep.second_fault is not None:
        gaps['rms_1_deg'] = min(float(a) for a in sweep.second_fault['after_s'])
    last = 'rms_2_deg' if sweep.second_fault is not None else 'rms_1_deg'
    if sweep.after_last_fault_s is not None:
        gaps[last] = sweep.after_last_fault_s
    for metric, gap in gaps.items():
        if metric in metrics and gap <= RMS_OFFSETS[0]:
            raise SensitivitySpecError(
                f'{path}: metrics: {metric} has no value: its window starts {RMS_OFFSETS[0]:g} s '
                f'after the fault and the flight gives it {gap:g} s'
            )


def check_factors(path: Path, raw) -> dict:
    if not isinstance(raw, dict) or not raw:
        raise SensitivitySpecError(f'{path}: factors: a mapping of names to factors')
    out = {}
    for name, f in raw.items():
        where = f'{path}: factors.{name}'
        if not isinstance(f, dict) or set(f) != {'bounds', 'kind', 'sets'}:
            raise SensitivitySpecError(f'{where}: expected the keys bounds, kind, sets')
        lo, hi = (float(b) for b in f['bounds'])
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise SensitivitySpecError(
                f'{where}: bounds={f["bounds"]}; accepted: [lo, hi], lo < hi'
            )
        if f['kind'] not in FACTOR_KINDS:
            raise SensitivitySpecError(f'{where}: kind={f["kind"]!r}; accepted: {FACTOR_KINDS}')
        if f['kind'] == 'scale' and lo < 0:
            raise SensitivitySpecError(f'{where}: a scale needs bounds >= 0')
        sets = f['sets']
        if not isinstance(sets, dict) or not all(isinstance(v, list) and v for v in sets.values()):
            raise SensitivitySpecError(f'{where}: sets: {{node: [parameter, ...]}}')
        out[name] = {'bounds': [lo, hi], 'kind': f['kind'], 'sets': sets}
    return out


def apply_factors(parameters: dict, factors: dict, values) -> dict:
    """The effective parameters of one sample: each factor applied to the profile's values
    (module docstring). An unknown parameter is a SensitivitySpecError."""
    params = copy.deepcopy(parameters)
    for (name, f), x in zip(factors.items(), values):
        for node, names in f['sets'].items():
            for written in names:
                divides = f['kind'] == 'scale' and written.startswith('/')
                p = written[1:] if divides else written
                if p not in params.get(node, {}):
                    raise SensitivitySpecError(f'factors.{name}: {node} has no parameter {p!r}')
                base = params[node][p]
                if f['kind'] == 'integer':
                    params[node][p] = int(math.floor(x))
                    continue
                if f['kind'] == 'value':
                    new = np.full(np.shape(base), float(x))
                else:
                    b = np.asarray(base, dtype=float)
                    new = b / float(x) if divides else b * float(x)
                params[node][p] = new.tolist() if np.ndim(base) else float(new)
    return params


def samples(spec: dict) -> np.ndarray:
    """The Saltelli samples of the spec's factors (rows: N (D + 2), deterministic in its seed)."""
    from SALib.sample import sobol as sobol_sample

    return sobol_sample.sample(
        spec['problem'], spec['n'], calc_second_order=False, seed=spec['seed']
    )


def keep_controllers(spec: dict, names: str) -> None:
    """``--controllers``: only these of the sweep's controllers (a SensitivitySpecError for one
    the sweep does not have)."""
    wanted = [n.strip() for n in names.split(',') if n.strip()]
    known = spec['sweep'].controllers
    unknown = [n for n in wanted if n not in known]
    if unknown or not wanted:
        raise SensitivitySpecError(
            f'--controllers {names}: unknown {", ".join(unknown) or "(none given)"}; the spec has '
            f'{", ".join(known)}'
        )
    spec['sweep'].controllers = {n: known[n] for n in wanted}


def sample_cases(spec: dict) -> tuple[np.ndarray, list[dict]]:
    """The Saltelli samples (:func:`samples`) and, per controller of the sweep, one case per
    sample (``sample`` and the factor values among its axes)."""
    from quad_ftc_experiment.sweep.spec import case_id, generate_cases

    x = samples(spec)
    bases = {}
    for case in generate_cases(spec['sweep']):
        bases.setdefault(case['axes']['controller'], case)
    cases = []
    for controller, base in bases.items():
        for i, values in enumerate(x):
            case = copy.deepcopy(base)
            case.pop('link', None)
            case['parameters'] = apply_factors(base['parameters'], spec['factors'], values)
            case['axes'] = {
                'profile': base['axes']['profile'],
                'controller': controller,
                'sample': float(i),
                **{name: float(v) for name, v in zip(spec['factors'], values)},
            }
            case['case_id'] = case_id(case)
            cases.append(case)
    return x, cases


def sobol_indices(spec: dict, x: np.ndarray, rows: list[dict]) -> dict:
    """``{controller: {metric: {S1, S1_conf, ST, ST_conf} per factor}}`` from the rows (every
    sample of a controller flown; a diverged or failed flight has no index: NaN for all)."""
    from SALib.analyze import sobol

    by_controller: dict[str, dict[int, dict]] = {}
    for r in rows:
        by_controller.setdefault(r['controller'], {})[int(r['sample'])] = r
    out = {}
    for controller, by_sample in by_controller.items():
        out[controller] = {}
        for metric in spec['metrics']:
            y = np.array([_value(by_sample.get(i), metric) for i in range(len(x))])
            if not np.all(np.isfinite(y)):
                missing = int(np.sum(~np.isfinite(y)))
                out[controller][metric] = {'missing': missing}
                continue
            si = sobol.analyze(
                spec['problem'],
                y,
                calc_second_order=False,
                seed=spec['seed'],
                print_to_console=False,
            )
            out[controller][metric] = {
                name: {k: float(si[k][j]) for k in ('S1', 'S1_conf', 'ST', 'ST_conf')}
                for j, name in enumerate(spec['factors'])
            }
    return out


def _value(row: dict | None, metric: str) -> float:
    if row is None or row.get('status') != 'ok' or row.get(metric) is None:
        return math.nan
    return float(row[metric])


def report_lines(spec: dict, indices: dict, rows: list[dict], wall_s: float) -> list[str]:
    """report.md: per controller and metric, the first-order and total indices with their 95 %
    intervals, and the factors' ranges."""
    flights = len(rows)
    lines = [
        f'# Sensitivity: {spec["path"].stem}',
        '',
        f'Sobol indices (Saltelli sampling, N = {spec["n"]}, {len(spec["factors"])} factors, no '
        f'second order: {flights} flights'
        + ('' if math.isnan(wall_s) else f' in {wall_s:.0f} s')
        + '), bootstrap 95 % intervals. S1: the '
        "share of the metric's variance a factor explains alone; ST: with all its interactions.",
        '',
        '| factor | kind | range | sets |',
        '|---|---|---|---|',
    ]
    for name, f in spec['factors'].items():
        sets = '; '.join(f'{node}: {", ".join(ps)}' for node, ps in f['sets'].items())
        lo, hi = f['bounds']
        lines.append(f'| {name} | {f["kind"]} | [{lo:g}, {hi:g}] | {sets} |')
    for controller, by_metric in indices.items():
        lines += ['', f'## {controller}', '']
        for metric, by_factor in by_metric.items():
            if 'missing' in by_factor:
                lines.append(
                    f'{metric}: {by_factor["missing"]} flights without a value (no index)'
                )
                continue
            lines += [f'**{metric}**', '', '| factor | S1 | ST |', '|---|---|---|']
            ranked = sorted(by_factor.items(), key=lambda kv: -kv[1]['ST'])
            for name, s in ranked:
                lines.append(
                    f'| {name} | {s["S1"]:.3f} +- {s["S1_conf"]:.3f} | '
                    f'{s["ST"]:.3f} +- {s["ST_conf"]:.3f} |'
                )
            lines.append('')
        lines.append(f'![total indices of {controller}](fig_sobol_{controller}.png)')
    return lines


def figure(indices_of_controller: dict, controller: str, out: Path) -> Path:
    """Bars of the total (and first-order) index of each factor, one panel per metric."""
    from quad_ftc_experiment.analysis.plotting import pyplot

    plt = pyplot()
    metrics = [m for m, v in indices_of_controller.items() if 'missing' not in v]
    fig, axes = plt.subplots(1, max(1, len(metrics)), figsize=(3.2 * max(1, len(metrics)), 3.2))
    axes = np.atleast_1d(axes)
    for ax, metric in zip(axes, metrics):
        names = list(indices_of_controller[metric])
        s = indices_of_controller[metric]
        pos = np.arange(len(names))
        ax.bar(
            pos - 0.2,
            [s[n]['ST'] for n in names],
            0.4,
            yerr=[s[n]['ST_conf'] for n in names],
            label='ST',
        )
        ax.bar(
            pos + 0.2,
            [s[n]['S1'] for n in names],
            0.4,
            yerr=[s[n]['S1_conf'] for n in names],
            label='S1',
        )
        ax.set_xticks(pos, names, rotation=60, ha='right', fontsize=7)
        ax.set_title(metric, fontsize=8)
        ax.set_ylim(bottom=0)
    axes[0].legend(fontsize=7)
    fig.suptitle(controller, fontsize=9)
    fig.tight_layout()
    path = out / f'fig_sobol_{controller}.png'
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def parse_args(argv):
    ap = argparse.ArgumentParser(prog='sensitivity', description=__doc__.splitlines()[0])
    ap.add_argument('spec', help='a name in scenarios/sensitivity/ or a YAML path')
    ap.add_argument('--n', type=int, help="Saltelli's N (a power of two; default: the spec's)")
    ap.add_argument('--workers', type=int, help='LocalCluster workers (default: one per core)')
    ap.add_argument('--scheduler', help='a Dask scheduler address instead of a LocalCluster')
    ap.add_argument('--out', type=Path, help='output directory (default runs/sensitivity-...)')
    ap.add_argument('--resume', action='store_true', help='continue the study in --out')
    ap.add_argument(
        '--controllers',
        help="comma-separated controllers of the spec's sweep to study (default: all of them)",
    )
    ap.add_argument(
        '--reanalyse', action='store_true',
        help="the indices again from --out's cases.csv, without flying (after a change of the "
        "spec's metrics; the rows are matched by controller and sample)",
    )  # fmt: skip
    return ap.parse_args(argv)


def reanalyse(spec: dict, x: np.ndarray, out: Path) -> int:
    """``--reanalyse``: indices, figures and report from the rows already in ``out/cases.csv``
    (every sample's row, whatever its case id: the id hashes the whole configuration, which a new
    parameter of a node changes without changing the flight)."""
    from quad_ftc_experiment.sweep.table import read_rows

    path = out / 'cases.csv'
    if not path.exists():
        print(f'sensitivity: error: {path}: no study to reanalyse', file=sys.stderr)
        return 2
    _columns, rows = read_rows(path)
    expected = len(sample_cases(spec)[1])
    if len(rows) != expected:
        print(
            f'sensitivity: error: {path}: {len(rows)} rows, the spec has {expected} flights',
            file=sys.stderr,
        )
        return 2
    write_results(spec, x, rows, out, wall_s=math.nan)
    print(f'sensitivity: report {out / "report.md"} (reanalysed)', file=sys.stderr)
    return 0


def write_results(spec: dict, x: np.ndarray, rows: list, out: Path, wall_s: float) -> None:
    indices = sobol_indices(spec, x, rows)
    (out / 'sobol.json').write_text(json.dumps({'n': spec['n'], 'indices': indices}, indent=1))
    for controller, by_metric in indices.items():
        figure(by_metric, controller, out)
    (out / 'report.md').write_text('\n'.join(report_lines(spec, indices, rows, wall_s)))


def main(argv=None) -> int:
    import datetime as dt

    from quad_ftc_experiment.config import paths
    from quad_ftc_experiment.sweep.case import column_names
    from quad_ftc_experiment.sweep.engine import Progress, engine, fly
    from quad_ftc_experiment.sweep.table import Journal, TableError, columns_for

    args = parse_args(argv)
    stamp = dt.datetime.now().strftime('%Y%m%d-%H%M%S')
    out = args.out or paths.runs_dir() / f'sensitivity-{Path(args.spec).stem}-{stamp}'
    try:
        spec = load_spec(args.spec, out)
        if args.n is not None:
            spec['n'] = int(args.n)
        if args.controllers:
            keep_controllers(spec, args.controllers)
        x, cases = sample_cases(spec)
    except SensitivitySpecError as exc:
        print(f'sensitivity: error: {exc}', file=sys.stderr)
        return 2
    if args.reanalyse:
        return reanalyse(spec, x, out)
    n_faults = 2 if spec['sweep'].second_fault is not None else 1
    axes = ['profile', 'controller', 'sample', *spec['factors']]
    columns = columns_for(axes, column_names(spec['sweep'].metrics, n_faults))
    try:
        journal = Journal(out / 'cases.csv', columns, resume=args.resume)
    except TableError as exc:
        print(f'sensitivity: error: {exc}', file=sys.stderr)
        return 2
    todo = [c for c in cases if c['case_id'] not in journal.done]
    print(f'sensitivity: {len(cases)} flights ({len(todo)} to fly) -> {out}', file=sys.stderr)
    t0 = time.monotonic()
    try:
        with engine(args.workers, args.scheduler) as (client, description):
            print(f'sensitivity: engine: {description}', file=sys.stderr)
            progress = Progress(len(cases), len(cases) - len(todo))
            fly(client, todo, journal, progress=progress)
            progress.close()
    except KeyboardInterrupt:
        print(f'sensitivity: interrupted; continue with --resume --out {out}', file=sys.stderr)
        return 130
    finally:
        journal.close()
    write_results(spec, x, journal.rows, out, time.monotonic() - t0)
    print(f'sensitivity: report {out / "report.md"}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
