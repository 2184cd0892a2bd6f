"""The plant's side of the lockstep and real-time protocols (pure: no rclpy, an injected clock).

The plant node wires ROS to these pieces; docs/interfaces.md states the protocols as a contract for
someone who brings their own controller node.

* :class:`PlantNodeSettings`: the node-level parameters (the physics is
  :class:`quad_ftc_sim.plant.PlantParams`).
* :class:`CommandGate`: which ``rotors/thrust_cmd`` is accepted. Lockstep: only the answer to the
  pending sample (its stamp equals the sample's); real time: the newest answer to a sample already
  published. It counts what it refuses and what the rotor driver will clamp.
* :class:`LockstepWait`: re-send and time-out of one unanswered sample.
* :class:`RealtimeLatch`: the deadline rule of the real-time mode. At D_k = t0 + k T the command
  answering sample k-1 acts over [t_k, t_k+1) if it was received by D_k; otherwise the previous
  command is held and a missed deadline is counted (a late answer is never applied).
* :class:`RealtimeStats`: rates, lateness, jitter and latency of a real-time run.
* :class:`LockstepLoop` and :class:`RealtimeLoop`: the two stepping loops, driven through a
  transport the node provides (:class:`LockstepTransport`, :class:`RealtimeTransport`: publish,
  wait for commands, service the executor), so they run here without ROS too.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
import math
import time
from typing import Protocol

import numpy as np

from quad_ftc_common.lockstep import TIME_MODES
from quad_ftc_common.node_main import StartupError
from quad_ftc_common.params import ParamsBase, require, require_control_qos

COMMAND_GAP_S = 0.020  # real time: a longer inter-arrival of commands is reported as a gap [s]


@dataclass(frozen=True)
class PlantNodeSettings(ParamsBase):
    """Node-level parameters of the plant node (besides PlantParams)."""

    WHAT = 'plant'

    time_mode: str = 'lockstep'  # 'lockstep' (plant owns /clock, waits for each answer)
    #                                      | 'realtime'
    control_rate: float = 500.0  # IMU / control rate [Hz]; must divide plant_rate
    duration: float = 0.0  # sim time to run [s]; 0 = forever
    wait_for_fault_schedule: bool = True  # hold the first step until fault/schedule arrived
    min_imu_subscribers: int = 1  # matching before the first step (2 with a recorder)
    lockstep_resend_s: float = 0.5  # re-publish an unanswered IMU sample after this wall
    #                                      time [s]; a sample or command lost on a link costs
    #                                      about this much wall time
    lockstep_timeout_s: float = 10.0  # give up waiting for a command after this wall time [s]
    startup_timeout_s: float = 60.0  # give up waiting for schedule / matching [s]
    frame_id: str = 'base_link'  # Imu header.frame_id (body frame, FLU)
    progress_period: float = 1.0  # status and log every this many sim seconds (0 = never)
    clock_every: int = 1  # publish /clock every n-th control step (1 = every step)
    state_every: int = 1  # publish rotors/state and ground_truth/odometry every
    #                                      n-th step
    status_file: str = ''  # JSON run status for launchers and tests ('' = none)
    control_qos: str = 'reliable'  # reliability of imu and rotors/thrust_cmd: 'reliable' (the
    #                                      table's) | 'best_effort' (every endpoint of the run's)

    def validate(self) -> None:
        w = 'plant'
        require_control_qos(w, self.control_qos)
        require(
            self.time_mode in TIME_MODES,
            w,
            'time_mode',
            self.time_mode,
            "'lockstep' or 'realtime'",
        )
        for name in (
            'control_rate',
            'lockstep_resend_s',
            'lockstep_timeout_s',
            'startup_timeout_s',
        ):
            require(getattr(self, name) > 0, w, name, getattr(self, name), 'a number > 0')
        for name in ('duration', 'progress_period'):
            require(
                getattr(self, name) >= 0, w, name, getattr(self, name), 'a number >= 0 (0 = off)'
            )
        require(
            self.min_imu_subscribers >= 0,
            w,
            'min_imu_subscribers',
            self.min_imu_subscribers,
            'an integer >= 0',
        )
        for name in ('clock_every', 'state_every'):
            require(
                getattr(self, name) >= 1,
                w,
                name,
                getattr(self, name),
                'an integer >= 1 (1 = every control step)',
            )
        require(bool(self.frame_id), w, 'frame_id', self.frame_id, 'a non-empty string')


def missing_peers(
    settings: PlantNodeSettings, have_schedule: bool, imu_subscribers: int, cmd_publishers: int
) -> list[str]:
    """What the start-up handshake still waits for (empty = ready to step)."""
    missing = []
    if settings.wait_for_fault_schedule and not have_schedule:
        missing.append('the fault schedule on fault/schedule (is the injector running?)')
    if imu_subscribers < settings.min_imu_subscribers:
        missing.append(
            f'imu subscribers: {imu_subscribers} of {settings.min_imu_subscribers} '
            f'(controller, recorder?)'
        )
    if cmd_publishers < 1:
        missing.append('a publisher on rotors/thrust_cmd (is the controller running?)')
    return missing


class CommandGate:
    """Acceptance of thrust commands (see the module docstring); the accepted one is ``cmd``.

    ``offer`` takes a command already converted and checked finite; it returns a warning for the
    log, or None. ``expect_ns`` (lockstep) is the stamp of the pending sample, None in real time,
    where ``last_sample_ns`` is the stamp of the newest published sample.
    """

    COUNTERS = ('rejected_cmd', 'stale_cmd', 'future_cmd', 'clamped_cmd')

    def __init__(
        self,
        thrust_min: float,
        thrust_max: float,
        initial_thrust: float,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.lo, self.hi = float(thrust_min), float(thrust_max)
        self.cmd = [float(initial_thrust)] * 4  # last accepted command [N]
        self.cmd_ns = -1  # its stamp
        self.expect_ns: int | None = None
        self.last_sample_ns = -1
        self.counters = dict.fromkeys(self.COUNTERS, 0)
        self.clock = clock
        # real time: told (stamp, receive time) of each accepted command
        self.on_accept_realtime: Callable[[int, float], None] | None = None

    def reject(self, text: str) -> str:
        """A command that could not be read (malformed or non-finite)."""
        self.counters['rejected_cmd'] += 1
        return text

    def offer(self, ns: int, cmd: list) -> str | None:
        lo, hi = self.lo, self.hi
        warning = None
        if not (
            lo <= cmd[0] <= hi and lo <= cmd[1] <= hi and lo <= cmd[2] <= hi and lo <= cmd[3] <= hi
        ):
            # accepted, but the rotor driver (the plant core) clamps it to [thrust_min, thrust_max]
            self.counters['clamped_cmd'] += 1
            warning = f'thrust_cmd outside [{lo}, {hi}] N: clamped per rotor'
        expect = self.expect_ns
        if expect is not None:  # lockstep: only the answer to the pending sample
            if ns == expect:
                self.cmd = cmd
                self.cmd_ns = ns
            elif ns < expect:
                self.counters['stale_cmd'] += 1  # e.g. the second answer to a re-sent sample
            else:
                self.counters['future_cmd'] += 1
                return (
                    f'rejected thrust_cmd stamped {ns} ns, ahead of the pending sample {expect} ns'
                )
        elif ns > self.last_sample_ns:  # realtime: no sample with that stamp went out
            self.counters['future_cmd'] += 1
            return (
                f'rejected thrust_cmd stamped {ns} ns, ahead of the last sample '
                f'{self.last_sample_ns} ns'
            )
        elif ns > self.cmd_ns:  # realtime: the newest answer (latched at D_k)
            self.cmd = cmd
            self.cmd_ns = ns
            if self.on_accept_realtime is not None:
                self.on_accept_realtime(ns, self.clock())
        else:
            self.counters['stale_cmd'] += 1  # repeated or older answer
        return warning

    def answered(self, sample_ns: int) -> bool:
        """Whether the accepted command answers the sample stamped ``sample_ns``."""
        return self.cmd_ns == sample_ns


class LockstepWait:
    """One sample awaiting its answer: when to re-send it, when to give up (wall clock)."""

    def __init__(
        self, resend_s: float, timeout_s: float, clock: Callable[[], float] = time.monotonic
    ):
        self.resend_s, self.timeout_s, self.clock = resend_s, timeout_s, clock
        self.start = self.next_resend = 0.0

    def begin(self) -> float:
        self.start = self.clock()
        self.next_resend = self.start + self.resend_s
        return self.start

    def poll(self, now: float) -> str:
        """``'resend'`` (publish the sample again), ``'timeout'`` (give up) or ``'wait'``."""
        if now < self.next_resend:
            return 'wait'
        if now - self.start >= self.timeout_s:
            return 'timeout'
        self.next_resend = now + self.resend_s
        return 'resend'


class RealtimeStats:
    """What a real-time run measures, and its summary (``summary``)."""

    def __init__(self, max_missed_recorded: int = 50):
        self.latencies: list[float] = []  # IMU stamp -> command reception [s]
        self.cmd_wall: list[float] = []  # wall time of each accepted command [s]
        self.latency_stamps: list[int] = []  # stamp [ns] of the sample each latency is for
        self.missed_at: list[float] = []  # plant times [s] of the first missed deadlines
        self.missed_steps: list[int] = []  # every missed deadline k (a replay needs all)
        # [k, j]: at missed deadline k the late answer to sample j took over (a replay needs all)
        self.late_latches: list[list[int]] = []
        self.tick_late: list[float] = []  # publish time of sample k - D_k [s]
        self.max_missed_recorded = max_missed_recorded
        self.t0: float | None = None

    def command(self, ns: int, received: float) -> None:
        """A command for the sample stamped ``ns`` received at wall time ``received``."""
        self.cmd_wall.append(received)
        self.latencies.append(received - self.t0 - ns * 1e-9)
        self.latency_stamps.append(ns)

    def missed(self, k: int, t: float) -> None:
        self.missed_steps.append(k)
        # where they were: one burst or spread out
        if len(self.missed_at) < self.max_missed_recorded:
            self.missed_at.append(round(t, 3))

    def late_latch(self, k: int, answered_k: int) -> None:
        self.late_latches.append([k, answered_k])

    def summary(
        self, period: float, k: int, substeps: int, answered: int, missed: int, late: int
    ) -> dict:
        """Statistics of a run that published samples 0..k (``substeps`` plant steps per
        period)."""
        wall = k * period + self.tick_late[-1]  # t0 -> the wake-up for the last sample [s]
        late_us = np.asarray(self.tick_late) * 1e6
        lat = np.asarray(self.latencies) * 1e6
        arr = np.diff(np.asarray(self.cmd_wall)) * 1e6 if len(self.cmd_wall) > 1 else np.zeros(0)
        jitter = np.abs(arr - period * 1e6)

        def stats(x):
            if x.size == 0:
                return None
            return {
                'p50': float(np.percentile(x, 50)),
                'p99': float(np.percentile(x, 99)),
                'max': float(x.max()),
                'n': int(x.size),
            }

        return {
            'wall_s': wall,
            'samples': k + 1,
            'steps': k,
            # the run's start on the injected clock (the node's: CLOCK_MONOTONIC); the times
            # below are relative to it
            't0_monotonic_s': self.t0,
            'plant_rate_hz': k * substeps / wall if wall else None,
            'imu_rate_hz': k / wall if wall else None,
            'control_rate_hz': (len(self.cmd_wall) - 1) / (self.cmd_wall[-1] - self.cmd_wall[0])
            if len(self.cmd_wall) > 1
            else None,
            'commands_received': len(self.cmd_wall),
            'commands_applied': answered,
            'missed_deadlines': missed,
            'late_ticks': late,
            'tick_lateness_us': stats(late_us[1:]),  # wake-up for sample k - D_k
            'command_period_jitter_us': stats(jitter),  # |inter-arrival of commands - T|
            'imu_to_command_latency_us': stats(lat),  # stamp (plant time) -> reception
            'max_latency_at_s': (
                self.latency_stamps[int(lat.argmax())] * 1e-9 if lat.size else None
            ),
            'missed_at_s': self.missed_at,  # the first ones, plant time of the sample
            'command_gaps': self.gaps(COMMAND_GAP_S),
            # all of them (quad_ftc_sim.closed_loop replays them)
            'missed_steps': self.missed_steps,
            'late_answers_applied': len(self.late_latches),
            'late_latches': self.late_latches,
        }

    def gaps(self, threshold_s: float, shown: int = 20) -> dict:
        """Inter-arrivals of commands longer than ``threshold_s``: how many, the longest [ms] and
        the first ``shown`` as [plant time of the command before the gap [s], gap [ms]]."""
        wall = np.asarray(self.cmd_wall)
        d = np.diff(wall)
        at = np.flatnonzero(d > threshold_s)
        return {
            'threshold_ms': threshold_s * 1e3,
            'count': int(at.size),
            'max_ms': float(d.max() * 1e3) if d.size else None,
            'first': [
                [round(float(wall[i] - self.t0), 3), round(float(d[i] * 1e3), 1)]
                for i in at[:shown]
            ],
        }


class RealtimeLatch:
    """The deadline rule of the real-time mode on absolute deadlines D_k = t0 + k T.

    ``due(now)`` gives the deadlines passed; for each, ``latch(k, gate)`` returns the command
    acting over [t_k, t_k+1): the newest command the gate received by D_k (by the stamp of the
    sample it answers). It is in time if it answers sample k-1; otherwise the deadline is missed,
    and the newest command still acts if it is newer than the one acting so far (a late answer,
    recorded with the sample it answers: across a link whose round trip exceeds a period no answer
    is ever in time, and the late ones are all there is), else the command acting so far is held.
    A wake-up more than a period late handles every overdue deadline at once.
    """

    def __init__(self, period_s: float, period_ns: int, initial_cmd: list, stats: RealtimeStats):
        self.period_s, self.period_ns = period_s, period_ns
        self.applied = list(initial_cmd)  # command acting over the current period
        self.applied_ns = -1  # the stamp of the sample it answers (-1: the initial command)
        self.t0 = 0.0
        self.k = 0
        self.answered = 0
        self.missed = 0
        self.late_ticks = 0
        self.stats = stats

    def start(self, t0: float) -> None:
        self.t0 = t0
        self.stats.t0 = t0
        self.stats.tick_late.append(0.0)

    def next_deadline(self) -> float:
        return self.t0 + (self.k + 1) * self.period_s

    def due(self, woke: float) -> range:
        """Sample numbers whose deadline passed by ``woke``, not handled yet."""
        due = int((woke - self.t0) / self.period_s)
        if due - self.k > 1:
            self.late_ticks += 1
        return range(self.k + 1, due + 1)

    def latch(self, k: int, gate: CommandGate, woke: float) -> list:
        """D_k: the command for [t_k, t_k+1) (see the class docstring)."""
        self.k = k
        if gate.answered((k - 1) * self.period_ns):
            self.applied, self.applied_ns = gate.cmd, gate.cmd_ns  # the answer to k-1, in time
            self.answered += 1
        else:
            self.missed += 1
            self.stats.missed(k, k * self.period_s)
            if gate.cmd_ns > self.applied_ns:  # a late answer, newer than the acting command
                self.applied, self.applied_ns = gate.cmd, gate.cmd_ns
                self.stats.late_latch(k, gate.cmd_ns // self.period_ns)
        self.stats.tick_late.append(woke - (self.t0 + k * self.period_s))
        return self.applied


def finite4(cmd: list) -> bool:
    """All four thrusts finite."""
    isfinite = math.isfinite
    return isfinite(cmd[0]) and isfinite(cmd[1]) and isfinite(cmd[2]) and isfinite(cmd[3])


class Transport(Protocol):
    """What both stepping loops need of the node: its per-step messages and its executor."""

    def publish_aux(self, t_ns: int, k: int) -> None:
        """/clock, rotors/state and the ground truth of step ``k`` (stamp ``t_ns``) when due."""

    def service(self) -> None:
        """Let the executor run everything else once (timers, services, other subscriptions)."""

    def progress(self, t: float) -> None:
        """Report plant time ``t`` [s] (status file, log line, diagnostics) when it is due."""


class LockstepTransport(Transport, Protocol):
    """The node as :class:`LockstepLoop` sees it."""

    def publish_imu(self, t_ns: int) -> None:
        """Measure sample ``t_ns`` and publish it."""

    def resend(self) -> None:
        """Publish the pending sample again."""

    def wait_command(self) -> None:
        """Wait a little for commands; each one reaches the loop's CommandGate."""

    def missing_peer(self) -> str:
        """What the time-out error names as missing (e.g. the command publishers)."""


class RealtimeTransport(Transport, Protocol):
    """The node as :class:`RealtimeLoop` sees it."""

    def prepare_imu(self, t_ns: int) -> None:
        """Measure sample ``t_ns`` and pack it, ready to publish."""

    def publish_imu(self) -> None:
        """Publish the prepared sample."""

    def wait(self, seconds: float) -> None:
        """Take commands for at most ``seconds`` [s wall]; each one reaches the CommandGate."""


class LockstepLoop:
    """Lockstep steps: publish sample k, wait for its answer (re-sending it, giving up after the
    timeout), hold the answer over one control period, through the node's
    :class:`LockstepTransport` (``progress(t)`` after each step)."""

    def __init__(
        self,
        plant,
        gate: CommandGate,
        settings: PlantNodeSettings,
        control_period: float,
        period_ns: int,
        clock: Callable[[], float] = time.monotonic,
        service_period: float = 0.05,
    ):
        self.plant, self.gate, self.settings = plant, gate, settings
        self.period_ns = period_ns
        self.dt = control_period
        self.clock = clock
        self.service_period = service_period
        self.steps = 0
        self.resent = 0
        self.wait_s = 0.0  # wall time spent waiting for commands [s]
        # imu measure + publish, /clock + rotors/state, integration [s]
        self.split_s = [0.0, 0.0, 0.0]

    def run(self, io: LockstepTransport, max_steps: int | None = None) -> int | None:
        """Step until ``duration`` (returns the stamp [ns] of the final sample, published and not
        stepped) or ``max_steps`` more steps (returns None). StartupError on a missing answer."""
        s = self.settings
        duration = s.duration
        gate, plant, dt = self.gate, self.plant, self.dt
        wait = LockstepWait(s.lockstep_resend_s, s.lockstep_timeout_s, self.clock)
        monotonic = self.clock
        publish_imu, publish_aux, wait_command = io.publish_imu, io.publish_aux, io.wait_command
        next_service = monotonic() + self.service_period
        split = self.split_s
        steps0 = self.steps
        try:
            while max_steps is None or self.steps - steps0 < max_steps:
                k = self.steps
                t_ns = k * self.period_ns
                gate.expect_ns = t_ns
                t_a = monotonic()
                publish_imu(t_ns)
                t_b = monotonic()
                publish_aux(t_ns, k)
                if duration > 0 and t_ns * 1e-9 >= duration - 1e-9:
                    return t_ns
                start = wait.begin()
                split[0] += t_b - t_a
                split[1] += start - t_b
                while gate.cmd_ns != t_ns:
                    wait_command()
                    if gate.cmd_ns == t_ns:
                        break
                    now = monotonic()
                    action = wait.poll(now)
                    if action == 'timeout':
                        raise StartupError(
                            f'plant: no rotors/thrust_cmd for the IMU sample at '
                            f't={t_ns * 1e-9:.3f} s within {s.lockstep_timeout_s:.1f} s '
                            f'(controller dead or not answering; {io.missing_peer()})'
                        )
                    if action == 'resend':
                        self.resent += 1
                        io.resend()
                    if now >= next_service:
                        io.service()
                        next_service = now + self.service_period
                t_d = monotonic()
                self.wait_s += t_d - start
                plant.step(gate.cmd, dt)
                split[2] += monotonic() - t_d
                self.steps += 1
                io.progress(self.steps * self.period_ns * 1e-9)
                now = monotonic()
                if now >= next_service:
                    io.service()
                    next_service = now + self.service_period
            return None
        finally:
            gate.expect_ns = None

    def us_per_step(self, wall: float, steps: int) -> dict:
        """Where a step's wall time went [us]: waiting for the command, and the plant node's
        parts."""
        return {
            'waiting': 1e6 * self.wait_s / steps,
            'in_plant': 1e6 * (wall - self.wait_s) / steps,
            'imu': 1e6 * self.split_s[0] / steps,
            'clock_and_state': 1e6 * self.split_s[1] / steps,
            'integration': 1e6 * self.split_s[2] / steps,
        }


class RealtimeLoop:
    """The real-time mode: a periodic task on absolute deadlines with the latch rule of
    :class:`RealtimeLatch`, through the node's :class:`RealtimeTransport`. Sample k+1 depends only
    on the command latched at D_k, so it is prepared right after sample k went out and at D_k+1 it
    is only published (no integration on the latency path); ``progress(t)`` once the answer to
    sample t is in, or at the next deadline.
    """

    def __init__(
        self,
        plant,
        gate: CommandGate,
        settings: PlantNodeSettings,
        control_period: float,
        period_ns: int,
        clock: Callable[[], float] = time.monotonic,
        service_period: float = 0.05,
    ):
        self.plant, self.gate, self.settings = plant, gate, settings
        self.period_ns = period_ns
        self.period_s = control_period
        self.clock = clock
        self.service_period = service_period
        self.stats = RealtimeStats()
        self.latch = RealtimeLatch(self.period_s, period_ns, gate.cmd, self.stats)
        self.steps = 0
        self.t0 = 0.0

    def run(self, io: RealtimeTransport) -> int:
        """Run until ``duration`` (forever if 0); returns the stamp [ns] of the final sample."""
        period_s, period_ns = self.period_s, self.period_ns  # T of D_k = t0 + k T [s], [ns]
        duration = self.settings.duration
        last_k = int(round(duration / period_s)) if duration > 0 else None
        monotonic = self.clock
        gate, latch, plant = self.gate, self.latch, self.plant
        gate.expect_ns = None
        gate.on_accept_realtime = self.stats.command
        io.prepare_imu(0)
        t0 = self.t0 = monotonic()
        latch.start(t0)
        gate.last_sample_ns = 0
        io.publish_imu()
        io.publish_aux(0, 0)
        plant.step(latch.applied, period_s)
        io.prepare_imu(period_ns)
        next_service = t0 + self.service_period
        # Progress (status file, log line, diagnostics: a millisecond or more) waits for the answer
        # to its sample: run right after the publish, it would keep the plant from taking that
        # answer before the next deadline, a missed deadline once per progress period.
        progress_at: float | None = None
        while True:
            deadline = latch.next_deadline()
            while True:  # take commands until the next deadline
                remaining = deadline - monotonic()
                if remaining <= 0.0:
                    break
                if progress_at is not None and gate.answered(gate.last_sample_ns):
                    io.progress(progress_at)
                    progress_at = None
                    continue
                io.wait(remaining)
            woke = monotonic()
            for k in latch.due(woke):
                applied = latch.latch(k, gate, woke)  # D_k: the command for [t_k, t_k+1)
                t_ns = k * period_ns
                self.steps = k
                gate.last_sample_ns = t_ns
                io.publish_imu()  # sample k, prepared at D_k-1
                io.publish_aux(t_ns, k)
                if progress_at is not None:  # its answer did not come in time: report it now
                    io.progress(progress_at)
                progress_at = k * period_s
                if last_k is not None and k >= last_k:
                    io.progress(progress_at)
                    return t_ns
                plant.step(applied, period_s)  # [t_k, t_k+1) with the command just latched
                io.prepare_imu(t_ns + period_ns)
            now = monotonic()
            if now >= next_service:
                io.service()
                next_service = now + self.service_period

    def summary(self, substeps: int) -> dict:
        latch = self.latch
        return self.stats.summary(
            self.period_s, latch.k, substeps, latch.answered, latch.missed, latch.late_ticks
        )
