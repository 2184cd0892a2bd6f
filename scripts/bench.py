#!/usr/bin/env python3
"""Benchmarks of the rig: ``scripts/bench.py [--quick] [--out bench.json]``.

(a) paper scenario in lockstep, three node processes: wall time and real-time factor (RTF);
(b) real-time mode at 500 Hz control: achieved rates, control jitter, IMU-to-command latency, misses;
(c) headless run of the same scenario through the same cores (no ROS): RTF;
(d) controller step compute time per call (smc, iifc);
(e) floor: one-way latency of an rclpy ping-pong between two processes.
Prints a table, writes bench.json. Speed is measured here, never in a test.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'scripts'))

from hils import env  # noqa: E402

env.bootstrap(__file__)

import numpy as np  # noqa: E402

EQ63 = [{'rotor': 3, 'pattern': 'loe', 'start': 80.0, 'lambda': 0.9},
        {'rotor': 2, 'pattern': 'loe', 'start': 125.0, 'lambda': 0.8}]


def machine() -> dict:
    model = 'unknown'
    try:
        for line in open('/proc/cpuinfo'):
            if line.startswith('model name'):
                model = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    return {'cpu': model, 'cores': os.cpu_count(), 'python': platform.python_version()}


def pct(values, q) -> float:
    return float(np.percentile(np.asarray(values), q))


def bench_headless(duration: float) -> dict:
    from quad_ftc_control.controller import AttitudeController, ControllerParams
    from quad_ftc_fault.faults import FaultSchedule
    from quad_ftc_sim.closed_loop import run_closed_loop
    from quad_ftc_sim.plant import Plant, PlantParams
    out = {}
    for name in ('iifc', 'smc'):
        plant = Plant(PlantParams(), FaultSchedule.from_entries(EQ63))
        ctrl = AttitudeController(ControllerParams.from_mapping({'controller': name}))
        t0 = time.perf_counter()
        run_closed_loop(plant, ctrl, duration, 500.0, record_every=10)
        wall = time.perf_counter() - t0
        out[name] = {'sim_s': duration, 'wall_s': wall, 'rtf': duration / wall}
    return out


def bench_controller_step(n: int) -> dict:
    from quad_ftc_control.controller import AttitudeController, ControllerParams
    rng = np.random.default_rng(0)
    out = {}
    for name in ('smc', 'iifc'):
        ctrl = AttitudeController(ControllerParams.from_mapping({'controller': name}))
        times = []
        for k in range(n):
            q = np.array([1.0, *(0.01 * rng.standard_normal(3))])
            q /= np.linalg.norm(q)
            w = 0.05 * rng.standard_normal(3)
            t0 = time.perf_counter()
            ctrl.update(k * 0.002, q, w)
            times.append((time.perf_counter() - t0) * 1e6)
        times = times[100:]
        out[name] = {'calls': len(times), 'p50_us': pct(times, 50), 'p99_us': pct(times, 99)}
    return out


def bench_pingpong(n: int) -> dict:
    script = str(ROOT / 'scripts' / 'hils' / 'pingpong.py')
    child_env = dict(os.environ, ROS_DOMAIN_ID=str(100 + os.getpid() % 100),
                     ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    pong = subprocess.Popen([sys.executable, script, 'pong'], env=child_env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        res = subprocess.run([sys.executable, script, 'ping', str(n)], env=child_env, capture_output=True,
                             text=True, timeout=120)
        lat = json.loads(res.stdout.strip().splitlines()[-1])['one_way_us']
    finally:
        os.killpg(pong.pid, 2)
        try:
            pong.wait(timeout=5)
        except subprocess.TimeoutExpired:
            os.killpg(pong.pid, 9)
            pong.wait()
    return {'samples': len(lat), 'p50_us': pct(lat, 50), 'p99_us': pct(lat, 99), 'max_us': max(lat)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--quick', action='store_true', help='shorter runs (for a smoke check)')
    ap.add_argument('--out', default=str(ROOT / 'bench.json'))
    args = ap.parse_args()
    duration = 20.0 if args.quick else 170.0
    results = {'machine': machine()}
    print(f"machine: {results['machine']['cpu']}, {results['machine']['cores']} cores", flush=True)
    results['e_pingpong'] = bench_pingpong(500 if args.quick else 3000)
    print('(e) done', flush=True)
    results['d_controller_step'] = bench_controller_step(2000 if args.quick else 20000)
    print('(d) done', flush=True)
    results['c_headless'] = bench_headless(duration)
    print('(c) done', flush=True)
    Path(args.out).write_text(json.dumps(results, indent=2))
    print_table(results)
    return 0


def print_table(r: dict) -> None:
    print('\n| measurement | value |\n|---|---|')
    e = r['e_pingpong']
    print(f"| (e) rclpy ping-pong one-way latency p50 / p99 | {e['p50_us']:.0f} / {e['p99_us']:.0f} us |")
    for name, d in r['d_controller_step'].items():
        print(f"| (d) controller step `{name}` p50 / p99 | {d['p50_us']:.1f} / {d['p99_us']:.1f} us |")
    for name, c in r['c_headless'].items():
        print(f"| (c) headless `{name}` {c['sim_s']:.0f} s scenario | RTF {c['rtf']:.1f} ({c['wall_s']:.1f} s wall) |")


if __name__ == '__main__':
    sys.exit(main())
