"""ROS 2 node of the rig's plant: ``ros2 run quad_ftc_sim plant_node``.

Thin wrapper around :class:`quad_ftc_sim.plant.Plant`: reads parameters, converts messages, steps
the core, publishes. Two time modes (parameter ``time_mode``):

``lockstep`` (default)
    The plant owns ``/clock``. Step k: publish ``imu`` stamped t_k (first: it is the critical path),
    then ``/clock`` = t_k (every ``clock_every``-th step) and ``rotors/state`` (every
    ``state_every``-th step) while the controller computes; wait for the ``rotors/thrust_cmd``
    whose ``header.stamp`` equals t_k; then ``plant.step(cmd, 1 / control_rate)``. A run is
    deterministic and as fast as the round trip allows. If no answer comes within
    ``lockstep_resend_s`` the same IMU sample is re-published (the controller answers a repeated
    stamp with its cached command); after ``lockstep_timeout_s`` the node exits with an error
    naming the missing peer.
``realtime``
    A periodic task at ``control_rate`` on absolute wall deadlines D_k = t0 + k / control_rate,
    the way a real-time executive runs it. At D_k the plant latches the command for the period
    starting now and publishes ``imu`` sample k (computed ahead: it depends only on the command
    latched at D_{k-1}), then integrates the period just begun (its ``plant_rate`` sub-steps)
    and prepares sample k+1. The latch rule: **the command
    answering sample k-1 (stamp t_{k-1}) is applied over [t_k, t_{k+1}) if the plant has received
    it by D_k; otherwise the previous command is held and a missed deadline is counted** (a late
    answer is never applied). So every command acts exactly one control period after the sample it
    answers (one sample of transport delay, on top of the profile's ``command_delay_steps``), which
    the controller models (``observer_regressor: actuator_model`` with one more
    ``actuator_delay_steps``; the launcher passes that in real-time runs). Without misses the flight
    is the lockstep flight with ``command_delay_steps + 1``. Before the first answer every rotor
    holds ``initial_rotor_thrust``. A wake-up later than a whole period integrates and publishes
    every overdue sample at once (``late_ticks``). The plant still publishes ``/clock`` (plant
    time, advancing at the wall rate) and stamps with it, so the fault schedule, the injector's
    truth, the controller and the bag share one time origin (the run's start) in both modes. At
    the end it logs ``realtime stats {json}``: achieved rates, tick lateness, command period
    jitter, IMU-to-command latency, missed deadlines.

Both modes first wait (up to ``startup_timeout_s``) for the fault schedule on ``fault/schedule``
(if ``wait_for_fault_schedule``) and for matching: ``imu`` subscribers >= ``min_imu_subscribers``
and a ``rotors/thrust_cmd`` publisher. ``duration`` > 0 ends the run: the node logs ``done`` and
exits 0.
"""
from __future__ import annotations

import dataclasses
import gc
import json
import math
import sys
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

from quad_ftc_fault.faults import FaultSchedule, FaultScheduleError
from quad_ftc_fault.ros_conv import ParamsFileError, check_command_line
from quad_ftc_sim import ros_conv
from quad_ftc_sim.plant import ParamError, Plant, PlantParams

# Depth 2000 (4 s at 500 Hz), as the controller's: with 100 a loaded recorder lost bursts of 24-104
# imu / rotors/state samples per 170 s paper run (publisher sequence gaps in the bag).
LOCKSTEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2000,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)

# Node-level parameters (PlantParams fields are declared from the dataclass itself).
NODE_DEFAULTS = {
    'time_mode': 'lockstep',          # 'lockstep' | 'realtime'
    'control_rate': 500.0,            # IMU / control rate [Hz]; IMU published once per period
    'duration': 0.0,                  # sim time to run [s]; 0 = forever
    'wait_for_fault_schedule': True,  # hold the first step until fault/schedule arrived
    'min_imu_subscribers': 1,         # matching before the first step (2 with a recorder)
    'lockstep_resend_s': 0.5,         # re-publish the IMU sample after this wall time [s]
    'lockstep_timeout_s': 10.0,       # give up waiting for a command after this wall time [s]
    'startup_timeout_s': 60.0,        # give up waiting for schedule / matching [s]
    'frame_id': 'base_link',          # Imu header.frame_id (body frame, FLU)
    'progress_period': 1.0,           # log sim time every this many sim seconds (0 = never)
    'clock_every': 1,                 # publish /clock every n-th control step (1 = every step)
    'state_every': 1,                 # publish rotors/state every n-th control step
}
# Parameters every rclpy node may receive from the command line / launcher.
_ALWAYS_ACCEPTED = {'use_sim_time', 'start_type_description_service'}


class StartupError(RuntimeError):
    """A parameter or the start-up handshake failed; the message is one line for the user."""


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
    """A dataclass default as a ROS parameter value (tuples -> lists)."""
    if isinstance(value, tuple):
        return [float(v) for v in value]
    return value


def _plain(value):
    """A ROS parameter value as plain Python (array.array / numpy -> list)."""
    if hasattr(value, 'tolist'):
        return value.tolist()
    if not isinstance(value, (str, bytes, bool, int, float)) and hasattr(value, '__iter__'):
        return list(value)
    return value


def unknown_overrides(node: Node, declared: set[str]) -> list[str]:
    """Parameter overrides given to ``node`` (params file, -p, parameter_overrides) never declared."""
    overrides = getattr(node, '_parameter_overrides', {}) or {}
    return sorted(n for n in overrides
                  if n not in declared and n not in _ALWAYS_ACCEPTED and not n.startswith('qos_overrides.'))


class PlantNode(Node):
    """Plant node; see the module docstring. ``kwargs`` go to :class:`rclpy.node.Node`."""

    def __init__(self, node_name: str = 'plant', **kwargs):
        super().__init__(node_name, **kwargs)
        dyn = ParameterDescriptor(dynamic_typing=True)
        plant_fields = {f.name: f.default for f in dataclasses.fields(PlantParams)}
        for name, default in {**NODE_DEFAULTS, **plant_fields}.items():
            self.declare_parameter(name, _ros_value(default), dyn)
        unknown = unknown_overrides(self, set(NODE_DEFAULTS) | set(plant_fields))
        if unknown:
            raise StartupError(f'plant: unknown parameter(s) {unknown}; accepted: '
                               f'{sorted(set(NODE_DEFAULTS) | set(plant_fields))}')
        cfg = {n: _plain(self.get_parameter(n).value) for n in NODE_DEFAULTS}
        self.cfg = self._validate_node_params(cfg)
        try:
            self.params = PlantParams.from_mapping(
                {n: _plain(self.get_parameter(n).value) for n in plant_fields})
        except ParamError as exc:
            raise StartupError(str(exc)) from None
        self.plant = Plant(self.params)
        self.control_period = 1.0 / self.cfg['control_rate']
        try:
            self.plant.substeps_for(self.control_period)
        except ValueError:
            raise StartupError(
                f"plant: control_rate={self.cfg['control_rate']} must divide plant_rate="
                f'{self.params.plant_rate} (the control period must be whole plant sub-steps)') from None
        self.period_ns = ros_conv.ns_from_sec(self.control_period)

        self._pub_clock = self.create_publisher(Clock, '/clock', LOCKSTEP_QOS)  # a recorder misses none
        self._pub_imu = self.create_publisher(Imu, 'imu', LOCKSTEP_QOS)
        self._pub_state = self.create_publisher(JointState, 'rotors/state', LOCKSTEP_QOS)
        self._pub_diag = self.create_publisher(DiagnosticArray, 'diagnostics', 10)
        self._sub_cmd = self.create_subscription(JointState, 'rotors/thrust_cmd', self._on_cmd,
                                                 LOCKSTEP_QOS)
        self._sub_schedule = self.create_subscription(String, 'fault/schedule', self._on_schedule,
                                                      LATCHED_QOS)

        p = self.params
        sample_rate = self.cfg['control_rate']
        gyro_var = (p.gyro_noise_density ** 2) * sample_rate  # per-sample variance [(rad/s)^2]
        att_var = p.attitude_noise_std ** 2
        self._imu_msg = ros_conv.make_imu(self.cfg['frame_id'], [att_var] * 3, [gyro_var] * 3)
        cdr = ros_conv.ImuCdr(self._imu_msg)
        self._imu_cdr = cdr if cdr.ok else None
        self._imu = self._imu_msg          # what goes out: the message, or its CDR bytes
        self._state = ros_conv.make_rotor_state()
        cdr = ros_conv.RotorStateCdr(self._state)
        self._state_cdr = cdr if cdr.ok else None
        self._clock_msg = Clock()

        self._clock_every = self.cfg['clock_every']
        self._state_every = self.cfg['state_every']

        # command bookkeeping
        self._expect_ns: int | None = None   # lockstep: stamp of the IMU sample awaiting its answer
        self._cmd = [float(p.initial_rotor_thrust)] * 4   # last accepted command [N] (plain floats)
        self._cmd_ns = -1                    # stamp of the last accepted command
        self._last_sample_ns = -1            # realtime: stamp of the last published sample
        self.counters = {'rejected_cmd': 0, 'stale_cmd': 0, 'future_cmd': 0, 'imu_resent': 0,
                         'schedules': 0, 'clamped_cmd': 0}
        self._thrust_limits = (self.params.thrust_min, self.params.thrust_max)
        self.schedule: FaultSchedule | None = None
        self.done = False
        self.exit_code = 0
        self.steps = 0
        self._rt_t0: float | None = None
        self.latencies: list[float] = []       # realtime: IMU stamp -> command reception [s]
        self.cmd_wall: list[float] = []        # realtime: wall time of each accepted command [s]
        self.latency_stamps: list[int] = []    # realtime: stamp [ns] of the sample each latency is for
        self.missed_at: list[float] = []       # realtime: plant times [s] of the first missed deadlines
        self.tick_late: list[float] = []       # realtime: publish time of sample k - D_k [s]
        self.rt_stats: dict | None = None      # realtime: the summary logged at the end
        self.wait_s = 0.0                        # lockstep: wall time spent waiting for commands [s]
        self.split_s = [0.0, 0.0, 0.0]           # lockstep: imu measure+publish, /clock+rotors/state, step [s]
        self._next_progress = self.cfg['progress_period']

    # ----- parameters -------------------------------------------------------------------------
    @staticmethod
    def _validate_node_params(cfg: dict) -> dict:
        def bad(name, accepted):
            raise StartupError(f'plant: {name}={cfg[name]!r} is invalid; accepted: {accepted}')

        if cfg['time_mode'] not in ('lockstep', 'realtime'):
            bad('time_mode', "'lockstep' or 'realtime'")
        for name in ('control_rate', 'lockstep_resend_s', 'lockstep_timeout_s', 'startup_timeout_s'):
            v = cfg[name]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                bad(name, 'a number > 0')
            cfg[name] = float(v)
        for name in ('duration', 'progress_period'):
            v = cfg[name]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                bad(name, 'a number >= 0 (0 = off)')
            cfg[name] = float(v)
        v = cfg['min_imu_subscribers']
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            bad('min_imu_subscribers', 'an integer >= 0')
        for name in ('clock_every', 'state_every'):
            v = cfg[name]
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                bad(name, 'an integer >= 1 (1 = every control step)')
        if not isinstance(cfg['wait_for_fault_schedule'], bool):
            bad('wait_for_fault_schedule', 'true or false')
        if not isinstance(cfg['frame_id'], str) or not cfg['frame_id']:
            bad('frame_id', 'a non-empty string')
        return cfg

    # ----- callbacks --------------------------------------------------------------------------
    def _on_schedule(self, msg: String) -> None:
        try:
            schedule = FaultSchedule.from_json(msg.data)
        except FaultScheduleError as exc:
            self.counters['rejected_schedule'] = self.counters.get('rejected_schedule', 0) + 1
            self.get_logger().error(f'rejected fault schedule: {exc}')
            return
        self.schedule = schedule
        self.plant.set_fault_schedule(schedule)
        self.counters['schedules'] += 1
        self.get_logger().info(f'fault schedule received: {len(schedule.entries)} entries, '
                               f'transitions at {schedule.transition_times()} s')

    def _on_cmd(self, msg: JointState) -> None:
        # hot path of both modes: plain floats, no numpy, nothing beyond the checks
        stamp = msg.header.stamp
        ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        try:
            cmd = ros_conv.thrust_list_from_joint_state(msg)
        except ValueError as exc:
            self._reject('rejected_cmd', f'rejected thrust_cmd: {exc}')
            return
        isfinite = math.isfinite
        if not (isfinite(cmd[0]) and isfinite(cmd[1]) and isfinite(cmd[2]) and isfinite(cmd[3])):
            self._reject('rejected_cmd', 'rejected thrust_cmd: non-finite thrust')
            return
        lo, hi = self._thrust_limits
        if not (lo <= cmd[0] <= hi and lo <= cmd[1] <= hi and lo <= cmd[2] <= hi and lo <= cmd[3] <= hi):
            # accepted, but the rotor driver (the plant core) clamps it to [thrust_min, thrust_max]
            self.counters['clamped_cmd'] += 1
            self.get_logger().warning(f'thrust_cmd outside [{lo}, {hi}] N: clamped per rotor',
                                      throttle_duration_sec=1.0)
        expect = self._expect_ns
        if expect is not None:                   # lockstep: only the answer to the pending sample
            if ns == expect:
                self._cmd = cmd
                self._cmd_ns = ns
            elif ns < expect:
                self.counters['stale_cmd'] += 1  # e.g. the second answer to a re-sent sample
            else:
                self._reject('future_cmd', f'rejected thrust_cmd stamped {ns} ns, ahead of the '
                                           f'pending sample {expect} ns')
        elif ns > self._last_sample_ns:          # realtime: no sample with that stamp went out
            self._reject('future_cmd', f'rejected thrust_cmd stamped {ns} ns, ahead of the last '
                                       f'sample {self._last_sample_ns} ns')
        elif ns > self._cmd_ns:                  # realtime: the newest answer (latched at a deadline)
            self._cmd = cmd
            self._cmd_ns = ns
            if self._rt_t0 is not None:          # sample-to-command latency [s] (plant time)
                now = time.monotonic()
                self.cmd_wall.append(now)
                self.latencies.append(now - self._rt_t0 - ns * 1e-9)
                self.latency_stamps.append(ns)
        else:
            self.counters['stale_cmd'] += 1      # repeated or older answer

    def _reject(self, key: str, text: str) -> None:
        self.counters[key] += 1
        self.get_logger().warning(text, throttle_duration_sec=1.0)

    # ----- publishing -------------------------------------------------------------------------
    def _publish_sample(self, t_ns: int, k: int) -> None:
        """Publish imu, then /clock and rotors/state (when due), for the plant state at t_ns (step k)."""
        self._publish_imu(t_ns)
        self._publish_aux(t_ns, k)

    def _publish_imu(self, t_ns: int) -> None:
        # the critical path: the controller answers this while the rest is still going out
        self._fill_imu(t_ns)
        self._pub_imu.publish(self._imu)

    def _fill_imu(self, t_ns: int) -> None:
        sample = self.plant.measure(self.control_period)
        if self._imu_cdr is not None:
            self._imu = self._imu_cdr.pack(t_ns, sample.q_wxyz.tolist(), sample.omega.tolist())
        else:
            ros_conv.fill_imu(self._imu, t_ns, sample.q_wxyz, sample.omega)

    def _publish_aux(self, t_ns: int, k: int) -> None:
        if k % self._clock_every == 0:
            ros_conv.stamp_from_ns(t_ns, self._clock_msg.clock)
            self._pub_clock.publish(self._clock_msg)
        if k % self._state_every == 0:
            plant = self.plant
            if self._state_cdr is not None:
                self._pub_state.publish(self._state_cdr.pack(t_ns, plant.rotor_speed.tolist(),
                                                             plant.rotor_thrust.tolist()))
            else:
                ros_conv.fill_rotor_state(self._state, t_ns, plant.rotor_speed, plant.rotor_thrust)
                self._pub_state.publish(self._state)

    def publish_diagnostics(self, t_ns: int) -> None:
        msg = DiagnosticArray()
        ros_conv.stamp_from_ns(t_ns, msg.header.stamp)
        st = DiagnosticStatus(name=f'{self.get_name()}: plant', hardware_id='quad_ftc_rig')
        bad = self.counters['rejected_cmd'] + self.counters['future_cmd']
        st.level = DiagnosticStatus.WARN if bad else DiagnosticStatus.OK
        st.message = f'{bad} commands rejected' if bad else 'ok'
        st.values = [KeyValue(key=k, value=str(v)) for k, v in sorted(self.counters.items())]
        st.values.append(KeyValue(key='steps', value=str(self.steps)))
        msg.status.append(st)
        self._pub_diag.publish(msg)

    def _progress(self, t: float) -> None:
        period = self.cfg['progress_period']
        if period > 0 and t + 1e-9 >= self._next_progress:
            self.get_logger().info(f'progress t={t:.3f} s')
            self.publish_diagnostics(ros_conv.ns_from_sec(t))
            self._next_progress += period

    # ----- start-up ---------------------------------------------------------------------------
    def missing_peers(self) -> list[str]:
        """What the start-up handshake still waits for (empty = ready)."""
        missing = []
        if self.cfg['wait_for_fault_schedule'] and self.schedule is None:
            missing.append('the fault schedule on fault/schedule (is the injector running?)')
        n_sub = self._pub_imu.get_subscription_count()
        if n_sub < self.cfg['min_imu_subscribers']:
            missing.append(f'imu subscribers: {n_sub} of {self.cfg["min_imu_subscribers"]} '
                           f'(controller, recorder?)')
        if self._sub_cmd.get_publisher_count() < 1:
            missing.append('a publisher on rotors/thrust_cmd (is the controller running?)')
        return missing

    def wait_for_peers(self, executor, timeout: float | None = None) -> None:
        """Spin ``executor`` until :meth:`missing_peers` is empty; StartupError after timeout."""
        timeout = self.cfg['startup_timeout_s'] if timeout is None else timeout
        deadline = time.monotonic() + timeout
        while True:
            missing = self.missing_peers()
            if not missing:
                return
            if time.monotonic() > deadline:
                raise StartupError(f'plant: still waiting after {timeout:.1f} s for ' + '; '.join(missing))
            executor.spin_once(timeout_sec=0.05)

    # ----- lockstep ---------------------------------------------------------------------------
    def run_lockstep(self, executor, max_steps: int | None = None, fast: bool = False) -> None:
        """Run lockstep steps on ``executor`` until ``duration`` (or ``max_steps``) is reached.

        ``executor`` must contain this node (in-process tests add the peers to it too). With
        ``fast`` (only valid when the peers run elsewhere, as with ``ros2 run``) the command is
        awaited through a :class:`SubscriptionWaiter` and the executor only services the other
        entities (fault schedule, parameter services) about every 50 ms of wall time.
        Raises StartupError when a command does not arrive within ``lockstep_timeout_s``.
        """
        resend = self.cfg['lockstep_resend_s']
        timeout = self.cfg['lockstep_timeout_s']
        duration = self.cfg['duration']
        spin_once = executor.spin_once
        waiter = SubscriptionWaiter(self.context, self._sub_cmd) if fast else None
        if waiter is not None and not waiter.available:
            waiter = None
        period_ns = self.period_ns
        dt = self.control_period
        wall0 = time.monotonic()
        next_service = wall0 + 0.05
        steps0 = self.steps
        monotonic = time.monotonic
        publish_imu = self._publish_imu
        publish_aux = self._publish_aux
        split = self.split_s                 # wall time per part of the step [s], summed
        while max_steps is None or self.steps - steps0 < max_steps:
            k = self.steps
            t_ns = k * period_ns
            self._expect_ns = t_ns
            t_a = monotonic()
            publish_imu(t_ns)
            t_b = monotonic()
            publish_aux(t_ns, k)
            if duration > 0 and t_ns * 1e-9 >= duration - 1e-9:
                self._finish(t_ns, monotonic() - wall0, self.steps - steps0)
                break
            start = monotonic()
            split[0] += t_b - t_a
            split[1] += start - t_b
            next_resend = start + resend
            while self._cmd_ns != t_ns:
                if waiter is not None:
                    waiter.wait_and_take(20_000_000)
                else:
                    spin_once(timeout_sec=0.002)
                if self._cmd_ns == t_ns:
                    break
                now = monotonic()
                if now >= next_resend:
                    if now - start >= timeout:
                        raise StartupError(
                            f'plant: no rotors/thrust_cmd for the IMU sample at t={t_ns * 1e-9:.3f} s within '
                            f'{timeout:.1f} s (controller dead or not answering; thrust_cmd publishers: '
                            f'{self._sub_cmd.get_publisher_count()})')
                    self.counters['imu_resent'] += 1
                    self._pub_imu.publish(self._imu)
                    next_resend = now + resend
                if waiter is not None and now >= next_service:
                    spin_once(timeout_sec=0)
                    next_service = now + 0.05
            t_d = monotonic()
            self.wait_s += t_d - start
            self.plant.step(self._cmd, dt)
            split[2] += monotonic() - t_d
            self.steps += 1
            self._progress(self.steps * period_ns * 1e-9)
            if waiter is not None:
                now = monotonic()
                if now >= next_service:
                    spin_once(timeout_sec=0)
                    next_service = now + 0.05
        self._expect_ns = None

    def _finish(self, t_ns: int, wall: float, steps: int) -> None:
        self.publish_diagnostics(t_ns)
        # every sample must reach every reader (the recorder may lag) before 'done': the launcher
        # stops the run on that line, and what this process has not delivered dies with it
        from rclpy.duration import Duration
        acked = []
        for pub in (self._pub_imu, self._pub_state, self._pub_clock):
            t_wait = time.monotonic()
            if not pub.wait_for_all_acked(Duration(seconds=5.0)):
                self.get_logger().warning(f'{pub.topic_name}: not every reader acknowledged the last '
                                          f'samples within 5 s')
            acked.append(f'{pub.topic_name} {time.monotonic() - t_wait:.3f} s')
        self.get_logger().info('end of run: readers acknowledged ' + ', '.join(acked))
        q = self.plant.q_wxyz
        rate = steps / wall if wall > 0 else float('nan')
        rtf = steps * self.control_period / wall if wall > 0 else float('nan')
        if self.latencies:
            lat = np.array(self.latencies) * 1e3
            self.get_logger().info(
                f'command latency (IMU stamp -> command received) over {lat.size} commands: p50 '
                f'{np.percentile(lat, 50):.3f} ms, p99 {np.percentile(lat, 99):.3f} ms, max {lat.max():.3f} ms; '
                f'missed deadlines: {self.counters.get("missed_deadlines", 0)}, '
                f'late ticks: {self.counters.get("late_ticks", 0)}')
        if self.cfg['time_mode'] == 'lockstep' and steps > 0:
            imu, aux, step = (1e6 * x / steps for x in self.split_s)
            self.get_logger().info(
                f'lockstep: {1e6 * self.wait_s / steps:.0f} us per step waiting for the command (publish -> '
                f'answer received), {1e6 * (wall - self.wait_s) / steps:.0f} us in the plant node (imu measure + '
                f'publish {imu:.0f}, /clock + rotors/state {aux:.0f}, integration {step:.0f}, rest '
                f'{1e6 * (wall - self.wait_s) / steps - imu - aux - step:.0f})')
        self.get_logger().info(
            f'done t={t_ns * 1e-9:.3f} s steps={steps} wall={wall:.2f} s steps_per_s={rate:.0f} '
            f'rtf={rtf:.2f} q_wxyz=[{q[0]:.9f}, {q[1]:.9f}, {q[2]:.9f}, {q[3]:.9f}]')
        self.done = True

    # ----- realtime ---------------------------------------------------------------------------
    def run_realtime(self, executor, fast: bool = False) -> None:
        """Run with plant time locked to the wall clock until ``duration`` (forever if 0).

        A periodic task on absolute deadlines D_k = t0 + k * T (T = 1 / control_rate; no drift).
        At D_k: latch the command for [t_k, t_{k+1}) -- the answer to sample k-1 if it has been
        received, else hold the previous one and count ``missed_deadlines`` -- and publish sample
        k; then integrate [t_k, t_{k+1}) with the latched command (``plant_rate`` sub-steps) and
        prepare sample k+1, which depends on nothing else, so that D_{k+1} only publishes it. Between
        deadlines the node takes commands (through a :class:`SubscriptionWaiter` with ``fast``,
        peers in other processes; else ``executor.spin_once``) and services the executor about
        every 50 ms. A wake-up more than a period late handles every overdue deadline at once
        (each of those samples misses its answer) and counts ``late_ticks``.
        """
        waiter = SubscriptionWaiter(self.context, self._sub_cmd) if fast else None
        if waiter is not None and not waiter.available:
            waiter = None
        T = self.control_period
        period_ns = self.period_ns
        substeps = self.plant.substeps_for(T)
        duration = self.cfg['duration']
        last_k = int(round(duration / T)) if duration > 0 else None
        monotonic = time.monotonic
        counters = self.counters
        counters.setdefault('missed_deadlines', 0)
        counters.setdefault('late_ticks', 0)
        tick_late = self.tick_late
        publish = self._pub_imu.publish
        applied = list(self._cmd)            # command acting over the current period
        self._expect_ns = None
        k = 0
        self._fill_imu(0)
        t0 = monotonic()
        self._rt_t0 = t0
        self._last_sample_ns = 0
        publish(self._imu)
        tick_late.append(0.0)
        self._publish_aux(0, 0)
        # Sample k+1 depends only on the command latched at D_k, so it is computed right after
        # sample k went out, and at D_{k+1} it is only published (no integration on the latency path).
        self.plant.step(applied, T)
        self._fill_imu(period_ns)
        next_service = t0 + 0.05
        answered = 0
        while True:
            deadline = t0 + (k + 1) * T
            while True:                      # take commands until the next deadline
                remaining = deadline - monotonic()
                if remaining <= 0.0:
                    break
                if waiter is not None:
                    waiter.wait_and_take(int(remaining * 1e9))
                else:
                    executor.spin_once(timeout_sec=remaining)
            woke = monotonic()
            due = int((woke - t0) / T)
            if due - k > 1:
                counters['late_ticks'] += 1
            while k < due:
                k += 1                       # D_k: latch for [t_k, t_{k+1}), publish sample k
                if self._cmd_ns == (k - 1) * period_ns:
                    applied = self._cmd      # the answer to sample k-1, in time
                    answered += 1
                else:
                    counters['missed_deadlines'] += 1
                    if len(self.missed_at) < 50:   # where they were: one burst or spread out
                        self.missed_at.append(round(k * T, 3))
                t_ns = k * period_ns
                self.steps = k
                self._last_sample_ns = t_ns
                publish(self._imu)           # sample k, prepared at D_{k-1}
                tick_late.append(woke - (t0 + k * T))
                self._publish_aux(t_ns, k)
                self._progress(k * T)
                if last_k is not None and k >= last_k:
                    self._finish_realtime(t0, k, substeps, answered)
                    self._finish(t_ns, monotonic() - t0, k)
                    return
                self.plant.step(applied, T)  # [t_k, t_{k+1}) with the command just latched
                self._fill_imu(t_ns + period_ns)
            now = monotonic()
            if now >= next_service:
                executor.spin_once(timeout_sec=0)
                next_service = now + 0.05

    def _finish_realtime(self, t0: float, k: int, substeps: int, answered: int) -> None:
        """Compute and log the real-time statistics (``rt_stats``) of a run that published k+1 samples."""
        T = self.control_period
        wall = k * T + self.tick_late[-1]          # t0 -> the wake-up for the last sample [s]
        late = np.asarray(self.tick_late) * 1e6
        lat = np.asarray(self.latencies) * 1e6
        arr = np.diff(np.asarray(self.cmd_wall)) * 1e6 if len(self.cmd_wall) > 1 else np.zeros(0)
        jitter = np.abs(arr - T * 1e6)

        def stats(x):
            if x.size == 0:
                return None
            return {'p50': float(np.percentile(x, 50)), 'p99': float(np.percentile(x, 99)),
                    'max': float(x.max()), 'n': int(x.size)}

        self.rt_stats = {
            'wall_s': wall, 'samples': k + 1, 'steps': k,
            'plant_rate_hz': k * substeps / wall if wall else None,
            'imu_rate_hz': k / wall if wall else None,
            'control_rate_hz': (len(self.cmd_wall) - 1) / (self.cmd_wall[-1] - self.cmd_wall[0])
            if len(self.cmd_wall) > 1 else None,
            'commands_received': len(self.cmd_wall), 'commands_applied': answered,
            'missed_deadlines': self.counters['missed_deadlines'],
            'late_ticks': self.counters['late_ticks'],
            'tick_lateness_us': stats(late[1:]),        # wake-up for sample k - D_k
            'command_period_jitter_us': stats(jitter),  # |inter-arrival of commands - T|
            'imu_to_command_latency_us': stats(lat),    # stamp (plant time) -> reception
            'max_latency_at_s': self.latency_stamps[int(lat.argmax())] * 1e-9 if lat.size else None,
            'missed_at_s': self.missed_at,               # the first 50, plant time of the sample
        }
        self.get_logger().info('realtime stats ' + json.dumps(self.rt_stats, separators=(',', ':')))


def _lock_memory() -> bool:
    """mlockall(MCL_CURRENT | MCL_FUTURE), as a real-time task does: no page fault (swap, reclaim)
    inside the loop. True if it worked (root or CAP_IPC_LOCK with a large enough RLIMIT_MEMLOCK)."""
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.mlockall(1 | 2) == 0
    except (OSError, AttributeError):
        return False


def run(node: PlantNode, executor) -> int:
    """Drive ``node`` in its configured time mode until done; returns the exit code."""
    node.wait_for_peers(executor)
    node.get_logger().info(f'peers ready; starting {node.cfg["time_mode"]} run '
                           f'(control {node.cfg["control_rate"]:g} Hz, plant {node.params.plant_rate:g} Hz, '
                           f'duration {node.cfg["duration"]:g} s)')
    # Everything allocated so far (rclpy, numpy, the messages: a few 100 k objects) goes to the
    # permanent generation: a full collection would otherwise scan it all inside the loop (tens
    # of ms, a missed real-time deadline); only the loop's few short-lived objects are collected.
    gc.collect()
    gc.freeze()
    if node.cfg['time_mode'] == 'realtime' and not _lock_memory():
        node.get_logger().info('mlockall not permitted: pages may be faulted in during the run')
    if node.cfg['time_mode'] == 'lockstep':
        node.run_lockstep(executor, fast=list(executor.get_nodes()) == [node])
    else:
        node.run_realtime(executor, fast=list(executor.get_nodes()) == [node])
    return node.exit_code


def main(args=None) -> int:
    argv = sys.argv if args is None else args
    try:
        # the params files first: rcl would print a traceback for a bad one
        check_command_line(argv, 'plant')
        rclpy.init(args=args)
    except (ParamsFileError, RuntimeError) as exc:   # RCLError is a RuntimeError
        print(f'plant_node: error: {str(exc).splitlines()[0]}', file=sys.stderr, flush=True)
        return 2
    node = None
    code = 0
    try:
        node = PlantNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        code = run(node, executor)
    except StartupError as exc:
        print(f'plant_node: error: {exc}', file=sys.stderr, flush=True)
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
