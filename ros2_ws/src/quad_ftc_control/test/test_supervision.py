"""The controller node's supervision rules without ROS (quad_ftc_control.supervisor), on a fake
clock."""

from __future__ import annotations

import pytest

from quad_ftc_control.supervisor import (
    ControllerNodeSettings,
    ImuWatchdog,
    TrueLambdaFeed,
    WarningThrottle,
    safe_output_allowed,
)

pytestmark = pytest.mark.unit


class FakeClock:
    def __init__(self, t=0.0):
        self.t = t

    def __call__(self):
        return self.t


def test_watchdog_is_not_armed_before_the_first_sample():
    clock = FakeClock(5.0)
    dog = ImuWatchdog(timeout_s=0.2, clock=clock)
    clock.t = 100.0
    assert dog.age() is None and dog.tick() is False and not dog.stale


def test_watchdog_goes_stale_once_after_the_timeout_and_reports_the_gap_when_fresh():
    clock = FakeClock(1.0)
    dog = ImuWatchdog(timeout_s=0.2, clock=clock)
    assert dog.alive() is None
    clock.t = 1.2  # exactly the timeout: not yet stale (age must exceed it)
    assert dog.tick() is False
    clock.t = 1.25
    assert dog.tick() is True and dog.stale and dog.stale_events == 1
    clock.t = 1.5
    assert dog.tick() is False and dog.stale  # entering stale is reported once
    clock.t = 2.0
    assert dog.alive() == pytest.approx(1.0)  # stale since the last sample at 1.0 s
    assert not dog.stale and dog.age() == 0.0
    clock.t = 2.3
    assert dog.tick() is True and dog.stale_events == 2


def test_safe_output_only_while_the_node_clock_is_ahead_of_the_last_answer():
    assert safe_output_allowed(10, None)
    assert safe_output_allowed(11, 10)
    assert not safe_output_allowed(10, 10)  # a stopped sim clock: the plant is gone
    assert not safe_output_allowed(9, 10)


def test_throttle_admits_one_warning_per_key_per_period_and_counts_the_rest():
    clock = FakeClock(0.0)
    throttle = WarningThrottle(1.0, clock=clock)
    assert throttle.admit('a') == 0
    assert [throttle.admit('a') for _ in range(3)] == [None, None, None]
    assert throttle.admit('b') == 0  # another key is not hidden by the first
    clock.t = 0.999
    assert throttle.admit('a') is None
    clock.t = 1.0
    assert throttle.admit('a') == 4  # four suppressed since the last one
    assert throttle.admit('a') is None


@pytest.mark.parametrize(
    'field,value',
    [
        ('diagnostics_period', 0.0),
        ('telemetry_every', 0),
        ('imu_timeout_s', 0.0),
        ('imu_future_tolerance_s', -0.1),
        ('max_angular_rate', 0.0),
        ('frame_id', ''),
    ],
)
def test_node_settings_are_validated_by_name(field, value):
    from quad_ftc_common.params import ParamError

    with pytest.raises(ParamError, match=f'controller: {field}='):
        ControllerNodeSettings(**{field: value}).validate()


def test_the_lambda_feed_gives_the_newest_stamped_at_or_before_the_sample_once_it_is_known():
    ms = 1_000_000
    feed = TrueLambdaFeed()
    assert not feed.ready(0) and feed.at(0) == [1.0, 1.0, 1.0, 1.0]  # before any message
    feed.add(0, [1.0, 1.0, 1.0, 1.0])
    assert feed.ready(0) and not feed.ready(2 * ms)
    feed.add(2 * ms, [1.0, 1.0, 0.9, 1.0])  # the fault from 2 ms on
    feed.add(2 * ms, [0.1, 0.1, 0.1, 0.1])  # not newer: ignored
    feed.add(1 * ms, [0.2, 0.2, 0.2, 0.2])  # older: ignored
    feed.add(4 * ms, [1.0, 0.8, 0.9, 1.0])
    assert feed.ready(4 * ms) and not feed.ready(4 * ms + 1)
    assert feed.at(1 * ms) == [1.0, 1.0, 1.0, 1.0]  # in force at 1 ms: the one of 0
    assert feed.at(2 * ms) == [1.0, 1.0, 0.9, 1.0]  # a stamp equal to the sample's counts
    assert feed.at(3 * ms) == [1.0, 1.0, 0.9, 1.0]
    assert feed.at(5 * ms) == [1.0, 0.8, 0.9, 1.0]  # the newest, also past it
