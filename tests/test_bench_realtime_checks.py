"""The bench's reading of real-time runs: which missed deadlines the platform watchers explain
(bench.realtime_checks), the part selection (``--parts``) and the background load, which the
bench always stops."""

from __future__ import annotations

import argparse
import os

import pytest

from quad_ftc_experiment.bench import benchmark, realtime_checks, tables
from quad_ftc_experiment.config import paths

pytestmark = pytest.mark.unit

T = 0.002  # 500 Hz control period [s]
T0 = 1000.0  # the run's start on CLOCK_MONOTONIC [s]


def test_a_miss_is_the_platforms_only_with_a_late_wake_up_in_its_two_periods():
    # watchers late 1.5 ms from 1000.0100 s (covers D_5 - 2T = 1000.006 .. D_5 = 1000.010 at
    # its end) and 3 ms from 1000.0500 s; D_k = 1000 + 0.002 k
    events = [[1000.0100, 1500.0], [1000.0500, 3000.0]]
    explained, unexplained = realtime_checks.classify_misses([5, 8, 20, 26, 27, 40], T0, T, events)
    # D_5 = 1000.010: the first span starts at its deadline -> explained
    # D_8 = 1000.016, window [1000.012, 1000.016]: the first span ended at 1000.0115 -> rig's
    # D_20 = 1000.040, window [1000.036, 1000.040]: nothing -> rig's
    # D_26 = 1000.052 and D_27 = 1000.054 lie in or after [1000.050, 1000.053] within 2 T
    # D_40 = 1000.080: nothing -> rig's
    assert explained == [5, 26, 27]
    assert unexplained == [8, 20, 40]


def test_overlapping_late_wake_ups_of_two_cpus_merge_into_one_span():
    starts, ends = realtime_checks.merged_spans([[2.0, 500.0], [1.0, 1500.0], [1.001, 200.0]])
    assert starts == [1.0, 2.0]
    assert ends == pytest.approx([1.0015, 2.0005])
    assert realtime_checks.overlaps(starts, ends, 1.0016, 1.9999) is False
    assert realtime_checks.overlaps(starts, ends, 1.0014, 1.2) is True


def run_of(missed, cpus):
    return {
        'realtime': {'missed_steps': missed, 't0_monotonic_s': T0, 'steps': 3000},
        'platform_watch': {'cpus': cpus},
    }


def test_misses_are_not_split_when_a_watcher_dropped_events():
    x = run_of([5, 8], [{'events': [[1000.01, 1500.0]]}, {'events': [], 'events_dropped': 3}])
    m = realtime_checks.run_misses('b_realtime', 'iifc', x, T)
    assert (m['missed'], m['explained'], m['unexplained']) == (2, None, 2)


def test_miss_check_reads_each_part_at_its_own_control_rate():
    watch = [{'events': [[1000.0100, 1500.0]]}]
    results = {
        'b_realtime': {'control_rate_hz': 500.0, 'runs': {'iifc': run_of([5], watch)}},
        # at 1 kHz D_5 = 1000.005, window [1000.003, 1000.005]: before the late wake-up
        'b_realtime_1k': {'control_rate_hz': 1000.0, 'runs': {'iifc': run_of([5], watch)}},
    }
    got = {m['part']: m['unexplained'] for m in realtime_checks.miss_check(results)}
    assert got == {'b_realtime': 0, 'b_realtime_1k': 1}


def test_parts_keep_the_bench_order_and_refuse_unknown_names():
    assert benchmark.part_list('bload, b,e') == ('e', 'b', 'bload')
    assert benchmark.part_list(None) == benchmark.PART_NAMES
    with pytest.raises(argparse.ArgumentTypeError, match='b2'):
        benchmark.part_list('b,b2')


def test_realtime_tags_name_repeats_and_variants():
    names = ['b_realtime', 'b_realtime_2', 'b_realtime_1k', 'b_realtime_load']
    assert [tables.realtime_tag(k) for k in names] == ['(b)', '(b#2)', '(b1k)', '(bload)']


def test_the_busy_loop_runs_inside_the_block_and_is_gone_after_it():
    with realtime_checks.BusyLoad() as load:
        pid = load.proc.pid
        os.kill(pid, 0)  # running
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    assert load.cpu_s is not None and load.cpu_s >= 0.0


def test_the_busy_loop_is_stopped_when_the_block_fails():
    with pytest.raises(RuntimeError), realtime_checks.BusyLoad() as load:
        pid = load.proc.pid
        raise RuntimeError('the part failed')
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def realtime_run(missed_steps, cpu_s):
    """One controller's real-time numbers as the bench keeps them (5 s at 500 Hz)."""
    return {
        'sim_s': 5.0,
        'final_attitude_error_deg': 0.01,
        'realtime': {
            'steps': 2500,
            'missed_deadlines': len(missed_steps),
            'missed_steps': missed_steps,
            't0_monotonic_s': T0,
        },
        'platform_watch': {'cpus': [{'events': [[1000.0100, 1500.0]]}]},
        'cpu': benchmark.cpu_per_step({'window_s': 5.0, 'cpu_s': cpu_s}, 5.0, 2500, cpus=2),
    }


def test_the_table_of_real_time_parts_alone_gives_cpu_per_period_and_the_miss_split(capsys):
    results = {
        'machine': {'cpu': 'test', 'cores': 2, 'load_at_start': [0.0, 0.0, 0.0]},
        'b_realtime': {
            'control_rate_hz': 500.0,
            'fifo': True,
            'recording': True,
            'steal_pct': 0.0,
            'runs': {'iifc': realtime_run([5, 8], {'plant': 1.0, 'recorder': 0.5})},
        },
        'b_realtime_load': {
            'control_rate_hz': 500.0,
            'fifo': True,
            'recording': True,
            'steal_pct': 0.0,
            'load': {'share_of_one_cpu': 0.9},
            'runs': {'iifc': realtime_run([], {'plant': 1.2, 'recorder': 0.5})},
        },
    }
    results['miss_check'] = realtime_checks.miss_check(results)
    tables.print_table(results)  # no (a), (c), (d), (e), (f): --parts b,bload
    out = capsys.readouterr().out
    # 1.0 s of plant CPU in a 5 s window = 0.2 of a CPU, times the 2 ms period: 400 us
    assert 'plant 400, recorder 200; total 600 us of the 2000 us period (15% of 2 CPUs)' in out
    # D_5 explained by the late wake-up at its deadline, D_8 not (as in the first test)
    assert '**1 unexplained** (first at t = 0.016 s), 1 explained' in out
    assert '2 (1 unexplained) of 2500 / 0 (0 unexplained) of 2500' in out
    assert 'background busy loop 0.90 of a CPU' in out


def test_against_reads_the_issues_figures_and_gives_each_runs_ratio():
    ref = benchmark.reference_cpu(paths.project_root() / 'docs/bench/issue25_amd_epyc.json')
    assert ref['machine'] == 'AMD EPYC'
    iifc = ref['parts']['a2_lockstep_recorded']['iifc']
    assert iifc['total_us'] == 1584 and iifc['us_per_step']['recorder'] == 568
    # a run of 792 us in all, 142 us of it the recorder's: half and a quarter of the figures
    cpu = {
        'total_us': 792.0,
        'us_per_step': {'plant': 300.0, 'controller': 350.0, 'recorder': 142},
    }
    results = {
        'machine': {'cpu': 'AMD EPYC 7B13'},
        'against': ref,
        'a2_lockstep_recorded': {'runs': {'iifc': {'cpu': cpu}}},
    }
    (row,) = tables.against_rows(results)  # smc: not run, no row
    assert '792 / 1584 us = 0.50; recorder 142 / 568 us = 0.25' in row
    assert 'ANOTHER MACHINE KIND' not in row
    results['machine']['cpu'] = 'Intel Xeon'
    assert 'ANOTHER MACHINE KIND' in tables.against_rows(results)[0]


def test_the_headless_rates_part_flies_every_controller_on_both_profiles_and_prints_them(capsys):
    from quad_ftc_experiment.bench import headless_rates

    cases = headless_rates.cases()
    pairs = {(c['axes']['profile'], c['axes']['controller']) for c in cases}
    assert pairs == {(p, c) for p in ('ideal', 'rig') for c in headless_rates.CONTROLLERS}
    assert all(c['duration_s'] == pytest.approx(12.0) for c in cases)
    assert 'sweep' in benchmark.PART_NAMES
    results = {
        'machine': {'cpu': 'test', 'cores': 2, 'load_at_start': [0.0, 0.0, 0.0]},
        'sweep_headless': {
            'rig': {'pid': {'sim_s': 12.0, 'steps_per_s': 12345.6, 'steps_per_s_wall': 12000.0,
                            'rtf': 24.0}}
        },
    }  # fmt: skip
    tables.print_table(results)
    out = capsys.readouterr().out
    assert '| (sweep) headless, one core | `pid` on `rig`, 12 s case | 12,346 steps/s CPU' in out
