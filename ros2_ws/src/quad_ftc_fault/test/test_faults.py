"""Fault patterns of Section 2.2 and schedule validation (no ROS)."""

import numpy as np
import pytest

from quad_ftc_fault.faults import FaultApplier, FaultSchedule, FaultScheduleError

pytestmark = pytest.mark.unit

PAPER = [
    {'rotor': 3, 'pattern': 'loe', 'start': 80.0, 'lambda': 0.9},
    {'rotor': 2, 'pattern': 'loe', 'start': 125.0, 'lambda': 0.8},
]


def test_paper_schedule_eq63_lambda_truth():
    s = FaultSchedule.from_entries(PAPER)
    np.testing.assert_array_equal(s.lambda_truth(79.999), [1, 1, 1, 1])
    np.testing.assert_array_equal(s.lambda_truth(80.0), [1, 1, 0.9, 1])
    np.testing.assert_array_equal(s.lambda_truth(124.9), [1, 1, 0.9, 1])
    np.testing.assert_array_equal(s.lambda_truth(125.0), [1, 0.8, 0.9, 1])
    assert s.transition_times() == [80.0, 125.0]
    assert FaultSchedule.from_json(s.to_json()).entries == s.entries


def test_each_pattern_produces_the_thrust_the_paper_defines():
    f = np.array([3.0, 4.0, 5.0, 6.0])
    sched = FaultSchedule.from_entries(
        [
            {'rotor': 1, 'pattern': 'loe', 'start': 1.0, 'lambda': 0.7},
            {'rotor': 2, 'pattern': 'stuck', 'start': 1.0},
            {'rotor': 3, 'pattern': 'float', 'start': 1.0},
            {'rotor': 4, 'pattern': 'hard_over', 'start': 1.0, 'level': 'max'},
        ]
    )
    app = FaultApplier(sched, 0.5, 8.0)
    np.testing.assert_allclose(app.apply(0.5, f), f)  # before the fault
    np.testing.assert_allclose(app.apply(1.0, f), [0.7 * 3.0, 4.0, 0.0, 8.0])
    # stuck keeps f(t_f) whatever the rotor does afterwards
    np.testing.assert_allclose(app.apply(2.0, f + 1.0), [0.7 * 4.0, 4.0, 0.0, 8.0])
    low = FaultApplier(
        FaultSchedule.from_entries(
            [{'rotor': 1, 'pattern': 'hard_over', 'start': 0.0, 'level': 'min'}]
        ),
        0.5,
        8.0,
    )
    assert low.apply(0.0, f)[0] == 0.5


def test_ramp_intermittent_and_recovery():
    s = FaultSchedule.from_entries(
        [
            {'rotor': 1, 'pattern': 'loe_ramp', 'start': 10.0, 'end': 20.0, 'lambda': 0.5},
            {
                'rotor': 2,
                'pattern': 'intermittent',
                'start': 10.0,
                'end': 20.0,
                'lambda': 0.6,
                'period': 2.0,
                'duty': 0.25,
            },
            {'rotor': 1, 'pattern': 'none', 'start': 30.0},
        ]
    )
    assert s.lambda_truth(15.0)[0] == pytest.approx(0.75)
    assert s.lambda_truth(25.0)[0] == pytest.approx(0.5)
    assert s.lambda_truth(30.0)[0] == 1.0
    assert s.lambda_truth(12.4)[1] == 0.6 and s.lambda_truth(12.6)[1] == 1.0
    assert s.lambda_truth(20.1)[1] == 1.0


@pytest.mark.parametrize(
    'entries,needle',
    [
        (
            [{'rotor': 3, 'pattern': 'loe', 'start': 80.0, 'lambda': 1.2}],
            r'entry 1 \(loe\): lambda=1.2',
        ),
        ([{'rotor': 3, 'pattern': 'loe', 'start': 80.0, 'lambda': 0.0}], 'in \\(0, 1\\]'),
        ([{'rotor': 5, 'pattern': 'loe', 'start': 80.0, 'lambda': 0.9}], 'rotor=5'),
        ([{'rotor': 1, 'pattern': 'melt', 'start': 1.0}], "pattern='melt' is unknown"),
        (PAPER[::-1], 'ascending'),
        ([{'rotor': 1, 'pattern': 'loe', 'start': 1.0, 'lamda': 0.9}], 'unknown key'),
        ([{'rotor': 1, 'pattern': 'loe', 'start': 1.0}], 'missing'),
        ([{'rotor': 1, 'pattern': 'loe', 'start': float('nan'), 'lambda': 0.9}], 'finite'),
    ],
)
def test_bad_schedules_get_a_one_line_error_naming_the_entry(entries, needle):
    with pytest.raises(FaultScheduleError, match=needle) as info:
        FaultSchedule.from_entries(entries)
    assert '\n' not in str(info.value)


def test_bad_yaml_is_a_clear_error():
    with pytest.raises(FaultScheduleError, match='invalid YAML'):
        FaultSchedule.from_yaml_text('faults: [ {rotor: 1, ')
    with pytest.raises(FaultScheduleError, match='unknown top-level'):
        FaultSchedule.from_yaml_text('fault: []')


def test_sim_time_ticker_fires_once_per_period_like_an_rcl_timer():
    """The injector's publishing rule: the first tick at or after each multiple of the period
    fires, a tick that skips periods fires once, a clock that goes back starts again."""
    from quad_ftc_fault.faults import SimTimeTicker

    ms = 1_000_000
    t = SimTimeTicker(20 * ms)
    fired = [k * 10 * ms for k in range(0, 21) if t.due(k * 10 * ms)]  # 100 Hz clock, 50 Hz task
    assert fired == [k * 20 * ms for k in range(1, 11)]
    t = SimTimeTicker(20 * ms)
    assert [t.due(ns * ms) for ns in (5, 19, 21, 39, 95, 99, 100, 101)] == [
        False,
        False,
        True,
        False,
        True,
        False,
        True,
        False,
    ]
    assert t.due(10_000 * ms) and not t.due(10_001 * ms)  # a long jump: once
    assert not t.due(0) and t.due(20 * ms)  # back to 0: a new run
    # at_start: the multiple 0 counts too (the first tick at or after 0), the rest as before
    t = SimTimeTicker(20 * ms, at_start=True)
    fired = [k * 10 * ms for k in range(0, 21) if t.due(k * 10 * ms)]
    assert fired == [k * 20 * ms for k in range(0, 11)]
