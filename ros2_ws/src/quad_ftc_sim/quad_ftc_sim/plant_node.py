"""ROS 2 node of the rig's plant: ``ros2 run quad_ftc_sim plant_node``.

Wires ROS to the pure pieces: :class:`quad_ftc_sim.plant.Plant` (dynamics, rotors, faults, IMU)
and :mod:`quad_ftc_sim.protocol` (command acceptance and the lockstep and real-time loops, driven
through this node's :class:`NodeTransport`). Parameters:
:class:`~quad_ftc_sim.protocol.PlantNodeSettings` and :class:`~quad_ftc_sim.plant.PlantParams`.
The protocols, as a contract for a controller node of your own, are in docs/interfaces.md. Both
modes first wait for the fault schedule (if ``wait_for_fault_schedule``) and for matching;
progress, the end of the run and its statistics go to the ``status_file``
(:mod:`quad_ftc_common.status`). Ctrl-C or SIGTERM ends it quietly with exit code 0, in every
phase (:mod:`quad_ftc_common.node_main`).
"""

from __future__ import annotations

import sys
import time

from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from quad_ftc_common import conversions as conv
from quad_ftc_common import qos
from quad_ftc_common.node_main import (
    StartupError,
    freeze_startup_objects,
    lock_memory,
    lower_dds_event_threads,
    run_node,
    spin_until_ready,
)
from quad_ftc_common.params import declare_and_load
from quad_ftc_common.status import StatusFile
from quad_ftc_common.topics import WORLD_FRAME
from quad_ftc_common.waitset import waiter_for
from quad_ftc_fault.faults import FaultSchedule, FaultScheduleError
from quad_ftc_sim.plant import Plant, PlantParams
from quad_ftc_sim.protocol import (
    CommandGate,
    LockstepLoop,
    LockstepTransport,
    PlantNodeSettings,
    RealtimeLoop,
    RealtimeTransport,
    finite4,
    missing_peers,
)

# how often the fast loops let the executor service everything else [s wall]
SERVICE_PERIOD_S = 0.05


class PlantNode(Node):
    """Plant node; see the module docstring. ``kwargs`` go to :class:`rclpy.node.Node`."""

    def __init__(self, node_name: str = 'plant', **kwargs):
        super().__init__(node_name, **kwargs)
        self.settings, self.params = declare_and_load(
            self, 'plant', PlantNodeSettings, PlantParams
        )
        s, p = self.settings, self.params
        self.plant = Plant(p)
        self.control_period = 1.0 / s.control_rate
        try:
            self.plant.substeps_for(self.control_period)
        except ValueError:
            raise StartupError(
                f'plant: control_rate={s.control_rate} must divide '
                f'plant_rate={p.plant_rate} (the control period must be whole '
                f'plant sub-steps)'
            ) from None
        self.period_ns = conv.ns_from_sec(self.control_period)
        self.status = StatusFile(s.status_file)
        self.status.write('waiting', mode=s.time_mode)

        self._pub_clock = qos.publisher(self, '/clock')
        self._pub_imu = qos.publisher(self, 'imu', s.control_qos)
        self._pub_state = qos.publisher(self, 'rotors/state')
        self._pub_truth = qos.publisher(self, 'ground_truth/odometry')
        self._pub_diag = qos.publisher(self, 'diagnostics')
        self._sub_cmd = qos.subscription(
            self, 'rotors/thrust_cmd', self._on_cmd_cdr, raw=True, control_qos=s.control_qos
        )
        self._sub_schedule = qos.subscription(self, 'fault/schedule', self._on_schedule)

        gyro_var = (p.gyro_noise_density**2) * s.control_rate  # per-sample variance [(rad/s)^2]
        # what goes out per step is packed as CDR bytes (the messages if a layout check fails)
        self._imu_cdr = conv.imu_cdr(
            conv.make_imu(s.frame_id, [p.attitude_noise_std**2] * 3, [gyro_var] * 3)
        )
        self._imu = None  # the prepared sample
        self._state_cdr = conv.joint_state_cdr(conv.make_joint_state())
        self._truth_cdr = conv.odometry_cdr(conv.make_odometry(WORLD_FRAME, s.frame_id))
        self._clock_msg = Clock()

        self.gate = CommandGate(p.thrust_min, p.thrust_max, p.initial_rotor_thrust)
        self._counters = {'schedules': 0, 'rejected_schedule': 0}
        self.schedule: FaultSchedule | None = None
        self.done = False
        self.lockstep = LockstepLoop(
            self.plant,
            self.gate,
            s,
            self.control_period,
            self.period_ns,
            service_period=SERVICE_PERIOD_S,
        )
        self.realtime: RealtimeLoop | None = None
        self.rt_stats: dict | None = None  # realtime: the summary at the end
        self._next_progress = s.progress_period
        self._report_rest: list = []  # real time: the pieces of a progress report still to do
        self._wall0 = time.monotonic()

    @property
    def steps(self) -> int:
        """Control steps done (the sample at t = steps / control_rate is the latest)."""
        return self.realtime.steps if self.realtime is not None else self.lockstep.steps

    @property
    def counters(self) -> dict:
        out = {**self.gate.counters, **self._counters, 'imu_resent': self.lockstep.resent}
        if self.realtime is not None:
            out['missed_deadlines'] = self.realtime.latch.missed
            out['late_ticks'] = self.realtime.latch.late_ticks
        return out

    @property
    def latencies(self) -> list:
        """Real time: IMU stamp -> command reception [s], one per accepted command."""
        return self.realtime.stats.latencies if self.realtime is not None else []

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
        self.get_logger().info(
            f'fault schedule received: {len(schedule.entries)} entries, '
            f'transitions at {schedule.transition_times()} s'
        )

    def _on_cmd_cdr(self, data: bytes) -> None:
        # the hot path of both modes (a raw subscription): plain floats, nothing beyond the checks
        self._offer(*conv.command_from_cdr(data))

    def _offer(self, ns: int, names, effort) -> None:
        try:
            cmd = conv.thrust_list(names, effort)
        except ValueError as exc:
            self._warn(self.gate.reject(f'rejected thrust_cmd: {exc}'))
            return
        if not finite4(cmd):
            self._warn(self.gate.reject('rejected thrust_cmd: non-finite thrust'))
            return
        warning = self.gate.offer(ns, cmd)
        if warning is not None:
            self._warn(warning)

    def _warn(self, text: str) -> None:
        self.get_logger().warning(text, throttle_duration_sec=1.0)

    # ----- reporting (the per-step messages: NodeTransport) -----------------------------------
    def publish_diagnostics(self, t_ns: int) -> None:
        counters = self.counters
        bad = counters['rejected_cmd'] + counters['future_cmd']
        status = conv.diagnostic_status(
            f'{self.get_name()}: plant',
            'warn' if bad else 'ok',
            f'{bad} commands rejected' if bad else 'ok',
            [*sorted(counters.items()), ('steps', self.steps)],
        )
        self._pub_diag.publish(conv.diagnostic_array(conv.stamp_from_ns(t_ns), [status]))

    def _progress(self, t: float) -> None:
        """The progress report when due: the status file, a log line, diagnostics. In real time
        one piece per call (per control period): together they took more than a 1 kHz period
        and made the plant miss the next two deadlines once a second; each alone fits."""
        if self._report_rest:
            self._report_rest.pop(0)()
            return
        period = self.settings.progress_period
        if period > 0 and t + 1e-9 >= self._next_progress:
            self.status.write(
                'running', t=t, steps=self.steps, wall_s=time.monotonic() - self._wall0
            )
            t_ns = conv.ns_from_sec(t)
            rest = [
                lambda: self.get_logger().info(f'progress t={t:.3f} s'),
                lambda: self.publish_diagnostics(t_ns),
            ]
            if self.realtime is None:  # lockstep: no deadline to keep, all at once
                for piece in rest:
                    piece()
            else:
                self._report_rest = rest
            self._next_progress += period

    # ----- start-up ---------------------------------------------------------------------------
    def missing_peers(self) -> list[str]:
        """What the start-up handshake still waits for (empty = ready)."""
        return missing_peers(
            self.settings,
            self.schedule is not None,
            self._pub_imu.get_subscription_count(),
            self._sub_cmd.get_publisher_count(),
        )

    def wait_for_peers(self, executor, timeout: float | None = None) -> None:
        """Spin ``executor`` until :meth:`missing_peers` is empty; StartupError after timeout."""
        timeout = self.settings.startup_timeout_s if timeout is None else timeout
        spin_until_ready(executor, self.missing_peers, timeout, 'plant')

    # ----- the two loops (quad_ftc_sim.protocol) on this node's transport ------------------------
    def run_lockstep(self, executor, max_steps: int | None = None, fast: bool = False) -> None:
        """Lockstep steps until ``duration`` (or ``max_steps`` more). ``executor`` holds this node
        (and, in in-process tests, the peers); ``fast``: the peers run elsewhere (see
        NodeTransport)."""
        if self.lockstep.steps == 0:
            self._wall0 = time.monotonic()
        final_ns = self.lockstep.run(NodeTransport(self, executor, fast), max_steps)
        if final_ns is not None:
            self._finish(final_ns, time.monotonic() - self._wall0, self.steps)

    def run_realtime(self, executor, fast: bool = False) -> None:
        """Plant time locked to the wall clock until ``duration`` (forever if 0)."""
        loop = self.realtime = RealtimeLoop(
            self.plant,
            self.gate,
            self.settings,
            self.control_period,
            self.period_ns,
            service_period=SERVICE_PERIOD_S,
        )
        self._wall0 = time.monotonic()
        final_ns = loop.run(NodeTransport(self, executor, fast))
        self.rt_stats = loop.summary(self.plant.substeps_for(self.control_period))
        self._finish(final_ns, time.monotonic() - loop.t0, loop.steps)

    # ----- end of run -------------------------------------------------------------------------
    def _finish(self, t_ns: int, wall: float, steps: int) -> None:
        """Every sample reaches every reader (the recorder may lag) before the status says done:
        the launcher then stops the run, and what this process has not delivered would die with
        it."""
        from rclpy.duration import Duration

        self.publish_diagnostics(t_ns)
        acked = {}
        for pub in (self._pub_imu, self._pub_state, self._pub_truth, self._pub_clock):
            t_wait = time.monotonic()
            if not pub.wait_for_all_acked(Duration(seconds=5.0)):
                self.get_logger().warning(
                    f'{pub.topic_name}: not every reader acknowledged within 5 s'
                )
            acked[pub.topic_name] = round(time.monotonic() - t_wait, 3)
        q = self.plant.q_wxyz.tolist()
        result = {
            't': t_ns * 1e-9,
            'steps': steps,
            'wall_s': wall,
            'steps_per_s': steps / wall if wall > 0 else None,
            'rtf': steps * self.control_period / wall if wall > 0 else None,
            'q_wxyz': q,
            'omega': self.plant.omega.tolist(),
            'counters': self.counters,
            'acknowledged_s': acked,
        }
        if self.rt_stats is not None:
            result['realtime'] = self.rt_stats
        elif steps > 0:
            result['lockstep_us_per_step'] = self.lockstep.us_per_step(wall, steps)
        self.status.write('done', **result)
        q_text = ', '.join(f'{x:.9f}' for x in q)
        self.get_logger().info(
            f'done t={result["t"]:.3f} s steps={steps} wall={wall:.2f} s rtf='
            f'{result["rtf"] or float("nan"):.2f} q_wxyz=[{q_text}]'
        )
        self.done = True


class NodeTransport(LockstepTransport, RealtimeTransport):
    """The plant node as the loops of quad_ftc_sim.protocol see it (both transport protocols).
    ``fast``: commands are taken through a SubscriptionWaiter and the executor is spun for the rest
    only when serviced; otherwise (in-process tests, the peers in the same executor) the executor
    is spun for everything."""

    def __init__(self, node: PlantNode, executor, fast: bool):
        self.node, self.plant, self.executor = node, node.plant, executor
        self.waiter = waiter_for(node, node._sub_cmd) if fast else None
        self.publish_now = node._pub_imu.publish
        self.progress = node._progress
        self.clock_every, self.state_every = node.settings.clock_every, node.settings.state_every
        self.state_heard = qos.ListenerCheck([node._pub_state, node._pub_truth])

    def prepare_imu(self, t_ns: int) -> None:
        """Measure sample ``t_ns`` into the node's message (CDR bytes on the fast path)."""
        node = self.node
        sample = self.plant.measure(node.control_period)
        node._imu = node._imu_cdr.pack(t_ns, sample.q_wxyz.tolist(), sample.omega.tolist())

    def publish_imu(self, t_ns: int | None = None) -> None:
        """With a stamp: measure and publish sample ``t_ns``; without: publish the prepared one."""
        if t_ns is not None:
            self.prepare_imu(t_ns)
        self.publish_now(self.node._imu)

    resend = publish_imu

    def publish_aux(self, t_ns: int, k: int) -> None:
        node, plant = self.node, self.plant
        if k % self.clock_every == 0:
            conv.stamp_from_ns(t_ns, node._clock_msg.clock)
            node._pub_clock.publish(node._clock_msg)
        # rotors/state and the ground truth at t_k
        if k % self.state_every == 0 and self.state_heard():
            node._pub_state.publish(
                node._state_cdr.pack(t_ns, plant.rotor_speed.tolist(), plant.rotor_thrust.tolist())
            )
            y = plant.true_state
            node._pub_truth.publish(node._truth_cdr.pack(t_ns, y[0:4], y[4:7]))

    def wait_command(self) -> None:
        if self.waiter is not None:
            self.waiter.wait_and_take(20_000_000)
        else:
            self.executor.spin_once(timeout_sec=0.002)

    def wait(self, seconds: float) -> None:
        if self.waiter is not None:
            self.waiter.wait_and_take(int(seconds * 1e9))
        else:
            self.executor.spin_once(timeout_sec=seconds)

    def service(self) -> None:
        if self.waiter is not None:
            self.executor.spin_once(timeout_sec=0)

    def missing_peer(self) -> str:
        return f'thrust_cmd publishers: {self.node._sub_cmd.get_publisher_count()}'


def run(node: PlantNode, executor) -> int:
    """Drive ``node`` in its configured time mode until done; returns the exit code."""
    s = node.settings
    try:
        node.wait_for_peers(executor)
        node.get_logger().info(
            f'peers ready; starting {s.time_mode} run (control '
            f'{s.control_rate:g} Hz, plant {node.params.plant_rate:g} Hz, '
            f'duration {s.duration:g} s)'
        )
        node.status.write('running', t=0.0, steps=0, wall_s=0.0)
        freeze_startup_objects()
        if s.time_mode == 'realtime' and not lock_memory():
            node.get_logger().info(
                'mlockall not permitted: pages may be faulted in during the run'
            )
        fast = list(executor.get_nodes()) == [node]
        if s.time_mode == 'lockstep':
            lower_dds_event_threads()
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
