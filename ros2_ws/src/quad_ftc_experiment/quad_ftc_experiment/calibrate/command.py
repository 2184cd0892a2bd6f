"""Fit the plant to a recorded flight, ``calibrate --bag BAG --fit a,b,c [--out DIR]``, or to the
paper's published numbers, ``calibrate --target paper [--spec NAME] [--out DIR]``.

Writes ``<out>/plant_fit.yaml`` (a plant params overlay; with ``--target paper`` also
``controller_fit.yaml``), ``<out>/fit.json`` and ``<out>/report.md``; docs/calibration.md says
how each parameter is estimated. Exit codes: 0
done, 2 bad input (a one-line error), 130 interrupted (the checkpoint in the out dir resumes it).
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
from types import SimpleNamespace

from quad_ftc_experiment.calibrate.parameters import CATALOGUE, CalibrationError
from quad_ftc_experiment.calibrate.shooting import DEFAULT_HORIZON

DEFAULT_GENERATIONS = 80


def parse_args(argv):
    known = ', '.join(q.name for q in CATALOGUE)
    ap = argparse.ArgumentParser(prog='calibrate', description=__doc__.split('\n\n')[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument('--bag', help='a recorded run (rosbag2 directory) to fit the plant to')
    mode.add_argument(
        '--target', choices=['paper'],
        help='fit to the paper: Table 1 and the Section 4 swings, both controllers',
    )  # fmt: skip
    ap.add_argument(
        '--spec', default='paper_target',
        help='--target: a name in scenarios/calibration/ or a YAML path (default paper_target)',
    )  # fmt: skip
    ap.add_argument('--fit', help=f'parameters to fit, comma separated, from: {known}')
    ap.add_argument('--start', help='start values, e.g. motor_time_constant=0.03,thrust_scale=1')
    ap.add_argument(
        '--bounds',
        help='bounds, e.g. command_delay_steps=0:8,thrust_scale[2]=0.7:1.1',
    )
    ap.add_argument('--out', help='output directory (default: runs/calibrate/<bag name>)')
    ap.add_argument(
        '--seed', type=int, help="seed of the search (default 0; --target: the spec's)"
    )
    ap.add_argument('--workers', type=int, help='LocalCluster worker processes (default: CPUs)')
    ap.add_argument('--scheduler', help='a Dask scheduler address instead of a LocalCluster')
    ap.add_argument(
        '--generations', type=int,
        help=f"CMA-ES generations at most (default {DEFAULT_GENERATIONS}; --target: the spec's)",
    )  # fmt: skip
    ap.add_argument('--popsize', type=int, help="CMA-ES population (default: cma's, 4+3 ln n)")
    ap.add_argument(
        '--horizon', type=int, default=DEFAULT_HORIZON,
        help=f'shooting horizon [control steps] (default {DEFAULT_HORIZON})',
    )  # fmt: skip
    ap.add_argument(
        '--ignore-topic', action='append', default=[],
        choices=['rotors/state', 'ground_truth/odometry'],
        help='an optional topic not to use (as if the bag had not recorded it)',
    )  # fmt: skip
    ap.add_argument('--fresh', action='store_true', help='ignore a checkpoint in the out dir')
    return ap.parse_args(argv)


def _say(text: str) -> None:
    print(f'calibrate: {text}', file=sys.stderr, flush=True)


def run(args) -> dict:
    """The calibration of ``args`` (parse_args); returns fit.json's content."""
    from quad_ftc_experiment.calibrate import outputs, problem
    from quad_ftc_experiment.calibrate.flight import load_flight
    from quad_ftc_experiment.calibrate.parameters import parse_fit

    if args.target:
        return run_target(args)
    if args.seed is None:
        args.seed = 0
    if args.generations is None:
        args.generations = DEFAULT_GENERATIONS
    if not args.fit:
        raise CalibrationError('--bag needs --fit NAMES')
    if args.horizon < 1 or args.generations < 1:
        raise CalibrationError('--horizon and --generations must be at least 1')
    components = parse_fit(args.fit, args.start, args.bounds)
    flight = load_flight(args.bag, tuple(args.ignore_topic))
    out = Path(args.out or Path('runs') / 'calibrate' / Path(args.bag).resolve().name)
    out.mkdir(parents=True, exist_ok=True)
    _say(
        f'{flight.path}: {flight.steps} control steps at {flight.control_rate:g} Hz, topics '
        f'{", ".join(flight.uses())}; fitting {", ".join(c.label for c in components)}'
    )
    options = SimpleNamespace(
        seed=args.seed, workers=args.workers, scheduler=args.scheduler,
        generations=args.generations, popsize=args.popsize, horizon=args.horizon, out=out,
        fresh=args.fresh,
    )  # fmt: skip
    fit = problem.fit_bag(flight, components, options, sys.stderr)
    doc = outputs.write_outputs(out, fit, problem.fitted_plant_values(fit))
    for label, p in doc['parameters'].items():
        sd = '' if p['uncertainty'] is None else f' +- {p["uncertainty"]:.3g}'
        _say(f'{label} = {p["value"]:.6g}{sd} {p["unit"]}')
    _say(f'wrote {out / "plant_fit.yaml"}, fit.json, report.md')
    return doc


def run_target(args) -> dict:
    """``--target paper``: the search of calibrate.paper_target, then its outputs."""
    from quad_ftc_experiment.calibrate import paper_report, paper_target

    if args.fit or args.start or args.bounds:
        raise CalibrationError(
            '--target takes its parameters from --spec, not --fit/--start/--bounds'
        )
    out = Path(args.out or Path('runs') / 'calibrate' / 'paper')
    target = paper_target.load_target(args.spec, out)
    options = SimpleNamespace(
        seed=target['seed'] if args.seed is None else args.seed,
        generations=args.generations or target['generations'],
        popsize=args.popsize or target['popsize'], workers=args.workers,
        scheduler=args.scheduler, out=out, fresh=args.fresh,
    )  # fmt: skip
    if options.generations < 1:
        raise CalibrationError('--generations must be at least 1')
    _say(
        f'{target["path"]}: fitting {", ".join(target["factors"])} to Table 1 and Section 4 '
        f'(both controllers, {options.generations} generations at most)'
    )
    result = paper_target.fit_paper(target, options, sys.stderr)
    doc = paper_report.write_outputs(out, target, result)
    for name, p in doc['parameters'].items():
        _say(f'{name} = {p["value"]:.6g}')
    _say(
        f'distance {doc["cost"]:.4g} (start {doc["start_cost"]:.4g}); '
        f'{doc["table1_within_goal"]} of 12 Table 1 numbers within the goal'
    )
    _say(f'wrote {out}/plant_fit.yaml, controller_fit.yaml, fit.json, report.md')
    return doc


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        run(args)
    except CalibrationError as exc:
        print(f'calibrate: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        _say('interrupted; run the same command again to resume from the checkpoint')
        return 130
    return 0
