"""ROS 2 attitude controller node: ``ros2 run quad_ftc_control controller_node``.

The core is chosen by the parameter ``controller`` (``-p controller:=pid``): a name registered in
:mod:`quad_ftc_control.registry` (``iifc``, the default, ``iifc_control_law``, ``smc``, ``pid``,
``indi``, ``oracle``, or a plug-in's) or ``module:Class``. The node declares ``controller`` first,
resolves it, then declares the core's parameters (the fields of its params dataclass, with the
registration's preset as their defaults; :func:`quad_ftc_control.registry.node_parameters`) and
:class:`~quad_ftc_control.supervisor.ControllerNodeSettings`; a params file or ``-p`` sets any of
them, and a name none of them has is a one-line error. A bad controller name is a one-line error
listing the registered ones (exit code 2).

Event-driven: each ``imu`` message -> ``core.update`` (t = IMU stamp, q wxyz, body rate) ->
``rotors/thrust_cmd`` stamped with the IMU stamp, plus the telemetry topics of the fields the
core's registration lists (``control/*``, ``observer/*``: :data:`quad_ftc_common.topics.
TELEMETRY_TOPICS`); a topic the core does not give has no publisher. A core that takes the true
lambda (``set_true_lambda``, the ``oracle``) is given each ``fault/lambda`` message the injector
publishes, taken ahead of the samples waiting with it; with ``true_lambda_stamped`` (what the
launcher sets in lockstep) a sample waits for the message stamped at or after it and the core gets
the one in force at its stamp (:class:`~quad_ftc_control.supervisor.TrueLambdaFeed`).

Each sample's stamp is judged by the lockstep contract's controller half
(:class:`quad_ftc_common.lockstep.StampPolicy`): a re-sent sample (same stamp, a lockstep plant)
gets the identical command without stepping the controller again, an older one is ignored and one
too far ahead of the clock rejected (both counted as rejections). Run with ``use_sim_time:=true``.

Safe behaviour (docs/robustness.md): a bad sample is rejected, counted per reason
(:data:`quad_ftc_common.conversions.REJECT_REASONS`) and never reaches the core; no valid sample
for ``imu_timeout_s`` after the first one -> stale, the safe output (every rotor
``collective_thrust / 4``: zero torque) is published on the watchdog ticks while the node clock is
ahead of the last answered sample; a non-finite core output is replaced by the safe output and the
controller re-initialised.
"""

from __future__ import annotations

import math
import sys

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from quad_ftc_common import conversions as conv
from quad_ftc_common import qos
from quad_ftc_common.lockstep import IGNORE, REPEAT, STEP, StampPolicy
from quad_ftc_common.node_main import lock_memory, run_node, running_fifo
from quad_ftc_common.params import ParamError, declare_parameters, plain, read_parameters
from quad_ftc_common.quaternion import error_angle_deg
from quad_ftc_common.stamps import NS_PER_S
from quad_ftc_common.topics import TELEMETRY_TOPICS
from quad_ftc_common.waitset import spin_fast_path
from quad_ftc_control import registry
from quad_ftc_control.controller import QUATERNION_NORM_TOLERANCE
from quad_ftc_control.params import ControllerParams
from quad_ftc_control.plugin import NAME_PARAMETER
from quad_ftc_control.supervisor import (
    ImuWatchdog,
    TrueLambdaFeed,
    WarningThrottle,
    safe_output_allowed,
)

WARN_PERIOD_S = 1.0  # at most one warning per rejection reason per this [s, wall]
SERVICE_PERIOD_S = 0.02  # how often the fast loop lets the executor service timers and /clock [s]


def declare_controller(node) -> tuple:
    """Declare the controller node's parameters (the module docstring) and return
    ``(registration, core params, ControllerNodeSettings)``; ParamError (one line) for a bad name,
    an unknown parameter or a bad value."""
    declare_parameters(node, {NAME_PARAMETER: registry.DEFAULT_CONTROLLER})
    name = plain(node.get_parameter(NAME_PARAMETER).value)
    if not isinstance(name, str):
        raise ParamError(f'controller: controller={name!r} must be a string (a controller name)')
    try:
        registration = registry.resolve(name)
    except registry.ControllerNotFound as exc:
        raise ParamError(f'controller: {exc}') from None
    every = registry.node_parameters(registration)
    declare_parameters(node, {k: v for k, v in every.items() if k != NAME_PARAMETER})
    values = read_parameters(node, 'controller', list(every))
    return registry.split_node_parameters(values)


def _numbers(value) -> list:
    """An output field as a list of floats (an array, a sequence or one number)."""
    if hasattr(value, 'tolist'):
        value = value.tolist()
    return list(value) if isinstance(value, (list, tuple)) else [value]


class ControllerNode(Node):
    """Controller node; see the module docstring. ``kwargs`` go to :class:`rclpy.node.Node`."""

    def __init__(self, node_name: str = 'controller', **kwargs):
        super().__init__(node_name, **kwargs)
        self.registration, self.params, self.settings = declare_controller(self)
        s = self.settings
        self.telemetry_every = s.telemetry_every
        self.imu_timeout_s = s.imu_timeout_s
        self.max_rate = s.max_angular_rate
        self.stamps = StampPolicy(s.imu_future_tolerance_s)
        self.telemetry = self.registration.telemetry  # the output fields published
        self.controller = self.registration.build(self.params)
        self._make_publishers(s.frame_id, s.control_qos)
        self._sub_imu = qos.subscription(
            self, 'imu', self._on_imu_cdr, raw=True, control_qos=s.control_qos
        )
        # the oracle's truth: fault/lambda taken with the samples, ahead of them (spin_fast)
        self._true_lambda: list | None = None
        self._sub_lambda = (
            qos.subscription(self, 'fault/lambda', self._on_lambda_cdr, raw=True)
            if self.registration.takes_true_lambda
            else None
        )
        # stamped mode (lockstep): a sample waits for the lambda in force at its stamp
        self._lambda_feed = (
            TrueLambdaFeed() if self._sub_lambda is not None and s.true_lambda_stamped else None
        )
        self._waiting_sample: tuple | None = None  # (stamp ns, the _on_sample arguments)
        self.true_lambda_late = 0  # samples answered without their lambda (none came in time)
        # The future-stamp check reads sim time from /clock taken in the same wait set as the
        # samples: rclpy's node clock moves only when the executor runs its best-effort /clock
        # callback, which the fast loop lets it do only every SERVICE_PERIOD_S of wall time, so in
        # a fast lockstep run the node clock can trail the plant by more than
        # imu_future_tolerance_s; each false rejection would cost a lockstep re-send.
        self._clock_ns: int | None = None  # newest /clock seen [ns]; None: use the node clock
        self._sub_clock = (
            qos.subscription(self, '/clock', self._on_clock_cdr, raw=True)
            if self.get_parameter('use_sim_time').value
            else None
        )
        self._make_templates()
        self.last_output = None
        # skipped: stepped through the core but not answered, a newer one already waiting
        self.counters = {'answered': 0, 'repeated': 0, 'rejected_imu': 0, 'skipped': 0}
        self.rejected = dict.fromkeys(conv.REJECT_REASONS, 0)  # per reason; sum = rejected_imu
        self.health = {
            'stale_events': 0,
            'safe_outputs': 0,
            'safe_outputs_withheld': 0,
            'nonfinite_output': 0,
        }
        self.watchdog = ImuWatchdog(self.imu_timeout_s)
        self.throttle = WarningThrottle(WARN_PERIOD_S)
        self._reported_rejections = 0
        self._reported_output_faults = 0
        # wall-clock timers: sim time stops when the plant dies, and that is when they matter
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._diag_timer = self.create_timer(
            s.diagnostics_period, self.publish_diagnostics, clock=steady
        )
        self._watchdog_timer = self.create_timer(
            min(0.1, self.imu_timeout_s / 4.0), self.check_imu_age, clock=steady
        )
        self.get_logger().info(
            f'controller {s.controller} ready ({type(self.controller).__name__} with '
            f'{type(self.params).__name__}; telemetry {", ".join(self.telemetry) or "none"}; '
            f'imu timeout {self.imu_timeout_s:g} s)'
        )

    def _make_publishers(self, frame: str, control_qos: str) -> None:
        """The command, the diagnostics, and one publisher per telemetry field of the core, as
        ``_pub_<field>`` with its CDR template (``self._telemetry``: field, attribute,
        template)."""
        self._pub_cmd = qos.publisher(self, 'rotors/thrust_cmd', control_qos)
        self._pub_diag = qos.publisher(self, 'diagnostics')
        self._telemetry = []
        for spec in TELEMETRY_TOPICS:
            if spec.field in self.telemetry:
                attr = f'_pub_{spec.field}'
                setattr(self, attr, qos.publisher(self, spec.name))
                self._telemetry.append((spec.field, attr, _telemetry_template(spec, frame)))
        publishers = [getattr(self, attr) for _, attr, _ in self._telemetry]
        self._telemetry_heard = qos.ListenerCheck(publishers)
        self._safe_tau = (
            _telemetry_template(BY_FIELD['torque'], frame) if 'torque' in self.telemetry else None
        )

    def _make_templates(self) -> None:
        """Each message of a step is packed as CDR bytes (the messages if a layout check fails)."""
        self._cmd = conv.effort_cdr(conv.make_joint_state())
        self._m_cmd = None  # the last answer (what a re-send gets)
        self._safe_cmd = conv.effort_cdr(conv.make_joint_state())  # safe output: its own templates
        self.safe_thrust = [0.25 * self._collective_thrust()] * 4  # equal thrusts: no torque

    def _collective_thrust(self) -> float:
        """The core's collective thrust T [N] (its ``collective_thrust`` parameter), the safe
        output's; a core without one gets ControllerParams' (the paper's vehicle)."""
        return float(getattr(self.params, 'collective_thrust', ControllerParams.collective_thrust))

    @property
    def stale(self) -> bool:
        return self.watchdog.stale

    @property
    def clock_ns(self) -> int | None:
        """The newest /clock the node took itself [ns] (None: none yet, or no sim time)."""
        return self._clock_ns

    # ----- input ----------------------------------------------------------------------------
    def _on_imu_cdr(self, data: bytes) -> None:
        """The imu subscription (raw): the sample's numbers read in place."""
        self._on_sample(*conv.imu_sample_from_cdr(data))

    def _on_older_imu_cdr(self, data: bytes, last: bytes) -> None:
        """A sample taken with others (fast path), ``last`` the last one taken: if that is newer
        (a real-time backlog) through the checks and the core, in order, but not answered (see
        spin_fast); if it is a copy of this one (a lockstep re-send taken with its original, or
        the answer lost), answered as if it came alone, telemetry and all."""
        stamp, newest = conv.time_ns_from_cdr(data), conv.time_ns_from_cdr(last)
        older = stamp is not None and newest is not None and stamp < newest
        self._on_sample(*conv.imu_sample_from_cdr(data), answer=not older)

    def _on_lambda_cdr(self, data: bytes) -> None:
        """fault/lambda (raw): the true lambda for a core that takes it: in stamped mode to the
        feed (a sample waiting for it goes on), else in force from the next sample."""
        parsed = conv.joint_state_from_cdr(data)
        if parsed is None:
            from rclpy.serialization import deserialize_message
            from sensor_msgs.msg import JointState

            msg = deserialize_message(data, JointState)
            sec, nanosec, lam = msg.header.stamp.sec, msg.header.stamp.nanosec, list(msg.position)
        else:
            sec, nanosec, lam = parsed[0], parsed[1], parsed[3]
        if self._lambda_feed is not None:
            self._lambda_feed.add(sec * NS_PER_S + nanosec, lam)
            waiting = self._waiting_sample
            if waiting is not None and self._lambda_feed.ready(waiting[0]):
                self._waiting_sample = None
                self._on_sample(*waiting[1])
            return
        self._give_true_lambda(lam)

    def _give_true_lambda(self, lam: list) -> None:
        """The core's true lambda from the next sample on; a bad one is ignored (warned)."""
        try:
            self.controller.set_true_lambda(lam)
        except ValueError as exc:
            self.get_logger().warning(
                f'fault/lambda ignored: {exc}', throttle_duration_sec=WARN_PERIOD_S
            )
            return
        self._true_lambda = lam

    def _on_clock_cdr(self, data: bytes) -> None:
        ns = conv.time_ns_from_cdr(data)  # reliable and in order: the newest is the latest
        if ns is not None:
            self._clock_ns = ns

    def _on_imu(self, msg) -> None:
        """One sensor_msgs/Imu message (the message form of the subscription)."""
        self._on_sample(*conv.imu_values_from_msg(msg))

    def _on_sample(self, sec: int, nanosec: int, q: list, w: list, answer: bool = True) -> None:
        try:
            ns, t, q_checked, w_checked = conv.imu_values_checked(
                sec, nanosec, q, w, QUATERNION_NORM_TOLERANCE, self.max_rate
            )
        except conv.InputRejected as exc:
            self._reject(exc.reason, str(exc))
            return
        now_ns = self._clock_ns
        if now_ns is None:
            now_ns = self.get_clock().now().nanoseconds
        decision = self.stamps.decide(ns, now_ns)
        if decision != STEP:
            self._not_stepped(decision, ns, now_ns, answer)
            return
        # stamped mode only: a held sample is answered later from these very arguments
        if self._lambda_feed is not None and not self._true_lambda_at(
            ns, (sec, nanosec, q, w, answer)
        ):
            return
        try:
            out = self.controller.update(t, q_checked, w_checked)
        except ValueError as exc:  # the core's own checks (not expected after ours)
            self._reject('invalid', str(exc))
            return
        self._alive()
        self.stamps.stepped(ns)
        if self.last_output is None:
            self._check_output_fields(out)
        values = _finite_values(out, self.telemetry)  # the thrust, then each telemetry field
        if values is None:
            self._output_fault(ns, t)
            return
        self.last_output = out
        self._m_cmd = self._cmd.pack(ns, values[0])
        if not answer:  # a newer sample waits: its answer is the one due
            self.counters['skipped'] += 1
            return
        self._pub_cmd.publish(self._m_cmd)  # the answer first: the plant waits for it
        self.counters['answered'] += 1
        if (self.counters['answered'] - 1) % self.telemetry_every or not self._telemetry_heard():
            return
        self._publish_telemetry(ns, values)

    def _true_lambda_at(self, ns: int, arguments: tuple) -> bool:
        """Stamped mode: give the core the lambda in force at the sample and return True, or hold
        the sample until it comes (False). The plant re-sending a held sample means none came in
        its re-send period (a dead injector, or one publishing slower than the control rate): the
        sample then goes on with the newest lambda known, warned and counted."""
        feed = self._lambda_feed
        if not feed.ready(ns):
            waiting = self._waiting_sample
            if waiting is None or waiting[0] != ns:
                self._waiting_sample = (ns, arguments)
                return False
            self._waiting_sample = None
            self.true_lambda_late += 1
            self.get_logger().warning(
                f'no fault/lambda stamped at or after t={ns * 1e-9:.6f} s came before the '
                f're-send ({self.true_lambda_late} samples so far): the oracle uses the newest '
                f'it has (injector publish_rate below the control rate, or no injector?)',
                throttle_duration_sec=WARN_PERIOD_S,
            )
        self._give_true_lambda(feed.at(ns))
        return True

    def _check_output_fields(self, out) -> None:
        """The first output has the telemetry fields the core's registration lists; one it lacks
        is logged once and not published."""
        missing = [f for f in self.telemetry if not hasattr(out, f)]
        if missing:
            self.get_logger().error(
                f'controller {self.settings.controller}: the output has no {missing} '
                f'(its registration lists them): not published'
            )
            self.telemetry = tuple(f for f in self.telemetry if f not in missing)
            self._telemetry = [x for x in self._telemetry if x[0] not in missing]

    def _not_stepped(self, decision: str, ns: int, now_ns: int, answer: bool) -> None:
        """A stamp the lockstep contract does not step: a re-send answered again, an older or a
        future stamp rejected."""
        if decision == REPEAT:  # lockstep re-send: same answer, no new step
            self._alive()
            self.counters['repeated'] += 1
            if answer:
                self._pub_cmd.publish(self._m_cmd)
        elif decision == IGNORE:
            self._reject(
                'old_stamp',
                f'stamp {ns} ns is older than the last accepted one {self.stamps.last_ns} ns',
            )
        else:
            clock = 'node clock' if self._clock_ns is None else 'newest /clock'
            tolerance_s = self.stamps.future_tolerance_ns * 1e-9
            self._reject(
                'future_stamp',
                f'stamp {ns} ns is {(ns - now_ns) * 1e-9:.3f} s ahead of '
                f'the {clock} (tolerance imu_future_tolerance_s='
                f'{tolerance_s:g} s)',
            )

    def _publish_telemetry(self, ns: int, values: list) -> None:
        """The telemetry topics of the core's fields, in the topic table's order; ``values``: the
        output's numbers as _finite_values gives them (each field at 1 + its index in
        ``self.telemetry``)."""
        telemetry = self.telemetry
        for field, attr, template in self._telemetry:
            getattr(self, attr).publish(template.pack(ns, values[1 + telemetry.index(field)]))

    def _reject(self, reason: str, text: str) -> None:
        """Count a rejected sample; warn at most once per WARN_PERIOD_S per reason."""
        self.rejected[reason] += 1
        self.counters['rejected_imu'] += 1
        suppressed = self.throttle.admit(reason)
        if suppressed is not None:
            extra = (
                f' ({suppressed} more {reason} rejections since the last warning)'
                if suppressed
                else ''
            )
            self.get_logger().warning(f'rejected imu sample ({reason}): {text}{extra}')

    def _output_fault(self, ns: int, t: float) -> None:
        """The core produced a non-finite output: publish the safe output instead, start afresh."""
        self.health['nonfinite_output'] += 1
        self.get_logger().error(
            f'non-finite control output at t={t:.6f} s: safe output published '
            f'instead; controller re-initialised',
            throttle_duration_sec=WARN_PERIOD_S,
        )
        self.controller = self.registration.build(self.params)  # the next sample initialises it
        if self._true_lambda is not None:
            self.controller.set_true_lambda(self._true_lambda)
        self._publish_safe(ns)
        self._m_cmd = self._cmd.pack(ns, self.safe_thrust)  # what a re-send gets
        self.publish_diagnostics()

    # ----- stale imu ------------------------------------------------------------------------
    def _alive(self) -> None:
        gap = self.watchdog.alive()
        if gap is not None:
            self.get_logger().info(f'imu fresh again after {gap:.2f} s stale: control resumed')
            self.publish_diagnostics()

    def imu_age(self) -> float | None:
        """Wall time since the last valid imu sample [s] (None before the first)."""
        return self.watchdog.age()

    def check_imu_age(self) -> None:
        """Watchdog tick (wall clock): enter stale after ``imu_timeout_s``; publish the safe
        output."""
        if self.watchdog.tick():
            self.health['stale_events'] = self.watchdog.stale_events
            self.get_logger().warning(
                f'imu stale: no valid sample for {self.watchdog.age():.2f} s '
                f'(imu_timeout_s={self.imu_timeout_s:g}); safe output: {self.safe_thrust[0]:g} N '
                f'per rotor (collective thrust, zero torque)'
            )
            self.publish_diagnostics()
        if self.watchdog.stale:
            now = self.get_clock().now()
            if safe_output_allowed(now.nanoseconds, self.stamps.last_ns):
                self._publish_safe(now.nanoseconds)
            else:  # node clock stopped: see the module docstring
                self.health['safe_outputs_withheld'] += 1

    def _publish_safe(self, ns: int) -> None:
        self.health['safe_outputs'] += 1
        self._pub_cmd.publish(self._safe_cmd.pack(ns, self.safe_thrust))
        if self._safe_tau is not None:
            self._pub_torque.publish(self._safe_tau.pack(ns, (0.0, 0.0, 0.0)))

    # ----- reporting ------------------------------------------------------------------------
    def publish_diagnostics(self) -> None:
        """One DiagnosticStatus: ERROR while stale or after a non-finite output since the last
        report, WARN if samples were rejected since the last report, else OK; cumulative counters
        as values."""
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
        level = 'error' if self.stale or new_faults else 'warn' if new_rejections else 'ok'
        message = (
            '; '.join(problems) if problems else ('ok' if age is not None else 'waiting for imu')
        )
        status = conv.diagnostic_status(
            f'{self.get_name()}: controller', level, message, self._diagnostic_values(age)
        )
        self._pub_diag.publish(conv.diagnostic_array(self.get_clock().now().to_msg(), [status]))

    def _diagnostic_values(self, age: float | None) -> list:
        """(key, text) pairs of the diagnostics: the counters, the health, the last output."""
        values = [(k, str(v)) for k, v in sorted(self.counters.items())]
        values += [(f'rejected/{k}', str(v)) for k, v in self.rejected.items()]
        values += [(k, str(v)) for k, v in self.health.items()]
        values += [
            ('stale', str(self.stale)),
            ('imu_age_s', '' if age is None else f'{age:.3f}'),
            ('imu_timeout_s', f'{self.imu_timeout_s:g}'),
            ('controller', self.settings.controller),
        ]
        out = self.last_output
        if out is not None and hasattr(out, 'e_q_wxyz'):
            values.append(('attitude_error_deg', f'{error_angle_deg(out.e_q_wxyz):.6f}'))
        if out is not None and hasattr(out, 'saturated'):
            values.append(('saturated', str(bool(out.saturated))))
        return values


def _finite_values(out, telemetry) -> list | None:
    """The thrust and every published telemetry field of an output as lists of floats (thrust
    first, then ``telemetry``'s order), or None unless all are finite: one sum over all of them
    (NaN and Inf propagate through it). A sum that overflows with finite terms (values near
    1e308) also reads as non-finite, which is the conservative side (the safe output goes out
    instead). The lists are what the command and the telemetry are packed from."""
    thrust = _numbers(out.thrust)
    values = [thrust]
    total = sum(thrust)
    for field in telemetry:
        numbers = _numbers(getattr(out, field))
        values.append(numbers)
        total += sum(numbers)
    return values if math.isfinite(total) else None


BY_FIELD = {spec.field: spec for spec in TELEMETRY_TOPICS}


def _telemetry_template(spec, frame: str):
    """The CDR template of a telemetry topic: its message type, the vector frame ``frame``; a
    JointState carries the rotors' positions, or one named after its field (``r``)."""
    if spec.msgtype == 'geometry_msgs/msg/QuaternionStamped':
        return conv.quaternion_cdr(conv.make_quaternion_stamped(frame))
    if spec.msgtype == 'geometry_msgs/msg/Vector3Stamped':
        return conv.vector3_cdr(conv.make_vector3_stamped(frame))
    if spec.field == 'lambda_hat':
        return conv.position_cdr(conv.make_joint_state())
    return conv.position_cdr(conv.make_joint_state([spec.field]), 1)


def spin_fast(node: ControllerNode, executor, service_period: float = SERVICE_PERIOD_S) -> None:
    """The imu subscription and the node's own ``/clock`` on the wait-set fast path, the rest
    (rclpy's ``/clock``, the timers, parameter services) through the executor about every
    ``service_period`` s (quad_ftc_common.waitset). Only the newest waiting sample is answered:
    after the machine stalled (a real-time run) the plant has published every overdue sample, and
    answering each in turn, with its telemetry, would delay the answer to the newest by the whole
    backlog. The older ones still go through the checks and the core, in order, so the
    controller's state is what every sample makes it (the headless replay of a real-time run stays
    exact); they count as ``skipped`` and get no command and no telemetry. Their answers could not
    have acted anyway: the newest answer the plant has by D_k is the one it applies. A lockstep
    plant has one sample out at a time, though maybe in several copies (re-sent): a copy of the
    last sample taken is answered as if it came alone, so its flight and its telemetry do not
    change."""
    extra = tuple(s for s in (node._sub_lambda, node._sub_clock) if s is not None)
    spin_fast_path(
        node, executor, node._sub_imu, service_period, extra, on_older=node._on_older_imu_cdr
    )


def main(args=None) -> int:
    # a real-time run (the launcher's SCHED_FIFO): see lock_memory
    if running_fifo() and not lock_memory():
        print(
            'controller_node: mlockall not permitted: pages may be faulted in during the run',
            file=sys.stderr,
        )
    return run_node('controller_node', 'controller', ControllerNode, spin_fast, args)


if __name__ == '__main__':
    sys.exit(main())
