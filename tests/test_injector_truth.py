"""The injector evaluates the fault truth once per span in which it cannot change
(FaultSchedule.constant_span) and publishes what the schedule gives at every tick."""

from __future__ import annotations

import math
from types import SimpleNamespace

from helpers import EQ63
import numpy as np
import pytest

from quad_ftc_fault.faults import FaultSchedule
from quad_ftc_fault.injector_node import InjectorNode

pytestmark = pytest.mark.unit

MIXED = [
    {'rotor': 3, 'pattern': 'loe', 'start': 1.0, 'lambda': 0.9},
    {'rotor': 1, 'pattern': 'loe_ramp', 'start': 2.0, 'end': 3.0, 'lambda': 0.5},
    {
        'rotor': 2,
        'pattern': 'intermittent',
        'start': 4.0,
        'end': 5.0,
        'period': 0.2,
        'lambda': 0.6,
    },
    {'rotor': 4, 'pattern': 'stuck', 'start': 6.0},
]


def test_eq63_is_constant_between_its_two_fault_times():
    sched = FaultSchedule.from_entries(EQ63)  # rotor 3 -> 0.9 at 80 s, rotor 2 -> 0.8 at 125 s
    assert sched.constant_span(0.0) == (-math.inf, 80.0)
    assert sched.constant_span(80.0) == (80.0, 125.0)
    assert sched.constant_span(124.999) == (80.0, 125.0)
    assert sched.constant_span(170.0) == (125.0, math.inf)


def test_a_ramp_or_an_intermittent_entry_in_force_has_no_constant_span():
    sched = FaultSchedule.from_entries(MIXED)
    assert sched.constant_span(1.5) == (1.0, 2.0)
    assert sched.constant_span(2.5) is None  # rotor 1 ramps
    # the ramp (the last entry of rotor 1) stays in force after its end: lambda 0.5 held, but
    # the pattern is still loe_ramp, so every tick is evaluated
    assert sched.constant_span(3.5) is None
    assert sched.constant_span(4.5) is None


def test_the_injector_gives_the_schedules_truth_at_every_tick():
    # the injector's ticks: 50 Hz over the paper's 170 s, 1 kHz over the mixed schedule's 8 s
    for entries, end_s, period_s in ((EQ63, 170.0, 0.02), (MIXED, 8.0, 0.001)):
        sched = FaultSchedule.from_entries(entries)
        injector = SimpleNamespace(schedule=sched, _constant=None)
        for t in np.arange(0.0, end_s, period_s):
            lam, describe = InjectorNode._truth_at(injector, float(t))
            assert lam == sched.lambda_truth(float(t)).tolist()
            assert describe == sched.describe(float(t))
