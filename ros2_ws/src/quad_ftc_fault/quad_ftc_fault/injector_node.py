"""ROS 2 fault injector node: ``ros2 run quad_ftc_fault injector_node``.

Loads and validates a fault schedule (:mod:`quad_ftc_fault.faults`) at start-up, publishes it once
on ``fault/schedule`` (JSON, latched, so a late subscriber such as the plant still gets it), and
publishes the ground truth at ``publish_rate`` on the node's clock (sim time in lockstep):
``fault/lambda`` (true LOE effectiveness per rotor) and ``fault/state`` (per rotor pattern,
parameters, start time). The plant applies the faults itself from the schedule, so the flight does
not depend on this node's timing.

Parameters: :class:`~quad_ftc_fault.faults.InjectorSettings` (``schedule_yaml`` inline text wins
when non-empty; ``schedule_file`` empty = the installed
``share/quad_ftc_fault/config/eq63_schedule.yaml``, the paper's eq. (63)). An invalid parameter,
params file or schedule is a one-line error and exit code 2. Under ``use_sim_time`` the publishing
follows the clock's ticks through a reliable ``/clock`` subscription of its own
(:class:`~quad_ftc_fault.faults.SimTimeTicker`: one message at the first tick of every period, none
skipped however loaded the machine is; rclpy's own clock subscription is best effort with depth
1), taken on a wait set (``spin_fast``) instead of a full executor cycle per tick; without sim time
a wall-clock timer. Nothing else is subscribed, so there is no runtime input to reject; its
``diagnostics`` run on the wall clock (they go on when sim time stops). ``fault/state`` and
``diagnostics`` are built with :func:`quad_ftc_common.conversions.diagnostic_status`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import os
import sys
import time
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from quad_ftc_common import conversions as conv
from quad_ftc_common import qos
from quad_ftc_common.node_main import StartupError, run_node
from quad_ftc_common.params import declare_and_load
from quad_ftc_common.waitset import spin_fast_path
from quad_ftc_fault.faults import (
    FaultSchedule,
    FaultScheduleError,
    InjectorSettings,
    SimTimeTicker,
)

# How often [s] spin_fast lets the executor run the diagnostics timer and the services.
SERVICE_PERIOD_S = 0.1

DEFAULT_SCHEDULE = 'eq63_schedule.yaml'


def default_schedule_path() -> str:
    from ament_index_python.packages import get_package_share_directory

    return os.path.join(get_package_share_directory('quad_ftc_fault'), 'config', DEFAULT_SCHEDULE)


def fault_state_msg(stamp, describe: Sequence[Mapping[str, Any]]):
    """fault/state from ``FaultSchedule.describe(t)``: one DiagnosticStatus per rotor, name
    ``fault/rotor_<i>``, message = pattern, level OK when healthy and WARN otherwise, every key of
    the entry (pattern, start, lambda, end, period, duty, level, lambda_now) as a key/value
    pair."""
    statuses = []
    for d in describe:
        pattern = str(d.get('pattern', 'none'))
        statuses.append(
            conv.diagnostic_status(
                f'fault/rotor_{d["rotor"]}', 'ok' if pattern == 'none' else 'warn', pattern, d
            )
        )
    return conv.diagnostic_array(stamp, statuses)


class FaultStateCdr:
    """fault/state as CDR bytes: ``(ns, describe)`` -> :func:`fault_state_msg` of ``describe``
    stamped ``ns``, serialised only when ``describe`` differs from the previous call's (else
    re-stamped)."""

    def __init__(self):
        self._key: str | None = None
        self._data = b''
        self._last = None  # the describe of the previous call: the same object, nothing to compare

    def __call__(self, ns: int, describe) -> bytes:
        if describe is not self._last:
            key = repr(describe)
            if key != self._key:
                self._data = conv.cdr_bytes(fault_state_msg(conv.stamp_from_ns(0), describe))
                self._key = key
            self._last = describe
        return conv.with_stamp(self._data, ns)


class InjectorNode(Node):
    """Fault injector; see the module docstring. ``kwargs`` go to :class:`rclpy.node.Node`."""

    def __init__(self, node_name: str = 'injector', **kwargs):
        super().__init__(node_name, **kwargs)
        (self.settings,) = declare_and_load(self, 'injector', InjectorSettings)
        self.schedule, self.source = self._load_schedule()
        self._pub_schedule = qos.publisher(self, 'fault/schedule')
        self._pub_lambda = qos.publisher(self, 'fault/lambda')
        self._pub_state = qos.publisher(self, 'fault/state')
        self._pub_diag = qos.publisher(self, 'diagnostics')
        from std_msgs.msg import String

        self._pub_schedule.publish(String(data=self.schedule.to_json()))
        # the per-tick messages as CDR bytes: fault/lambda packed into a template, fault/state
        # (four statuses of key/value strings, slow to build and convert in Python) serialised
        # again only when its content changes, i.e. at the schedule's transitions or a
        # time-varying pattern
        self._lambda_cdr = conv.position_cdr(conv.make_joint_state())
        self._state_cdr = FaultStateCdr()
        self._constant: tuple | None = None  # (t_lo, t_hi, lambda, describe) of _truth_at
        self.ticks = 0
        period_ns = self.period_ns = int(round(1e9 / self.settings.publish_rate))
        if self.get_parameter('use_sim_time').value:
            self.ticker = SimTimeTicker(period_ns, self.settings.publish_at_start)
            self._clock_sub = qos.subscription(self, '/clock', self._on_clock, raw=True)
        else:
            self.ticker = self._clock_sub = None
            self._timer = self.create_timer(period_ns * 1e-9, self._on_timer)
        self._diag_timer = self.create_timer(
            1.0, self.publish_diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self.get_logger().info(
            f'fault schedule from {self.source}: '
            f'{len(self.schedule.entries)} entries, '
            f'transitions at {self.schedule.transition_times()} s'
        )

    def _load_schedule(self) -> tuple[FaultSchedule, str]:
        s = self.settings
        try:
            if s.schedule_yaml.strip():
                return FaultSchedule.from_yaml_text(s.schedule_yaml), 'parameter schedule_yaml'
            path = s.schedule_file or default_schedule_path()
            return FaultSchedule.from_file(path), path
        except FaultScheduleError as exc:
            raise StartupError(f'injector: {exc}') from None

    def _on_clock(self, data: bytes) -> None:
        """A /clock tick (raw CDR): publish if a period is due."""
        ns = conv.time_ns_from_cdr(data)
        if ns is not None and self.ticker.due(ns):
            self._publish(ns)

    def _on_timer(self) -> None:
        self._publish(self.get_clock().now().nanoseconds)

    def _publish(self, ns: int) -> None:
        t = ns * 1e-9
        lam, describe = self._truth_at(t)
        self._pub_lambda.publish(self._lambda_cdr.pack(ns, lam))
        self._pub_state.publish(self._state_cdr(ns, describe))
        self.ticks += 1

    def _truth_at(self, t: float) -> tuple[list, list]:
        """lambda per rotor and the schedule's describe() at t [s]; between two entry starts with
        no time-varying pattern in force they stay what they were, so they are evaluated once per
        such span (FaultSchedule.constant_span), not at every tick."""
        span = self._constant
        if span is not None and span[0] <= t < span[1]:
            return span[2], span[3]
        lam = self.schedule.lambda_truth(t).tolist()
        describe = self.schedule.describe(t)
        bounds = self.schedule.constant_span(t)
        self._constant = None if bounds is None else (*bounds, lam, describe)
        return lam, describe

    def publish_diagnostics(self) -> None:
        """About once per wall second (not sim time: it goes on when the plant is gone)."""
        status = conv.diagnostic_status(
            f'{self.get_name()}: injector',
            'ok',
            'ok',
            [
                ('schedule_source', self.source),
                ('entries', len(self.schedule.entries)),
                ('ticks', self.ticks),
            ],
        )
        self._pub_diag.publish(conv.diagnostic_array(self.get_clock().now().to_msg(), [status]))


def spin_fast(node: InjectorNode, executor) -> None:
    """/clock ticks on the wait-set fast path, the rest through the executor every SERVICE_PERIOD_S
    (wall; quad_ftc_common.waitset); without sim time :func:`spin_wall_clock`."""
    if node._clock_sub is None:
        spin_wall_clock(node, executor)
    else:
        spin_fast_path(node, executor, node._clock_sub, SERVICE_PERIOD_S)


def spin_wall_clock(node: InjectorNode, executor) -> None:
    """Without sim time: publish from a plain loop that sleeps until each period is due, instead
    of the node's rcl timer (cancelled here), and let the executor run the rest (diagnostics,
    parameter services) every SERVICE_PERIOD_S: rclpy's executor spends about as much per timer
    callback as the whole 50 Hz publishing costs otherwise. The ticks are those of an rcl timer
    created now: one period after the start, then every period; a wake-up late by several
    periods publishes once. Returns when the context shuts down (SIGINT)."""
    from quad_ftc_common.node_main import freeze_startup_objects, lower_dds_event_threads

    node._timer.cancel()
    context = node.context
    period_s = node.period_ns * 1e-9
    freeze_startup_objects()
    lower_dds_event_threads()
    next_tick = time.monotonic() + period_s
    next_service = time.monotonic()
    try:
        while context.ok():
            now = time.monotonic()
            if now >= next_tick:
                node._on_timer()
                next_tick += period_s * (int((now - next_tick) / period_s) + 1)
            if now >= next_service:
                executor.spin_once(timeout_sec=0)
                next_service = now + SERVICE_PERIOD_S
            rest = min(next_tick, next_service) - time.monotonic()
            if rest > 0:
                time.sleep(rest)
    except Exception:  # noqa: BLE001 - a publish or the executor fails once the context is down
        if context.ok():
            raise


def main(args=None) -> int:
    return run_node('injector_node', 'injector', InjectorNode, spin_fast, args)


if __name__ == '__main__':
    sys.exit(main())
