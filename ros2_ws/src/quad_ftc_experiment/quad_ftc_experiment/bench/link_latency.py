"""Real time across the link: the IMU-to-command latency and the missed deadlines of real-time
runs, local, on split hosts, and on split hosts through the link node with a few impairments,
with this machine's own floor beside them.

``python -m quad_ftc_experiment.bench.link_latency [--duration S] [--out FILE]`` (also the
``link`` part of ``scripts/bench.py``). Each configuration is one real-time run of the paper
scenario with the proposed controller (``run_experiment --realtime``, recording on); its numbers
come from the plant's status: the latency from each sample's stamp to the reception of its answer
(p50, p99, max), the missed deadlines per minute, and the late answers that acted (the latch rule,
docs/interfaces.md). The floor is the raw ping-pong of bench.pingpong (the wait-set path with
serialised bytes, as the nodes send their per-step messages), once on this host and once across the
split topology's veth pair: its round trip (twice the one-way time) is what a sample and its answer
cost with no node work at all. Without root (no network namespaces) the split rows are skipped and
say so.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import subprocess
import sys
import tempfile

import numpy as np
import yaml

from quad_ftc_experiment.host import domains, netns, processes

# (name, run_experiment arguments, link node parameters or None)
CONFIGURATIONS = (
    ('local', [], None),
    ('split', ['--hosts', 'split'], None),
    (
        'split + 1 ms each way',
        ['--hosts', 'split'],
        {'imu': {'delay_s': 0.001}, 'thrust_cmd': {'delay_s': 0.001}},
    ),
    (
        'split + 1 ms, 0.5 ms jitter, 5 % loss each way',
        ['--hosts', 'split'],
        {
            'seed': 1,
            'imu': {
                'delay_s': 0.001,
                'jitter_s': 0.0005,
                'loss_model': 'bernoulli',
                'loss_prob': 0.05,
            },
            'thrust_cmd': {
                'delay_s': 0.001,
                'jitter_s': 0.0005,
                'loss_model': 'bernoulli',
                'loss_prob': 0.05,
            },
        },
    ),
    (
        'split + 5 % loss each way, best effort',
        ['--hosts', 'split', '--control-qos', 'best_effort'],
        {
            'seed': 2,
            'imu': {'loss_model': 'bernoulli', 'loss_prob': 0.05},
            'thrust_cmd': {'loss_model': 'bernoulli', 'loss_prob': 0.05},
        },
    ),
)
PINGS = 2000  # samples of each floor


def realtime_row(status: dict) -> dict:
    """One configuration's numbers from the plant's final status."""
    rt = status['realtime']
    lat = rt['imu_to_command_latency_us'] or {}
    minutes = rt['wall_s'] / 60.0
    return {
        'deadlines': rt['steps'],
        'missed': rt['missed_deadlines'],
        'missed_per_min': rt['missed_deadlines'] / minutes if minutes else None,
        'late_answers_applied': rt.get('late_answers_applied'),
        'latency_p50_us': lat.get('p50'),
        'latency_p99_us': lat.get('p99'),
        'latency_max_us': lat.get('max'),
        'command_gaps_over_20ms': (rt.get('command_gaps') or {}).get('count'),
    }


def run_configuration(
    tmp: Path, index: int, name: str, extra: list, link: dict | None, duration: float
) -> dict:
    """One real-time run of the paper scenario (iifc) in configuration ``name`` (number
    ``index``)."""
    from quad_ftc_common.status import read_status
    from quad_ftc_experiment.bench.runs import (
        LAUNCHER_STOP_STEPS,
        LAUNCHER_TIMEOUT_S,
        launcher_command,
        paper_scenario,
    )

    args = ['--realtime', '--controller', 'iifc', *extra]
    if link is not None:
        link_file = tmp / f'link_{index}.yaml'
        link_file.write_text(yaml.safe_dump(link))
        args += ['--link', str(link_file)]
    out = tmp / f'run_{index}'
    cmd = launcher_command(paper_scenario(tmp), out, duration, args)
    res = processes.run(cmd, timeout=LAUNCHER_TIMEOUT_S, steps=LAUNCHER_STOP_STEPS)
    if res.returncode != 0:
        raise RuntimeError(f'{" ".join(cmd)} exited {res.returncode}:\n{res.stderr[-1500:]}')
    row = realtime_row(read_status(out / 'iifc' / 'status' / 'plant.json'))
    return {'configuration': name, 'link': link, **row}


def _pingpong(n: int, ping_env: dict, pong_env: dict, ping_ns=None, pong_ns=None) -> dict:
    """``n`` raw pings from ``ping_env`` (in network namespace ``ping_ns``) to a pong in
    ``pong_env`` (``pong_ns``): the round trip [us] (p50, p99, max)."""
    script = [sys.executable, '-m', 'quad_ftc_experiment.bench.pingpong']

    def into(name):
        fd = netns.open_namespace(name) if name else None

        def preexec():
            processes.die_with_parent()
            if fd is not None:
                netns.enter(fd)

        return preexec

    pong = processes.start(
        [*script, 'pong', 'raw'],
        into(pong_ns),
        env=pong_env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        res = processes.run(
            [*script, 'ping', str(n), 'raw'], timeout=180, preexec=into(ping_ns), env=ping_env
        )
        one_way = json.loads(res.stdout.strip().splitlines()[-1])['one_way_us']
    finally:
        processes.stop_group(pong)
    rtt = 2.0 * np.asarray(one_way)
    return {
        'round_trip_p50_us': float(np.percentile(rtt, 50)),
        'round_trip_p99_us': float(np.percentile(rtt, 99)),
        'round_trip_max_us': float(rtt.max()),
        'samples': int(rtt.size),
    }


def floors(tmp: Path, split: bool) -> dict:
    """The raw ping-pong round trip on this host, and across the split topology if ``split``."""
    from quad_ftc_experiment.runner.launcher import child_env

    domain = domains.allocate(*domains.SWEEP_RANGE)
    try:
        env = child_env(domain, tmp)
        out = {'local': _pingpong(PINGS, env, env)}
        if split:
            with netns.split_topology(domain) as topo:
                envs = {
                    side: child_env(domain, tmp, side, address)
                    for side, address in topo.addresses.items()
                }
                names = topo.namespaces
                out['split'] = _pingpong(
                    PINGS, envs['plant'], envs['controller'], names['plant'], names['controller']
                )
    finally:
        domains.release(domain)
    return out


def bench_link(duration: float) -> dict:
    """Every configuration (the split ones only where split hosts can be made) and the floors."""
    why_not = netns.why_not_possible()
    with tempfile.TemporaryDirectory(prefix='bench_link_') as tmp_name:
        tmp = Path(tmp_name)
        rows = []
        for index, (name, extra, link) in enumerate(CONFIGURATIONS):
            if '--hosts' in extra and why_not:
                rows.append({'configuration': name, 'skipped': f'split hosts {why_not}'})
                continue
            rows.append(run_configuration(tmp, index, name, extra, link, duration))
        return {'duration_s': duration, 'runs': rows, 'floor': floors(tmp, why_not is None)}


def table_lines(result: dict) -> list[str]:
    """The part's table (markdown)."""

    def fmt(x, digits=0):
        return '-' if x is None else f'{x:.{digits}f}'

    lines = [
        f'Real time across the link ({result["duration_s"]:g} s per run, iifc, paper scenario, '
        'recording):',
        '',
        '| configuration | latency p50 / p99 / max [us] | missed / min | late answers acted | '
        'gaps > 20 ms |',
        '|---|---|---|---|---|',
    ]
    for r in result['runs']:
        if 'skipped' in r:
            lines.append(f'| {r["configuration"]} | skipped: {r["skipped"]} | | | |')
            continue
        lines.append(
            f'| {r["configuration"]} | {fmt(r["latency_p50_us"])} / {fmt(r["latency_p99_us"])} / '
            f'{fmt(r["latency_max_us"])} | {fmt(r["missed_per_min"], 1)} | '
            f'{r["late_answers_applied"]} | {r["command_gaps_over_20ms"]} |'
        )
    for where, f in result['floor'].items():
        lines.append(
            f'| floor: raw ping-pong round trip, {where} | {fmt(f["round_trip_p50_us"])} / '
            f'{fmt(f["round_trip_p99_us"])} / {fmt(f["round_trip_max_us"])} | | | |'
        )
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='bench_link', description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=60.0, help='seconds per run (default 60)')
    ap.add_argument('--out', help='write the results as JSON here')
    args = ap.parse_args(argv)
    result = bench_link(args.duration)
    print('\n'.join(table_lines(result)))
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
