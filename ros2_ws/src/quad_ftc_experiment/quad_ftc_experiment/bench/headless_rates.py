"""Bench part (sweep): headless control steps per second on one core, for every built-in
controller on the ideal and the rig profile: the rate the sweep engine, the sensitivity study and
the calibration fly their cases at (one case per worker process, one worker per core).

Each case is the sweep engine's flight (quad_ftc_experiment.sweep.case.headless_flight) of eq.
(63) shortened as the sensitivity study flies it (from rest, faults at 1 s and 4 s, 8 s after the
second), timed with ``time.process_time`` (the CPU this process spent, so a busy neighbour on
another core does not count) and with the wall clock, after one untimed warm-up flight per
controller (imports, first-call caches).
"""

from __future__ import annotations

from pathlib import Path
import tempfile
import time

import yaml

CONTROLLERS = ('iifc', 'iifc_control_law', 'smc', 'pid', 'indi', 'oracle')
SPEC = {
    'base_scenario': 'paper',
    'duration': {'after_last_fault': 8.0},
    'plant_profiles': {
        'ideal': {'params_files': {'plant': ['plant.yaml'], 'controller': ['controller.yaml']}},
        'rig': {
            'params_files': {
                'plant': ['plant.yaml', 'plant_rig.yaml'],
                'controller': ['controller.yaml', 'controller_rig.yaml'],
            }
        },
    },
    'controllers': {name: {'controller': name} for name in CONTROLLERS},
    'fault': {'pattern': 'loe', 'rotor': [3], 'lambda': [0.9], 'onset_s': [1.0]},
    'second_fault': {'pattern': 'loe', 'rotor': [2], 'lambda': [0.8], 'after_s': [3.0]},
    'seeds': [1],
    'success': {
        'max_error_deg': 10.0, 'recovery_band_deg': 1.0, 'recovery_within_s': 5.0,
        'divergence_deg': 90.0,
    },
}  # fmt: skip


def cases() -> list[dict]:
    from quad_ftc_experiment.sweep.spec import generate_cases, load_spec

    with tempfile.TemporaryDirectory(prefix='quad_ftc_bench_sweep-') as tmp:
        path = Path(tmp) / 'headless_rates.yaml'
        path.write_text(yaml.safe_dump(SPEC, sort_keys=False))
        return generate_cases(load_spec(str(path)))


def bench_headless_rates(repeats: int = 1) -> dict:
    """``{profile: {controller: {steps_per_s, steps_per_s_wall, rtf, sim_s}}}``: control steps
    per CPU second of one process (the best of ``repeats`` flights), per wall second, and the
    real-time factor."""
    from quad_ftc_experiment.sweep.case import headless_flight

    out: dict = {}
    warmed = set()
    for case in cases():
        profile, controller = case['axes']['profile'], case['axes']['controller']
        if controller not in warmed:
            headless_flight(case)
            warmed.add(controller)
        steps = case['duration_s'] * float(case['parameters']['plant']['control_rate'])
        best_cpu, best_wall = float('inf'), float('inf')
        for _ in range(repeats):
            c0, w0 = time.process_time(), time.perf_counter()
            headless_flight(case)
            best_cpu = min(best_cpu, time.process_time() - c0)
            best_wall = min(best_wall, time.perf_counter() - w0)
        out.setdefault(profile, {})[controller] = {
            'sim_s': case['duration_s'],
            'steps_per_s': steps / best_cpu,
            'steps_per_s_wall': steps / best_wall,
            'rtf': case['duration_s'] / best_wall,
        }
    return out
