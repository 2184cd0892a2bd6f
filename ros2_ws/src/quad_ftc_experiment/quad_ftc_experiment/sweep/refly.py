"""A few points of a link sweep re-flown in real time through the real link node, beside the
headless link model: do the model and the real link agree?

``python -m quad_ftc_experiment.sweep.refly SPEC [--points N] [--sweep-out DIR] [--hosts split]
[--out FILE]``: picks the cases of SPEC (a sweep spec with a ``link`` block, e.g. ``link``) whose
axes match ``--profile``, ``--controllers``, ``--seed``, jitter 0 and the delays and losses given,
and flies each through the node processes in real time (``launcher.run_one``, recording, the
link node between plant and controller, split hosts when permitted). For each it reports:

* the real-time flight's metrics, from its bag (the sweep's own metrics, sweep.case);
* ``replay``: the largest attitude difference between the real-time flight and its headless
  replay from its records (analysis.realtime_replay): zero (bit for bit), or the records are
  wrong;
* ``model``: the headless link model (quad_ftc_sim.closed_loop.run_over_link) with the same
  controller and faults, at the one-way delay that gives the real run's median round trip (half
  its median IMU-to-command latency: the plant applies the newest command at the first deadline
  after it arrives, in both); the losses as configured, the jitter none;
* ``sweep``: the sweep's own row at the configured delay, when ``--sweep-out`` holds its table
  (it has no node processing in its round trip, so it is the optimistic bound).

The real run's round trip is the configured delay both ways plus what the nodes and DDS take (the
bench's link part measures it), so the real link agrees with the model at the measured delay, not
at the configured one: the table shows both.
"""

from __future__ import annotations

import argparse
import copy
import io
import json
from pathlib import Path
import sys
import tempfile

DEFAULT_DELAYS_S = (0.0, 0.002, 0.006)
DEFAULT_LOSSES = (0.0, 0.1)


def pick_cases(spec, profile: str, controllers, seed: int, delays, losses) -> list[dict]:
    """The spec's cases on ``profile`` with ``controllers``, ``seed``, no jitter, and a delay in
    ``delays`` and a loss in ``losses`` (in that order)."""
    from quad_ftc_experiment.sweep.spec import generate_cases

    chosen = []
    for case in generate_cases(spec):
        axes = case['axes']
        if (
            case.get('link') is not None
            and axes['profile'] == profile
            and axes['controller'] in controllers
            and int(axes['seed']) == seed
            and float(axes['link_jitter_s']) == 0.0
            and float(axes['link_delay_s']) in delays
            and float(axes['link_loss']) in losses
        ):
            chosen.append(case)
    return sorted(
        chosen,
        key=lambda c: (
            c['axes']['controller'],
            float(c['axes']['link_delay_s']),
            float(c['axes']['link_loss']),
        ),
    )


def flat_link(case: dict) -> dict:
    """The case's link as a scenario's ``link`` key holds it (``imu.delay_s``, ...), seeded as
    the sweep's headless model is (sweep.case.case_link: the plant's seed)."""
    flat = {'seed': int(case['parameters']['plant']['seed'])}
    for prefix, params in case['link'].items():
        flat.update({f'{prefix}.{k}': v for k, v in params.items()})
    return flat


def fly_realtime(case: dict, run_dir: Path, hosts: str) -> Path:
    """The case in real time through the link node; the run directory."""
    from quad_ftc_experiment.config.scenario import check_link
    from quad_ftc_experiment.host import domains
    from quad_ftc_experiment.host.realtime import RT_PRIORITY
    from quad_ftc_experiment.runner import launcher
    from quad_ftc_experiment.sweep.spec import ros_scenario

    scenario = ros_scenario(case, case['spec'])
    scenario['link'] = check_link('refly', flat_link(case))
    scenario['hosts'] = hosts
    domain = domains.allocate(*domains.SWEEP_RANGE)
    try:
        launcher.run_one(
            scenario,
            case['law'],
            run_dir,
            realtime=True,
            record=True,
            domain_id=domain,
            stream=io.StringIO(),
            rt_priority=RT_PRIORITY,
        )
    finally:
        domains.release(domain)
    return run_dir


def model_row(case: dict, params: dict, one_way_s: float) -> dict:
    """The headless link model of the case with the real run's ``params`` (its effective
    parameters) at ``one_way_s`` each way, the case's losses, no jitter."""
    from quad_ftc_experiment.sweep.case import fly_headless

    model = copy.deepcopy(case)
    model['parameters'] = params
    for direction in model['link'].values():
        direction['delay_s'] = one_way_s
        direction['jitter_s'] = 0.0
    return fly_headless(model)


def refly_case(case: dict, tmp: Path, hosts: str, sweep_rows: dict) -> dict:
    """One point: the real-time flight's metrics, its replay error, the model's and the
    sweep's."""
    from quad_ftc_common.status import read_status
    from quad_ftc_experiment.analysis.realtime_replay import replay_run
    from quad_ftc_experiment.bags.reader import load_run
    from quad_ftc_experiment.sweep.case import metrics_from_bag

    run_dir = fly_realtime(case, tmp / case['case_id'], hosts)
    run = load_run(run_dir / 'bag')  # once, for the metrics, the replay and the parameters
    real = metrics_from_bag(case, run_dir / 'bag', run)
    replay = replay_run(run_dir, run)
    status = read_status(run_dir / 'status' / 'plant.json')['realtime']
    latency_s = status['imu_to_command_latency_us']['p50'] * 1e-6
    params = run.run_info['parameters']
    model = model_row(case, params, latency_s / 2.0)
    axes = case['axes']
    return {
        'controller': axes['controller'],
        'profile': axes['profile'],
        'delay_s': float(axes['link_delay_s']),
        'loss': float(axes['link_loss']),
        'latency_p50_ms': latency_s * 1e3,
        'missed': status['missed_deadlines'],
        'replay_q_error': replay['max_q_error'],
        'real': _summary(real),
        'model': _summary(model),
        'sweep': _summary(sweep_rows.get(case['case_id'])),
    }


def _summary(row: dict | None) -> dict | None:
    if row is None:
        return None
    keys = ('status', 'success', 'max_error_deg', 'recovery_time_s', 'final_error_deg')
    return {k: row.get(k) for k in keys}


def sweep_table(sweep_out: Path | None) -> dict:
    """{case_id: row} of a sweep's journal (empty without one)."""
    if sweep_out is None:
        return {}
    from quad_ftc_experiment.sweep.table import read_rows

    _columns, rows = read_rows(Path(sweep_out) / 'cases.csv')
    return {r['case_id']: r for r in rows}


def table_lines(rows: list[dict]) -> list[str]:
    """The comparison as a markdown table."""

    def cell(s):
        if s is None:
            return '-'
        mark = 'ok' if s['success'] else 'fail'
        return f'{s["max_error_deg"]:.3f} ({mark})'

    lines = [
        '| controller | profile | delay one-way [ms] | loss | real round trip p50 [ms] | '
        'max error [deg]: real time | model at the real round trip | sweep at the configured '
        'delay | replay error |',
        '|---|---|---|---|---|---|---|---|---|',
    ]
    for r in rows:
        lines.append(
            f'| {r["controller"]} | {r["profile"]} | {r["delay_s"] * 1e3:g} | {r["loss"]:g} | '
            f'{r["latency_p50_ms"]:.2f} | {cell(r["real"])} | {cell(r["model"])} | '
            f'{cell(r["sweep"])} | {r["replay_q_error"]:.1e} |'
        )
    return lines


def main(argv=None) -> int:
    from quad_ftc_experiment.host import netns
    from quad_ftc_experiment.sweep.spec import load_spec

    ap = argparse.ArgumentParser(prog='refly', description=__doc__.splitlines()[0])
    ap.add_argument('spec', nargs='?', default='link')
    ap.add_argument('--profile', default='rig')
    ap.add_argument('--controllers', default='iifc,pid')
    ap.add_argument('--seed', type=int, default=1)
    ap.add_argument('--delays-ms', default=','.join(f'{d * 1e3:g}' for d in DEFAULT_DELAYS_S))
    ap.add_argument('--losses', default=','.join(f'{x:g}' for x in DEFAULT_LOSSES))
    ap.add_argument('--sweep-out', type=Path, help="the sweep's output directory (its table)")
    ap.add_argument(
        '--hosts',
        choices=('split', 'local'),
        default=None,
        help='default: split when permitted, else local',
    )
    ap.add_argument('--out', type=Path, help='write the rows as JSON here')
    args = ap.parse_args(argv)
    hosts = args.hosts or ('split' if netns.why_not_possible() is None else 'local')
    cases = pick_cases(
        load_spec(args.spec),
        args.profile,
        args.controllers.split(','),
        args.seed,
        [float(d) * 1e-3 for d in args.delays_ms.split(',')],
        [float(x) for x in args.losses.split(',')],
    )
    if not cases:
        print('refly: no case of the spec matches', file=sys.stderr)
        return 2
    sweep_rows = sweep_table(args.sweep_out)
    rows = []
    with tempfile.TemporaryDirectory(prefix='refly_') as tmp:
        for i, case in enumerate(cases):
            print(f'refly: {i + 1}/{len(cases)} {case["case_id"]} {case["axes"]}', flush=True)
            rows.append(refly_case(case, Path(tmp), hosts, sweep_rows))
    print(f'hosts {hosts}')
    print('\n'.join(table_lines(rows)))
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
