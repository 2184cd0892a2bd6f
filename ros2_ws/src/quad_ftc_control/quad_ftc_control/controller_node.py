"""ROS 2 attitude controller node: ``ros2 run quad_ftc_control controller_node``.

Event-driven and thin: each ``imu`` message -> :meth:`AttitudeController.update` (t = IMU stamp,
q wxyz, body rate) -> ``rotors/thrust_cmd`` stamped with the IMU stamp, plus the diagnostics of
the topic table (``control/*`` always; ``observer/*`` only with ``controller: iifc``, although all
publishers are created so the graph does not depend on the mode). The node keeps the last
(stamp, command): an IMU sample re-sent by a lockstep plant with the same stamp is answered with
the identical command without stepping the controller again. Samples that the core rejects (non-
unit quaternion, non-finite values, stamp older than the last one) are counted, warned about
(throttled) and reported on ``diagnostics``; they never enter the controller state.

Parameters: the :class:`ControllerParams` fields (``controller: iifc | smc``, gains, ``sign_mode``,
``q_desired_wxyz`` ...), plus ``frame_id`` (frame of the vector diagnostics, default base_link)
``diagnostics_period`` [s, node clock] and ``telemetry_every`` (publish the control/observer
topics for every n-th sample only; each publish costs ~0.1 ms here, see README). Run with ``use_sim_time:=true`` in lockstep.
"""
from __future__ import annotations

import dataclasses
import math
import sys
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState

from quad_ftc_control import ros_conv
from quad_ftc_control.controller import AttitudeController, ControllerParamError, ControllerParams

LOCKSTEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
NODE_DEFAULTS = {
    'frame_id': 'base_link',        # frame of the control/observer vector diagnostics
    'diagnostics_period': 1.0,      # diagnostics topic period [s] on the node clock
    'telemetry_every': 1,           # publish control/* and observer/* every n-th sample (1 = all)
}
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
        frame = self.get_parameter('frame_id').value
        period = self.get_parameter('diagnostics_period').value
        if not isinstance(frame, str) or not frame:
            raise StartupError(f'controller: frame_id={frame!r} is invalid; accepted: a non-empty string')
        if isinstance(period, bool) or not isinstance(period, (int, float)) or not math.isfinite(period) \
                or period <= 0:
            raise StartupError(f'controller: diagnostics_period={period!r} is invalid; accepted: a number > 0 s')
        every = self.get_parameter('telemetry_every').value
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise StartupError(f'controller: telemetry_every={every!r} is invalid; accepted: an integer >= 1')
        self.telemetry_every = every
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

        self._last_ns: int | None = None        # stamp of the last answered sample
        self.last_output = None
        self.counters = {'answered': 0, 'repeated': 0, 'rejected_imu': 0}
        self._diag_timer = self.create_timer(float(period), self.publish_diagnostics)
        self.get_logger().info(f'controller {self.params.controller} ready (sign_mode '
                               f'{self.params.sign_mode}, q_d {list(self.params.q_desired_wxyz)})')

    def _on_imu(self, msg: Imu) -> None:
        ns = ros_conv.ns_from_stamp(msg.header.stamp)
        if ns == self._last_ns:                   # lockstep re-send: same answer, no new step
            self.counters['repeated'] += 1
            self._pub_cmd.publish(self._m_cmd)
            return
        t, q, w = ros_conv.imu_sample(msg)
        try:
            out = self.controller.update(t, q, w)
        except ValueError as exc:
            self.counters['rejected_imu'] += 1
            self.get_logger().warning(f'rejected imu sample at t={t:.6f} s: {exc}', throttle_duration_sec=1.0)
            return
        stamp = msg.header.stamp
        self._last_ns = ns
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

    def publish_diagnostics(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        st = DiagnosticStatus(name=f'{self.get_name()}: controller', hardware_id='quad_ftc_rig')
        bad = self.counters['rejected_imu']
        st.level = DiagnosticStatus.WARN if bad else DiagnosticStatus.OK
        st.message = f'{bad} imu samples rejected' if bad else 'ok'
        st.values = [KeyValue(key=k, value=str(v)) for k, v in sorted(self.counters.items())]
        st.values.append(KeyValue(key='controller', value=self.params.controller))
        out = self.last_output
        if out is not None:
            angle = 2.0 * math.degrees(math.acos(min(1.0, abs(float(out.e_q_wxyz[0])))))
            st.values.append(KeyValue(key='attitude_error_deg', value=f'{angle:.6f}'))
            st.values.append(KeyValue(key='saturated', value=str(bool(out.saturated))))
            if not np.all(np.isfinite(out.thrust)):
                st.level = DiagnosticStatus.ERROR
        msg.status.append(st)
        self._pub_diag.publish(msg)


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
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = ControllerNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        spin_fast(node, executor)
    except StartupError as exc:
        print(f'controller_node: error: {exc}', file=sys.stderr, flush=True)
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
