"""ROS 2 node of the rig's plant: ``ros2 run quad_ftc_sim plant_node``.

Wires ROS to the pure pieces: :class:`quad_ftc_sim.plant.Plant` (dynamics, rotors, faults, IMU) and
:mod:`quad_ftc_sim.protocol` (command acceptance, the lockstep wait, the real-time latch rule and its
statistics). Parameters: :class:`~quad_ftc_sim.protocol.PlantNodeSettings` and
:class:`~quad_ftc_sim.plant.PlantParams`. The protocols, as a contract for a controller node of your
own, are in docs/interfaces.md; in short:

``lockstep`` (default): the plant owns ``/clock``. Step k: publish ``imu`` stamped t_k (first: it is the
critical path), then ``/clock`` and ``rotors/state`` when due; wait for the ``rotors/thrust_cmd``
whose stamp equals t_k (re-sending the sample after ``lockstep_resend_s``, giving up after
``lockstep_timeout_s``); hold it for one control period.

``realtime``: absolute wall deadlines D_k = t0 + k / control_rate; at D_k the answer to sample k-1 acts
over [t_k, t_k+1) if it arrived by D_k, else the previous command is held (a missed deadline).

Both first wait for the fault schedule (if ``wait_for_fault_schedule``) and for matching. Progress, the
end of the run and its statistics go to the ``status_file`` (JSON, :mod:`quad_ftc_common.status`).
"""
from __future__ import annotations

import sys
import time

import numpy as np
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from quad_ftc_common import conversions as conv
from quad_ftc_common import qos
from quad_ftc_common.node_main import StartupError, freeze_startup_objects, run_node
from quad_ftc_common.params import declare_and_load
from quad_ftc_common.status import StatusFile
from quad_ftc_common.waitset import waiter_for
from quad_ftc_fault.faults import FaultSchedule, FaultScheduleError
from quad_ftc_sim.plant import Plant, PlantParams
from quad_ftc_sim.protocol import (CommandGate, LockstepWait, PlantNodeSettings, RealtimeLatch,
                                   RealtimeStats, finite4)

SERVICE_PERIOD_S = 0.05   # how often the fast loops let the executor service everything else [s wall]


class PlantNode(Node):
    """Plant node; see the module docstring. ``kwargs`` go to :class:`rclpy.node.Node`."""

    def __init__(self, node_name: str = 'plant', **kwargs):
        super().__init__(node_name, **kwargs)
        self.settings, self.params = declare_and_load(self, 'plant', PlantNodeSettings, PlantParams)
        s, p = self.settings, self.params
        self.plant = Plant(p)
        self.control_period = 1.0 / s.control_rate
        try:
            self.plant.substeps_for(self.control_period)
        except ValueError:
            raise StartupError(f'plant: control_rate={s.control_rate} must divide plant_rate={p.plant_rate} '
                               f'(the control period must be whole plant sub-steps)') from None
        self.period_ns = conv.ns_from_sec(self.control_period)
        self.status = StatusFile(s.status_file)
        self.status.write('waiting', mode=s.time_mode)

        self._pub_clock = qos.publisher(self, '/clock')
        self._pub_imu = qos.publisher(self, 'imu')
        self._pub_state = qos.publisher(self, 'rotors/state')
        self._pub_diag = qos.publisher(self, 'diagnostics')
        self._sub_cmd = qos.subscription(self, 'rotors/thrust_cmd', self._on_cmd)
        self._sub_schedule = qos.subscription(self, 'fault/schedule', self._on_schedule)

        gyro_var = (p.gyro_noise_density ** 2) * s.control_rate   # per-sample variance [(rad/s)^2]
        self._imu_msg = conv.make_imu(s.frame_id, [p.attitude_noise_std ** 2] * 3, [gyro_var] * 3)
        cdr = conv.ImuCdr(self._imu_msg)
        self._imu_cdr = cdr if cdr.ok else None
        self._imu = self._imu_msg          # what goes out: the message, or its CDR bytes
        self._state = conv.make_joint_state()
        cdr = conv.JointStateCdr(self._state)
        self._state_cdr = cdr if cdr.ok else None
        self._clock_msg = Clock()

        self.gate = CommandGate(p.thrust_min, p.thrust_max, p.initial_rotor_thrust)
        self._counters = {'imu_resent': 0, 'schedules': 0, 'rejected_schedule': 0}
        self.schedule: FaultSchedule | None = None
        self.done = False
        self.steps = 0
        self.latch: RealtimeLatch | None = None
        self.rt_stats: dict | None = None        # realtime: the summary at the end
        self.wait_s = 0.0                        # lockstep: wall time spent waiting for commands [s]
        self.split_s = [0.0, 0.0, 0.0]           # lockstep: imu measure+publish, /clock+rotors/state, step [s]
        self._next_progress = s.progress_period
        self._wall0 = time.monotonic()

    @property
    def counters(self) -> dict:
        out = {**self.gate.counters, **self._counters}
        if self.latch is not None:
            out['missed_deadlines'] = self.latch.missed
            out['late_ticks'] = self.latch.late_ticks
        return out

    @property
    def latencies(self) -> list:
        """Real time: IMU stamp -> command reception [s], one per accepted command."""
        return self.latch.stats.latencies if self.latch is not None else []

    # ----- callbacks --------------------------------------------------------------------------
    def _on_schedule(self, msg) -> None:
        try:
            schedule = FaultSchedule.from_json(msg.data)
        except FaultScheduleError as exc:
            self._counters['rejected_schedule'] += 1
            self.get_logger().error(f'rejected fault schedule: {exc}')
            return
        self.schedule = schedule
        self.plant.set_fault_schedule(schedule)
        self._counters['schedules'] += 1
        self.get_logger().info(f'fault schedule received: {len(schedule.entries)} entries, '
                               f'transitions at {schedule.transition_times()} s')

    def _on_cmd(self, msg) -> None:
        # the hot path of both modes: plain floats, nothing beyond the checks
        stamp = msg.header.stamp
        try:
            cmd = conv.thrust_list_from_joint_state(msg)
        except ValueError as exc:
            self._warn(self.gate.reject(f'rejected thrust_cmd: {exc}'))
            return
        if not finite4(cmd):
            self._warn(self.gate.reject('rejected thrust_cmd: non-finite thrust'))
            return
        warning = self.gate.offer(stamp.sec * 1_000_000_000 + stamp.nanosec, cmd)
        if warning is not None:
            self._warn(warning)

    def _warn(self, text: str) -> None:
        self.get_logger().warning(text, throttle_duration_sec=1.0)

    # ----- publishing -------------------------------------------------------------------------
    def _publish_imu(self, t_ns: int) -> None:
        # the critical path: the controller answers this while the rest is still going out
        self._fill_imu(t_ns)
        self._pub_imu.publish(self._imu)

    def _fill_imu(self, t_ns: int) -> None:
        sample = self.plant.measure(self.control_period)
        if self._imu_cdr is not None:
            self._imu = self._imu_cdr.pack(t_ns, sample.q_wxyz.tolist(), sample.omega.tolist())
        else:
            conv.fill_imu(self._imu, t_ns, sample.q_wxyz, sample.omega)

    def _publish_aux(self, t_ns: int, k: int) -> None:
        if k % self.settings.clock_every == 0:
            conv.stamp_from_ns(t_ns, self._clock_msg.clock)
            self._pub_clock.publish(self._clock_msg)
        if k % self.settings.state_every == 0:
            plant = self.plant
            if self._state_cdr is not None:
                self._pub_state.publish(self._state_cdr.pack(t_ns, plant.rotor_speed.tolist(),
                                                             plant.rotor_thrust.tolist()))
            else:
                conv.fill_rotor_state(self._state, t_ns, plant.rotor_speed, plant.rotor_thrust)
                self._pub_state.publish(self._state)

    def publish_diagnostics(self, t_ns: int) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        msg = DiagnosticArray()
        conv.stamp_from_ns(t_ns, msg.header.stamp)
        st = DiagnosticStatus(name=f'{self.get_name()}: plant', hardware_id='quad_ftc_rig')
        counters = self.counters
        bad = counters['rejected_cmd'] + counters['future_cmd']
        st.level = DiagnosticStatus.WARN if bad else DiagnosticStatus.OK
        st.message = f'{bad} commands rejected' if bad else 'ok'
        st.values = [KeyValue(key=k, value=str(v)) for k, v in sorted(counters.items())]
        st.values.append(KeyValue(key='steps', value=str(self.steps)))
        msg.status.append(st)
        self._pub_diag.publish(msg)

    def _progress(self, t: float) -> None:
        period = self.settings.progress_period
        if period > 0 and t + 1e-9 >= self._next_progress:
            self.status.write('running', t=t, steps=self.steps, wall_s=time.monotonic() - self._wall0)
            self.get_logger().info(f'progress t={t:.3f} s')
            self.publish_diagnostics(conv.ns_from_sec(t))
            self._next_progress += period

    # ----- start-up ---------------------------------------------------------------------------
    def missing_peers(self) -> list[str]:
        """What the start-up handshake still waits for (empty = ready)."""
        missing = []
        s = self.settings
        if s.wait_for_fault_schedule and self.schedule is None:
            missing.append('the fault schedule on fault/schedule (is the injector running?)')
        n_sub = self._pub_imu.get_subscription_count()
        if n_sub < s.min_imu_subscribers:
            missing.append(f'imu subscribers: {n_sub} of {s.min_imu_subscribers} (controller, recorder?)')
        if self._sub_cmd.get_publisher_count() < 1:
            missing.append('a publisher on rotors/thrust_cmd (is the controller running?)')
        return missing

    def wait_for_peers(self, executor, timeout: float | None = None) -> None:
        """Spin ``executor`` until :meth:`missing_peers` is empty; StartupError after timeout."""
        timeout = self.settings.startup_timeout_s if timeout is None else timeout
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
        """Lockstep steps on ``executor`` until ``duration`` (or ``max_steps``) is reached.

        ``executor`` must contain this node (in-process tests add the peers to it too). With ``fast``
        (the peers run elsewhere, as with ``ros2 run``) the command is awaited through a
        SubscriptionWaiter and the executor services the other entities about every 50 ms.
        Raises StartupError when a command does not arrive within ``lockstep_timeout_s``.
        """
        s = self.settings
        duration = s.duration
        spin_once = executor.spin_once
        waiter = waiter_for(self, self._sub_cmd) if fast else None
        period_ns = self.period_ns
        dt = self.control_period
        gate = self.gate
        wait = LockstepWait(s.lockstep_resend_s, s.lockstep_timeout_s)
        monotonic = time.monotonic
        wall0 = self._wall0 = monotonic()
        next_service = wall0 + SERVICE_PERIOD_S
        steps0 = self.steps
        publish_imu, publish_aux = self._publish_imu, self._publish_aux
        split = self.split_s
        while max_steps is None or self.steps - steps0 < max_steps:
            k = self.steps
            t_ns = k * period_ns
            gate.expect_ns = t_ns
            t_a = monotonic()
            publish_imu(t_ns)
            t_b = monotonic()
            publish_aux(t_ns, k)
            if duration > 0 and t_ns * 1e-9 >= duration - 1e-9:
                self._finish(t_ns, monotonic() - wall0, self.steps - steps0)
                break
            start = wait.begin()
            split[0] += t_b - t_a
            split[1] += start - t_b
            while gate.cmd_ns != t_ns:
                if waiter is not None:
                    waiter.wait_and_take(20_000_000)
                else:
                    spin_once(timeout_sec=0.002)
                if gate.cmd_ns == t_ns:
                    break
                now = monotonic()
                action = wait.poll(now)
                if action == 'timeout':
                    raise StartupError(
                        f'plant: no rotors/thrust_cmd for the IMU sample at t={t_ns * 1e-9:.3f} s within '
                        f'{s.lockstep_timeout_s:.1f} s (controller dead or not answering; thrust_cmd '
                        f'publishers: {self._sub_cmd.get_publisher_count()})')
                if action == 'resend':
                    self._counters['imu_resent'] += 1
                    self._pub_imu.publish(self._imu)
                if waiter is not None and now >= next_service:
                    spin_once(timeout_sec=0)
                    next_service = now + SERVICE_PERIOD_S
            t_d = monotonic()
            self.wait_s += t_d - start
            self.plant.step(gate.cmd, dt)
            split[2] += monotonic() - t_d
            self.steps += 1
            self._progress(self.steps * period_ns * 1e-9)
            if waiter is not None:
                now = monotonic()
                if now >= next_service:
                    spin_once(timeout_sec=0)
                    next_service = now + SERVICE_PERIOD_S
        gate.expect_ns = None

    # ----- realtime ---------------------------------------------------------------------------
    def run_realtime(self, executor, fast: bool = False) -> None:
        """Plant time locked to the wall clock until ``duration`` (forever if 0).

        Sample k+1 depends only on the command latched at D_k, so it is computed right after sample k
        went out and at D_k+1 it is only published (no integration on the latency path). Between
        deadlines the node takes commands (a SubscriptionWaiter with ``fast``, else the executor).
        """
        waiter = waiter_for(self, self._sub_cmd) if fast else None
        T = self.control_period
        period_ns = self.period_ns
        substeps = self.plant.substeps_for(T)
        duration = self.settings.duration
        last_k = int(round(duration / T)) if duration > 0 else None
        monotonic = time.monotonic
        gate = self.gate
        gate.expect_ns = None
        stats = RealtimeStats()
        latch = self.latch = RealtimeLatch(T, period_ns, gate.cmd, stats)
        gate.on_accept_realtime = stats.command
        publish = self._pub_imu.publish
        self._fill_imu(0)
        t0 = self._wall0 = monotonic()
        latch.start(t0)
        gate.last_sample_ns = 0
        publish(self._imu)
        self._publish_aux(0, 0)
        self.plant.step(latch.applied, T)
        self._fill_imu(period_ns)
        next_service = t0 + SERVICE_PERIOD_S
        while True:
            deadline = latch.next_deadline()
            while True:                      # take commands until the next deadline
                remaining = deadline - monotonic()
                if remaining <= 0.0:
                    break
                if waiter is not None:
                    waiter.wait_and_take(int(remaining * 1e9))
                else:
                    executor.spin_once(timeout_sec=remaining)
            woke = monotonic()
            for k in latch.due(woke):
                applied = latch.latch(k, gate, woke)    # D_k: the command for [t_k, t_k+1)
                t_ns = k * period_ns
                self.steps = k
                gate.last_sample_ns = t_ns
                publish(self._imu)           # sample k, prepared at D_k-1
                self._publish_aux(t_ns, k)
                self._progress(k * T)
                if last_k is not None and k >= last_k:
                    self.rt_stats = stats.summary(T, k, substeps, latch.answered, latch.missed, latch.late_ticks)
                    self._finish(t_ns, monotonic() - t0, k)
                    return
                self.plant.step(applied, T)  # [t_k, t_k+1) with the command just latched
                self._fill_imu(t_ns + period_ns)
            now = monotonic()
            if now >= next_service:
                executor.spin_once(timeout_sec=0)
                next_service = now + SERVICE_PERIOD_S

    # ----- end of run -------------------------------------------------------------------------
    def _finish(self, t_ns: int, wall: float, steps: int) -> None:
        """Every sample reaches every reader (the recorder may lag) before the status says done: the
        launcher then stops the run, and what this process has not delivered would die with it."""
        from rclpy.duration import Duration
        self.publish_diagnostics(t_ns)
        acked = {}
        for pub in (self._pub_imu, self._pub_state, self._pub_clock):
            t_wait = time.monotonic()
            if not pub.wait_for_all_acked(Duration(seconds=5.0)):
                self.get_logger().warning(f'{pub.topic_name}: not every reader acknowledged the last samples '
                                          f'within 5 s')
            acked[pub.topic_name] = round(time.monotonic() - t_wait, 3)
        q = self.plant.q_wxyz.tolist()
        result = {'t': t_ns * 1e-9, 'steps': steps, 'wall_s': wall,
                  'steps_per_s': steps / wall if wall > 0 else None,
                  'rtf': steps * self.control_period / wall if wall > 0 else None,
                  'q_wxyz': q, 'omega': self.plant.omega.tolist(), 'counters': self.counters,
                  'acknowledged_s': acked}
        if self.settings.time_mode == 'lockstep' and steps > 0:
            result['lockstep_us_per_step'] = {
                'waiting': 1e6 * self.wait_s / steps, 'in_plant': 1e6 * (wall - self.wait_s) / steps,
                'imu': 1e6 * self.split_s[0] / steps, 'clock_and_state': 1e6 * self.split_s[1] / steps,
                'integration': 1e6 * self.split_s[2] / steps}
        if self.rt_stats is not None:
            result['realtime'] = st = self.rt_stats
            lat = st['imu_to_command_latency_us'] or {'p50': float('nan'), 'p99': float('nan')}
            self.get_logger().info(f"realtime: {st['missed_deadlines']} of {st['steps']} deadlines missed, "
                                   f"{st['late_ticks']} late wake-ups, IMU-to-command latency p50 "
                                   f"{lat['p50']:.0f} us, p99 {lat['p99']:.0f} us")
        elif 'lockstep_us_per_step' in result:
            us = result['lockstep_us_per_step']
            self.get_logger().info(f"lockstep: {us['waiting']:.0f} us per step waiting for the command, "
                                   f"{us['in_plant']:.0f} us in the plant node")
        self.status.write('done', **result)
        self.get_logger().info(
            f'done t={t_ns * 1e-9:.3f} s steps={steps} wall={wall:.2f} s rtf={result["rtf"] or float("nan"):.2f} '
            f'q_wxyz=[{", ".join(f"{x:.9f}" for x in q)}]')
        self.done = True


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
    s = node.settings
    try:
        node.wait_for_peers(executor)
        node.get_logger().info(f'peers ready; starting {s.time_mode} run (control {s.control_rate:g} Hz, '
                               f'plant {node.params.plant_rate:g} Hz, duration {s.duration:g} s)')
        node.status.write('running', t=0.0, steps=0, wall_s=0.0)
        freeze_startup_objects()
        if s.time_mode == 'realtime' and not _lock_memory():
            node.get_logger().info('mlockall not permitted: pages may be faulted in during the run')
        fast = list(executor.get_nodes()) == [node]
        if s.time_mode == 'lockstep':
            node.run_lockstep(executor, fast=fast)
        else:
            node.run_realtime(executor, fast=fast)
    except StartupError as exc:
        node.status.write('failed', error=str(exc), t=node.steps * node.control_period)
        raise
    return 0


def main(args=None) -> int:
    return run_node('plant_node', 'plant', PlantNode, run, args)


if __name__ == '__main__':
    sys.exit(main())
