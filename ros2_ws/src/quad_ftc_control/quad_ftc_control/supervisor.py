"""The controller node's supervision (pure): settings, stale-IMU watchdog, warning throttle, the
stamped true-lambda feed of an oracle core.

No rclpy: the clock is injected (``time.monotonic`` by default), so the rules are tested by moving
a fake clock. The node wires them to its timers, its log and its ``diagnostics``.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
import math
import time

from quad_ftc_common.lockstep import FUTURE_TOLERANCE_S
from quad_ftc_common.params import ParamsBase, require, require_control_qos


@dataclass(frozen=True)
class ControllerNodeSettings(ParamsBase):
    """Node-level parameters of the controller node (besides its core's parameters)."""

    WHAT = 'controller'

    controller: str = 'iifc'  # the core: a registered name (quad_ftc_control.registry) or
    #   module:Class; its parameters are the node's other parameters
    frame_id: str = 'base_link'  # frame of the control/observer vector messages
    diagnostics_period: float = 1.0  # diagnostics topic period [s, wall clock]
    telemetry_every: int = 1  # publish control/* and observer/* every n-th sample
    #   (1 = all)
    imu_timeout_s: float = 1.0  # no valid imu for this long [s, wall] -> stale, safe
    #   output
    imu_future_tolerance_s: float = FUTURE_TOLERANCE_S  # reject imu stamped further ahead of the
    #   newest /clock [s]
    max_angular_rate: float = 1000.0  # reject imu with a body rate component beyond this [rad/s]
    true_lambda_stamped: bool = False  # a core that takes the true lambda (the oracle): answer a
    #   sample only once a fault/lambda stamped at or after it has come, and give the core the
    #   one stamped at or before it (TrueLambdaFeed); false: each message as it arrives
    control_qos: str = 'reliable'  # reliability of imu and rotors/thrust_cmd: 'reliable' (the
    #   table's) | 'best_effort' (every endpoint of the run's)

    def validate(self) -> None:
        w = 'controller'
        require_control_qos(w, self.control_qos)
        require(bool(self.controller), w, 'controller', self.controller, 'a controller name')
        require(bool(self.frame_id), w, 'frame_id', self.frame_id, 'a non-empty string')
        require(
            self.diagnostics_period > 0,
            w,
            'diagnostics_period',
            self.diagnostics_period,
            'a number > 0 s',
        )
        require(
            self.telemetry_every >= 1,
            w,
            'telemetry_every',
            self.telemetry_every,
            'an integer >= 1',
        )
        require(
            self.imu_timeout_s > 0,
            w,
            'imu_timeout_s',
            self.imu_timeout_s,
            'a number > 0 s (wall clock)',
        )
        require(
            self.imu_future_tolerance_s >= 0,
            w,
            'imu_future_tolerance_s',
            self.imu_future_tolerance_s,
            'a number >= 0 s',
        )
        require(
            self.max_angular_rate > 0,
            w,
            'max_angular_rate',
            self.max_angular_rate,
            'a number > 0 rad/s',
        )


class ImuWatchdog:
    """Stale-IMU rule: stale once no valid sample came for ``timeout_s`` (wall clock), from the
    first valid sample on (never before it: a plant still waiting for its peers gets no unrequested
    command).
    """

    def __init__(self, timeout_s: float, clock: Callable[[], float] = time.monotonic):
        self.timeout_s = timeout_s
        self.clock = clock
        self.last: float | None = None  # time of the last valid sample
        self.stale = False
        self.stale_since: float | None = None
        self.stale_events = 0

    def alive(self) -> float | None:
        """A valid sample now. Returns how long the IMU was stale if this ends a stale period."""
        now = self.clock()
        self.last = now
        if self.stale:
            self.stale = False
            return now - self.stale_since
        return None

    def age(self) -> float | None:
        """Time since the last valid sample [s] (None before the first)."""
        return None if self.last is None else self.clock() - self.last

    def tick(self) -> bool:
        """A watchdog tick; True when the IMU has just become stale."""
        age = self.age()
        if age is None or self.stale or age <= self.timeout_s:
            return False
        self.stale = True
        self.stale_since = self.last
        self.stale_events += 1
        return True


def safe_output_allowed(node_clock_ns: int, last_answered_ns: int | None) -> bool:
    """Whether the safe output may be published while stale, stamped with the node clock.

    Only while that clock is ahead of the last answered sample: a stopped sim clock means the plant
    is gone, and in lockstep a command stamped with the pending sample's time would be taken as its
    answer.
    """
    return last_answered_ns is None or node_clock_ns > last_answered_ns


class WarningThrottle:
    """At most one warning per key per ``period_s``; counts what it suppressed in between."""

    def __init__(self, period_s: float, clock: Callable[[], float] = time.monotonic):
        self.period_s = period_s
        self.clock = clock
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def admit(self, key: str) -> int | None:
        """None if the warning is suppressed; else how many were suppressed since the last one."""
        now = self.clock()
        if now - self._last.get(key, -math.inf) >= self.period_s:
            self._last[key] = now
            return self._suppressed.pop(key, 0)
        self._suppressed[key] = self._suppressed.get(key, 0) + 1
        return None


class TrueLambdaFeed:
    """The true lambda a core that takes it (the oracle) is given at a sample, in stamped mode:
    the newest ``fault/lambda`` stamped at or before the sample's stamp (1 for every rotor before
    the first), the rule of the offline re-run (quad_ftc_experiment.analysis.rerun.RecordedLambda).

    Why a sample waits: in lockstep nothing orders the injector's ``fault/lambda`` of sim time t
    against the plant's sample of t, so taking each message as it arrives gives an oracle flight
    that changes from run to run around every fault onset. With the injector publishing at every
    control sample (the launcher sets its ``publish_rate`` to the control rate and ``/clock`` at
    every step), a sample is :meth:`ready` once a message stamped at or after it has come: the
    lambda in force at the sample is then known, the same in every run and the same as the
    headless loop's ``Plant.true_lambda``. Messages come in stamp order (one publisher, reliable).
    """

    def __init__(self):
        self._received: deque = deque()  # (stamp ns, lambda), ascending stamps
        self.newest_ns: int | None = None

    def add(self, ns: int, lam: list) -> None:
        """A ``fault/lambda`` message; one not newer than the newest is ignored."""
        if self.newest_ns is not None and ns <= self.newest_ns:
            return
        self._received.append((ns, lam))
        self.newest_ns = ns

    def ready(self, ns: int) -> bool:
        """A message stamped at or after ``ns`` has come."""
        return self.newest_ns is not None and self.newest_ns >= ns

    def at(self, ns: int) -> list:
        """The lambda stamped at or before ``ns``; older entries are dropped (samples come in
        stamp order)."""
        received = self._received
        while len(received) > 1 and received[1][0] <= ns:
            received.popleft()
        if not received or received[0][0] > ns:
            return [1.0, 1.0, 1.0, 1.0]
        return list(received[0][1])
