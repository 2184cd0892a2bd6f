"""ROS 2 attitude controller node: ``ros2 run quad_ftc_control controller_node``.

Event-driven and thin: each ``imu`` message -> :meth:`AttitudeController.update` (t = IMU stamp,
q wxyz, body rate) -> ``rotors/thrust_cmd`` stamped with the IMU stamp, plus the diagnostics of
the topic table (``control/*`` always; ``observer/*`` only with ``controller: iifc``, although all
publishers are created so the graph does not depend on the mode). The node keeps the last
(stamp, command): an IMU sample re-sent by a lockstep plant with the same stamp is answered with
the identical command without stepping the controller again.

Robustness (README "Robustness"):

* *Input*: a sample is rejected, counted per reason (:data:`ros_conv.REJECT_REASONS`), warned about
  (at most once per second per reason) and reported on ``diagnostics`` if it has NaN/Inf, a
  quaternion norm outside 1 +/- 1e-3 (within it: normalised), a body rate beyond
  ``max_angular_rate``, a malformed stamp, a stamp older than the last accepted one, or a stamp
  more than ``imu_future_tolerance_s`` ahead of the node clock. A rejected sample never reaches
  the controller core, so it cannot enter observer or controller state.
* *Stale IMU*: no valid sample for ``imu_timeout_s`` of wall time (sim time stops with the plant)
  after the first one -> stale: the safe output (every rotor ``collective_thrust / 4``, i.e. zero
  torque; ``control/torque_cmd`` zero) is published every watchdog tick, stamped with the node
  clock, but only while that clock is ahead of the last answered sample (a stopped sim clock means
  the plant is gone, and in lockstep a command with the pending stamp would be taken as its
  answer). Reported on ``diagnostics`` (level ERROR) and in the log; the next valid sample resumes
  normal control with the controller state kept.
* *Output*: a control output with any non-finite value is never published: the safe output is
  published in its place (with the sample's stamp, so a lockstep plant goes on), the controller is
  re-initialised, and ``nonfinite_output`` is counted.

Parameters: the :class:`ControllerParams` fields (``controller: iifc | smc``, gains, ``sign_mode``,
``q_desired_wxyz`` ...), plus :data:`NODE_DEFAULTS`. Run with ``use_sim_time:=true`` in lockstep.
"""
from __future__ import annotations

import dataclasses
import gc
import math
import sys
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState

from quad_ftc_control import ros_conv
from quad_ftc_control.controller import (QUATERNION_NORM_TOLERANCE, AttitudeController, ControllerParamError,
                                         ControllerParams)

# Depth 2000 (4 s at 500 Hz): a reliable keep-last writer drops what a slow reader (the recorder
# under load) has not acknowledged once its history is full; with 100, paper runs lost bursts of
# 23-71 samples per topic in 3 of 4 runs, with 2000 none (bag engineer's measurement).
LOCKSTEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2000,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
NODE_DEFAULTS = {
    'frame_id': 'base_link',        # frame of the control/observer vector diagnostics
    'diagnostics_period': 1.0,      # diagnostics topic period [s, wall clock]
    'telemetry_every': 1,           # publish control/* and observer/* every n-th sample (1 = all)
    'imu_timeout_s': 1.0,           # no valid imu for this long [s, wall] -> stale, safe output
    'imu_future_tolerance_s': 0.5,  # reject imu stamped further ahead of the node clock [s]
    'max_angular_rate': 1000.0,     # reject imu with a body rate component beyond this [rad/s]
}
WARN_PERIOD_S = 1.0                 # at most one warning per rejection reason per this [s, wall]
_ALWAYS_ACCEPTED = {'use_sim_time', 'start_type_description_service'}


class StartupError(RuntimeError):
    """An invalid parameter; the message is one line for the user."""


class SubscriptionWaiter:
    """Wait on one subscription and take its messages without the executor's overhead.

    ``executor.spin_once`` costs about 150 us of Python per call even when idle (it rebuilds a
    wait set over every entity and wraps each callback in a Task); the hot loop of the lockstep
    needs only one subscription. This uses rclpy's own wait set binding (the same calls the
    executor makes: ``_rclpy.WaitSet``, ``handle.take_message``), about 30 us per message. The
    callback is the subscription's own, so messages taken here or by the executor are handled
    identically. ``available`` is False when the binding is not there (then use the executor).
    """

    def __init__(self, context, subscription):
        self.sub = subscription
        try:
            from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
            with context.handle:
                self._ws = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, context.handle)
            self.available = True
        except Exception:  # noqa: BLE001 - any binding mismatch means: fall back to the executor
            self._ws = None
            self.available = False

    def wait_and_take(self, timeout_ns: int) -> bool:
        """Wait up to ``timeout_ns`` for a message; run the callback on it. True if one came."""
        sub = self.sub
        ws = self._ws
        with sub.handle:
            ws.clear_entities()
            ws.add_subscription(sub.handle)
            ws.wait(timeout_ns)
            if not ws.get_ready_entities('subscription'):
                return False
            taken = sub.handle.take_message(sub.msg_type, sub.raw)
        if taken is None:
            return False
        sub.callback(taken[0])
        return True


def _ros_value(value):
    return [float(v) for v in value] if isinstance(value, tuple) else value


def _plain(value):
    if hasattr(value, 'tolist'):
        return value.tolist()
    if not isinstance(value, (str, bytes, bool, int, float)) and hasattr(value, '__iter__'):
        return list(value)
    return value


def _number(value, name: str, accepted: str, low: float, low_ok: bool = False) -> float:
    """A finite number > low (>= low with ``low_ok``), else StartupError naming it."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value < low or (value == low and not low_ok):
        raise StartupError(f'controller: {name}={value!r} is invalid; accepted: {accepted}')
    return float(value)


class ControllerNode(Node):
    """Controller node; see the module docstring. ``kwargs`` go to :class:`rclpy.node.Node`."""

    def __init__(self, node_name: str = 'controller', **kwargs):
        super().__init__(node_name, **kwargs)
        dyn = ParameterDescriptor(dynamic_typing=True)
        fields = {f.name: f.default for f in dataclasses.fields(ControllerParams)}
        for name, default in {**NODE_DEFAULTS, **fields}.items():
            self.declare_parameter(name, _ros_value(default), dyn)
        accepted = set(NODE_DEFAULTS) | set(fields)
        overrides = getattr(self, '_parameter_overrides', {}) or {}
        unknown = sorted(n for n in overrides if n not in accepted and n not in _ALWAYS_ACCEPTED
                         and not n.startswith('qos_overrides.'))
        if unknown:
            raise StartupError(f'controller: unknown parameter(s) {unknown}; accepted: {sorted(accepted)}')
        try:
            self.params = ControllerParams.from_mapping(
                {n: _plain(self.get_parameter(n).value) for n in fields})
        except ControllerParamError as exc:
            raise StartupError(str(exc)) from None
        value = {n: self.get_parameter(n).value for n in NODE_DEFAULTS}
        frame = value['frame_id']
        if not isinstance(frame, str) or not frame:
            raise StartupError(f'controller: frame_id={frame!r} is invalid; accepted: a non-empty string')
        period = _number(value['diagnostics_period'], 'diagnostics_period', 'a number > 0 s', 0.0)
        every = value['telemetry_every']
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise StartupError(f'controller: telemetry_every={every!r} is invalid; accepted: an integer >= 1')
        self.telemetry_every = every
        self.imu_timeout_s = _number(value['imu_timeout_s'], 'imu_timeout_s', 'a number > 0 s (wall clock)', 0.0)
        self._future_tol_ns = int(1e9 * _number(value['imu_future_tolerance_s'], 'imu_future_tolerance_s',
                                                'a number >= 0 s', 0.0, low_ok=True))
        self.max_rate = _number(value['max_angular_rate'], 'max_angular_rate', 'a number > 0 rad/s', 0.0)
        self.controller = AttitudeController(self.params)
        self.iifc = self.params.controller == 'iifc'

        pub = self.create_publisher
        self._pub_cmd = pub(JointState, 'rotors/thrust_cmd', LOCKSTEP_QOS)
        self._pub_eq = pub(QuaternionStamped, 'control/attitude_error', LOCKSTEP_QOS)
        self._pub_wt = pub(Vector3Stamped, 'control/omega_error', LOCKSTEP_QOS)
        self._pub_s = pub(Vector3Stamped, 'control/sliding_surface', LOCKSTEP_QOS)
        self._pub_tau = pub(Vector3Stamped, 'control/torque_cmd', LOCKSTEP_QOS)
        self._pub_lam = pub(JointState, 'observer/lambda_hat', LOCKSTEP_QOS)
        self._pub_ew = pub(Vector3Stamped, 'observer/omega_error', LOCKSTEP_QOS)
        self._pub_r = pub(JointState, 'observer/scaling', LOCKSTEP_QOS)
        self._pub_ft = pub(Vector3Stamped, 'observer/fault_torque', LOCKSTEP_QOS)
        self._pub_diag = pub(DiagnosticArray, 'diagnostics', 10)
        self._sub_imu = self.create_subscription(Imu, 'imu', self._on_imu, LOCKSTEP_QOS)

        self._m_cmd = ros_conv.make_joint_state()
        self._m_eq = ros_conv.make_quaternion_stamped(frame)
        self._m_wt = ros_conv.make_vector3_stamped(frame)
        self._m_s = ros_conv.make_vector3_stamped(frame)
        self._m_tau = ros_conv.make_vector3_stamped(frame)
        self._m_lam = ros_conv.make_joint_state()
        self._m_ew = ros_conv.make_vector3_stamped(frame)
        self._m_r = ros_conv.make_joint_state(['r'])
        self._m_ft = ros_conv.make_vector3_stamped(frame)
        self._m_safe_cmd = ros_conv.make_joint_state()       # safe output: its own messages, so a
        self._m_safe_tau = ros_conv.make_vector3_stamped(frame)   # re-send still gets _m_cmd
        self.safe_thrust = [0.25 * self.params.collective_thrust] * 4   # equal thrusts: zero torque

        self._last_ns: int | None = None        # stamp of the last answered sample
        self.last_output = None
        self.counters = {'answered': 0, 'repeated': 0, 'rejected_imu': 0}
        self.rejected = dict.fromkeys(ros_conv.REJECT_REASONS, 0)   # per reason; sum = rejected_imu
        self.health = {'stale_events': 0, 'safe_outputs': 0, 'safe_outputs_withheld': 0, 'nonfinite_output': 0}
        self.stale = False
        self._last_imu_wall: float | None = None    # time.monotonic() of the last valid sample
        self._stale_since: float | None = None
        self._last_warn: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}
        self._reported_rejections = 0
        self._reported_output_faults = 0
        # wall-clock timers: sim time stops when the plant dies, and that is when they matter
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._diag_timer = self.create_timer(period, self.publish_diagnostics, clock=steady)
        self._watchdog = self.create_timer(min(0.1, self.imu_timeout_s / 4.0), self.check_imu_age, clock=steady)
        self.get_logger().info(f'controller {self.params.controller} ready (sign_mode '
                               f'{self.params.sign_mode}, q_d {list(self.params.q_desired_wxyz)}, imu timeout '
                               f'{self.imu_timeout_s:g} s)')

    # ----- input ------------------------------------------------------------------------------
    def _on_imu(self, msg: Imu) -> None:
        try:
            ns, t, q, w = ros_conv.imu_checked(msg, QUATERNION_NORM_TOLERANCE, self.max_rate)
        except ros_conv.InputRejected as exc:
            self._reject(exc.reason, str(exc))
            return
        last_ns = self._last_ns
        if ns == last_ns:                         # lockstep re-send: same answer, no new step
            self._alive()
            self.counters['repeated'] += 1
            self._pub_cmd.publish(self._m_cmd)
            return
        if last_ns is not None and ns < last_ns:
            self._reject('old_stamp', f'stamp {ns} ns is older than the last accepted one {last_ns} ns')
            return
        now_ns = self.get_clock().now().nanoseconds
        if ns - now_ns > self._future_tol_ns:
            self._reject('future_stamp', f'stamp {ns} ns is {(ns - now_ns) * 1e-9:.3f} s ahead of the node clock '
                                         f'(tolerance imu_future_tolerance_s={self._future_tol_ns * 1e-9:g} s)')
            return
        try:
            out = self.controller.update(t, q, w)
        except ValueError as exc:                 # the core's own checks (not expected after ours)
            self._reject('invalid', str(exc))
            return
        stamp = msg.header.stamp
        self._alive()
        self._last_ns = ns
        if not _output_finite(out):
            self._output_fault(stamp, t)
            return
        self.last_output = out
        self._pub_cmd.publish(ros_conv.fill_effort(self._m_cmd, stamp, out.thrust))
        self.counters['answered'] += 1
        if (self.counters['answered'] - 1) % self.telemetry_every:
            return
        self._pub_eq.publish(ros_conv.fill_quaternion_wxyz(self._m_eq, stamp, out.e_q_wxyz))
        self._pub_wt.publish(ros_conv.fill_vector3(self._m_wt, stamp, out.omega_tilde))
        self._pub_s.publish(ros_conv.fill_vector3(self._m_s, stamp, out.s))
        self._pub_tau.publish(ros_conv.fill_vector3(self._m_tau, stamp, out.torque))
        if self.iifc:
            self._pub_lam.publish(ros_conv.fill_position(self._m_lam, stamp, out.lambda_hat))
            self._pub_ew.publish(ros_conv.fill_vector3(self._m_ew, stamp, out.e_omega))
            self._pub_r.publish(ros_conv.fill_position(self._m_r, stamp, [out.r]))
            self._pub_ft.publish(ros_conv.fill_vector3(self._m_ft, stamp, out.fault_torque))

    def _reject(self, reason: str, text: str) -> None:
        """Count a rejected sample; warn at most once per WARN_PERIOD_S per reason."""
        self.rejected[reason] += 1
        self.counters['rejected_imu'] += 1
        now = time.monotonic()
        if now - self._last_warn.get(reason, -math.inf) >= WARN_PERIOD_S:
            more = self._suppressed.pop(reason, 0)
            extra = f' ({more} more {reason} rejections since the last warning)' if more else ''
            self.get_logger().warning(f'rejected imu sample ({reason}): {text}{extra}')
            self._last_warn[reason] = now
        else:
            self._suppressed[reason] = self._suppressed.get(reason, 0) + 1

    def _output_fault(self, stamp, t: float) -> None:
        """The core produced a non-finite output: publish the safe output instead, start afresh."""
        self.health['nonfinite_output'] += 1
        self.get_logger().error(f'non-finite control output at t={t:.6f} s: safe output published instead; '
                                f'controller re-initialised', throttle_duration_sec=WARN_PERIOD_S)
        self.controller = AttitudeController(self.params)   # the next sample initialises it
        self._publish_safe(stamp)
        ros_conv.fill_effort(self._m_cmd, stamp, self.safe_thrust)   # what a re-send gets
        self.publish_diagnostics()

    # ----- stale imu --------------------------------------------------------------------------
    def _alive(self) -> None:
        self._last_imu_wall = time.monotonic()
        if self.stale:
            self.stale = False
            gap = self._last_imu_wall - self._stale_since
            self.get_logger().info(f'imu fresh again after {gap:.2f} s stale: control resumed')
            self.publish_diagnostics()

    def imu_age(self) -> float | None:
        """Wall time since the last valid imu sample [s] (None before the first)."""
        return None if self._last_imu_wall is None else time.monotonic() - self._last_imu_wall

    def check_imu_age(self) -> None:
        """Watchdog tick (wall clock): enter stale after ``imu_timeout_s``; publish the safe output."""
        age = self.imu_age()
        if age is None:
            return                                # not armed before the first valid sample
        if not self.stale and age > self.imu_timeout_s:
            self.stale = True
            self._stale_since = self._last_imu_wall
            self.health['stale_events'] += 1
            self.get_logger().warning(
                f'imu stale: no valid sample for {age:.2f} s (imu_timeout_s={self.imu_timeout_s:g}); safe output: '
                f'{self.safe_thrust[0]:g} N per rotor (collective thrust, zero torque)')
            self.publish_diagnostics()
        if self.stale:
            now = self.get_clock().now()
            if self._last_ns is None or now.nanoseconds > self._last_ns:
                self._publish_safe(now.to_msg())
            else:                                 # node clock stopped: see the module docstring
                self.health['safe_outputs_withheld'] += 1

    def _publish_safe(self, stamp) -> None:
        self.health['safe_outputs'] += 1
        self._pub_cmd.publish(ros_conv.fill_effort(self._m_safe_cmd, stamp, self.safe_thrust))
        self._pub_tau.publish(ros_conv.fill_vector3(self._m_safe_tau, stamp, (0.0, 0.0, 0.0)))

    # ----- reporting --------------------------------------------------------------------------
    def publish_diagnostics(self) -> None:
        """One DiagnosticStatus: ERROR while stale or after a non-finite output since the last
        report, WARN if samples were rejected since the last report, else OK; cumulative counters
        per reason as key/values."""
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        st = DiagnosticStatus(name=f'{self.get_name()}: controller', hardware_id='quad_ftc_rig')
        total = self.counters['rejected_imu']
        new_rejections = total - self._reported_rejections
        new_faults = self.health['nonfinite_output'] - self._reported_output_faults
        self._reported_rejections = total
        self._reported_output_faults = self.health['nonfinite_output']
        age = self.imu_age()
        problems = []
        if self.stale:
            problems.append(f'imu stale for {age:.1f} s: safe output')
        if new_faults:
            problems.append(f'{new_faults} non-finite outputs replaced by the safe output')
        if new_rejections:
            reasons = ', '.join(f'{k} {v}' for k, v in self.rejected.items() if v)
            problems.append(f'{new_rejections} imu samples rejected ({reasons} in total)')
        st.level = (DiagnosticStatus.ERROR if self.stale or new_faults else
                    DiagnosticStatus.WARN if new_rejections else DiagnosticStatus.OK)
        st.message = '; '.join(problems) if problems else ('ok' if age is not None else 'waiting for imu')
        st.values = [KeyValue(key=k, value=str(v)) for k, v in sorted(self.counters.items())]
        st.values += [KeyValue(key=f'rejected/{k}', value=str(v)) for k, v in self.rejected.items()]
        st.values += [KeyValue(key=k, value=str(v)) for k, v in self.health.items()]
        st.values.append(KeyValue(key='stale', value=str(self.stale)))
        st.values.append(KeyValue(key='imu_age_s', value='' if age is None else f'{age:.3f}'))
        st.values.append(KeyValue(key='imu_timeout_s', value=f'{self.imu_timeout_s:g}'))
        st.values.append(KeyValue(key='controller', value=self.params.controller))
        out = self.last_output
        if out is not None:
            angle = 2.0 * math.degrees(math.acos(min(1.0, abs(float(out.e_q_wxyz[0])))))
            st.values.append(KeyValue(key='attitude_error_deg', value=f'{angle:.6f}'))
            st.values.append(KeyValue(key='saturated', value=str(bool(out.saturated))))
        msg.status.append(st)
        self._pub_diag.publish(msg)


def _output_finite(out) -> bool:
    """Every published field of a ControlOutput is finite.

    One sum over all of them (NaN and Inf propagate through it): ~2 us per step instead of ~5 us
    for an element-wise test. A sum that overflows with finite terms (values near 1e308) also
    reads as non-finite, which is the conservative side (the safe output goes out instead).
    """
    return math.isfinite(sum(out.thrust.tolist()) + sum(out.torque.tolist()) + sum(out.e_q_wxyz.tolist())
                         + sum(out.omega_tilde.tolist()) + sum(out.s.tolist()) + sum(out.lambda_hat.tolist())
                         + sum(out.e_omega.tolist()) + sum(out.fault_torque.tolist()) + out.r)


def spin_fast(node: ControllerNode, executor, service_period: float = 0.02) -> None:
    """Spin ``node`` (alone in ``executor``) with the imu subscription on a fast path.

    IMU samples are taken through a :class:`SubscriptionWaiter` (the lockstep round trip is the
    bottleneck of a run); everything else (``/clock`` of sim time, the diagnostics timer,
    parameter services) is serviced by ``executor.spin_once`` about every ``service_period`` s
    of wall time. Falls back to ``executor.spin()`` without the binding. Returns on shutdown.
    """
    waiter = SubscriptionWaiter(node.context, node._sub_imu)
    if not waiter.available:
        executor.spin()
        return
    context = node.context
    # As the plant does before its loop: what start-up allocated (rclpy, numpy, messages) goes to
    # the permanent generation, so that a full collection inside the loop does not scan it (tens of
    # ms on the IMU -> command latency path); only the loop's short-lived objects are collected.
    gc.collect()
    gc.freeze()
    next_service = time.monotonic()
    try:
        while context.ok():
            waiter.wait_and_take(int(service_period * 1e9))
            now = time.monotonic()
            if now >= next_service:
                executor.spin_once(timeout_sec=0)
                next_service = now + service_period
    except Exception:  # noqa: BLE001 - the wait set fails once the context is shut down (SIGINT)
        if context.ok():
            raise


def main(args=None) -> int:
    argv = sys.argv if args is None else args
    try:
        ros_conv.check_command_line(argv, 'controller')   # before rcl, which would print a traceback
        rclpy.init(args=args)
    except (ros_conv.ParamsFileError, RuntimeError) as exc:   # RCLError is a RuntimeError
        print(f'controller_node: error: {str(exc).splitlines()[0]}', file=sys.stderr, flush=True)
        return 2
    node = None
    code = 0
    try:
        node = ControllerNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        spin_fast(node, executor)
    except (StartupError, ParameterException) as exc:
        print(f'controller_node: error: {str(exc).splitlines()[0]}', file=sys.stderr, flush=True)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
