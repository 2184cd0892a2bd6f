"""The plant's protocol rules without ROS (quad_ftc_sim.protocol): command acceptance in both
modes, the lockstep re-send and time-out, the real-time latch rule on absolute deadlines, its
statistics, and both stepping loops on fake transports (the LockstepTransport and
RealtimeTransport protocols). A fake clock is injected; every expectation is worked out by hand
from the rule."""

from __future__ import annotations

import pytest

from quad_ftc_common.node_main import StartupError
from quad_ftc_sim.protocol import (
    CommandGate,
    LockstepLoop,
    LockstepTransport,
    LockstepWait,
    PlantNodeSettings,
    RealtimeLatch,
    RealtimeLoop,
    RealtimeStats,
    RealtimeTransport,
)

pytestmark = pytest.mark.unit

T_NS = 2_000_000  # 500 Hz
T = 0.002
A, B, C = [1.0] * 4, [2.0] * 4, [3.0] * 4


class FakeClock:
    def __init__(self, t=0.0):
        self.t = t

    def __call__(self):
        return self.t


def test_lockstep_gate_takes_only_the_answer_to_the_pending_sample():
    gate = CommandGate(0.0, 8.0, initial_thrust=3.0)
    gate.expect_ns = 4 * T_NS
    # an older answer
    assert gate.offer(3 * T_NS, A) is None and gate.counters['stale_cmd'] == 1
    assert 'ahead of the pending sample' in gate.offer(5 * T_NS, B)
    assert gate.counters['future_cmd'] == 1 and gate.cmd == [3.0] * 4  # nothing taken
    assert gate.offer(4 * T_NS, C) is None and gate.cmd == C and gate.answered(4 * T_NS)
    assert gate.offer(4 * T_NS, A) is None and gate.cmd == A  # a repeated answer replaces it


def test_out_of_range_commands_are_accepted_and_counted_as_clamped():
    gate = CommandGate(0.0, 8.0, initial_thrust=3.0)
    gate.expect_ns = 0
    assert 'clamped' in gate.offer(0, [9.0, 1.0, 1.0, -0.5])
    # accepted as sent: the core clamps
    assert gate.counters['clamped_cmd'] == 1 and gate.cmd == [9.0, 1.0, 1.0, -0.5]
    assert gate.reject('bad') == 'bad' and gate.counters['rejected_cmd'] == 1


def test_realtime_gate_takes_the_newest_answer_to_a_published_sample_and_times_it():
    clock = FakeClock(10.0)
    gate = CommandGate(0.0, 8.0, initial_thrust=3.0, clock=clock)
    seen = []
    gate.on_accept_realtime = lambda ns, t: seen.append((ns, t))
    gate.last_sample_ns = 2 * T_NS
    assert 'ahead of the last sample' in gate.offer(3 * T_NS, A)  # no such sample went out
    assert gate.offer(1 * T_NS, A) is None and gate.cmd_ns == T_NS
    clock.t = 10.5
    assert gate.offer(2 * T_NS, B) is None and gate.cmd == B
    assert gate.offer(1 * T_NS, C) is None and gate.cmd == B and gate.counters['stale_cmd'] == 1
    assert seen == [(T_NS, 10.0), (2 * T_NS, 10.5)]


def test_lockstep_wait_resends_every_period_then_times_out():
    clock = FakeClock(100.0)
    wait = LockstepWait(resend_s=0.5, timeout_s=2.0, clock=clock)
    assert wait.begin() == 100.0
    assert [wait.poll(t) for t in (100.1, 100.49)] == ['wait', 'wait']
    assert wait.poll(100.5) == 'resend'
    assert wait.poll(100.9) == 'wait' and wait.poll(101.0) == 'resend'
    assert wait.poll(101.7) == 'resend'
    assert wait.poll(102.2) == 'timeout'  # 2.2 s after the start, at a re-send instant


def test_latch_applies_the_newest_answer_received_and_counts_a_miss_unless_it_answers_k_minus_1():
    stats = RealtimeStats()
    latch = RealtimeLatch(T, T_NS, initial_cmd=[3.0] * 4, stats=stats)
    gate = CommandGate(0.0, 8.0, initial_thrust=3.0)
    latch.start(t0=50.0)
    assert latch.next_deadline() == pytest.approx(50.002)
    # D_1: the answer to sample 0 arrived in time
    gate.last_sample_ns = 0
    gate.offer(0, A)
    assert list(latch.due(50.0021)) == [1]
    assert latch.latch(1, gate, 50.0021) == A
    # D_2: no answer to sample 1 yet: A is held, a miss is counted
    gate.last_sample_ns = T_NS
    assert list(latch.due(50.0041)) == [2]
    assert latch.latch(2, gate, 50.0041) == A and latch.missed == 1
    # D_3: the answer to sample 1 came after D_2: late (a miss), but newer than A, so it acts
    gate.last_sample_ns = 2 * T_NS
    gate.offer(T_NS, B)
    assert list(latch.due(50.0061)) == [3]
    assert latch.latch(3, gate, 50.0061) == B and latch.missed == 2
    # D_4: nothing newer than B: B is held, no late latch recorded
    gate.last_sample_ns = 3 * T_NS
    assert latch.latch(4, gate, 50.0081) == B and latch.missed == 3
    assert latch.answered == 1 and latch.late_ticks == 0
    assert stats.missed_at == [0.004, 0.006, 0.008] and stats.missed_steps == [2, 3, 4]
    assert stats.late_latches == [[3, 1]]
    assert stats.tick_late == pytest.approx([0.0, 1e-4, 1e-4, 1e-4, 1e-4], abs=1e-12)


def test_a_wake_up_several_periods_late_handles_every_overdue_deadline_and_counts_one_late_tick():
    latch = RealtimeLatch(T, T_NS, initial_cmd=[3.0] * 4, stats=RealtimeStats())
    gate = CommandGate(0.0, 8.0, initial_thrust=3.0)
    latch.start(t0=0.0)
    due = latch.due(0.0071)  # D_1..D_3 passed
    assert list(due) == [1, 2, 3] and latch.late_ticks == 1
    for k in due:
        latch.latch(k, gate, 0.0071)
    assert latch.missed == 3 and latch.next_deadline() == pytest.approx(0.008)


def test_realtime_summary_from_known_samples():
    stats = RealtimeStats()
    stats.t0 = 10.0
    stats.tick_late = [0.0, 0.0001, 0.0003]
    for ns, received in ((0, 10.0005), (T_NS, 10.0025), (2 * T_NS, 10.0047)):
        stats.command(ns, received)
    s = stats.summary(T, k=2, substeps=2, answered=2, missed=0, late=0)
    assert s['samples'] == 3 and s['steps'] == 2 and s['wall_s'] == pytest.approx(0.0043)
    assert s['imu_to_command_latency_us']['max'] == pytest.approx(700.0)  # 10.0047 - 10.004
    assert s['imu_to_command_latency_us']['n'] == 3
    assert s['max_latency_at_s'] == pytest.approx(0.004)
    # 2.2 ms between the last two
    assert s['command_period_jitter_us']['max'] == pytest.approx(200.0)
    assert s['control_rate_hz'] == pytest.approx(2 / 0.0042)
    assert s['tick_lateness_us']['max'] == pytest.approx(300.0)


@pytest.mark.parametrize(
    'field,value',
    [
        ('time_mode', 'fast'),
        ('control_rate', 0.0),
        ('lockstep_resend_s', 0.0),
        ('lockstep_resend_s', -0.5),
        ('duration', -1.0),
        ('clock_every', 0),
        ('min_imu_subscribers', -1),
        ('frame_id', ''),
    ],
)
def test_node_settings_are_validated_by_name(field, value):
    from quad_ftc_common.params import ParamError

    with pytest.raises(ParamError, match=f'plant: {field}='):
        PlantNodeSettings(**{field: value}).validate()


class _FakePlant:
    """The plant core as the loop sees it: a step counter."""

    def __init__(self):
        self.steps = []

    def step(self, cmd, dt):
        self.steps.append(list(cmd))


class FakeRealtimeIo(RealtimeTransport):
    """A controller that answers each sample 0.5 ms after it is published; progress costs
    ``progress_s`` of (fake) wall time, as the node's status file, log line and diagnostics do."""

    def __init__(self, clock, gate, progress_s):
        self.clock, self.gate, self.progress_s = clock, gate, progress_s
        self.published_at = {}
        self.sample_ns = 0
        self.progress_calls = []  # (t, whether its answer was in)

    def prepare_imu(self, t_ns):
        self.sample_ns = t_ns

    def publish_imu(self):
        self.published_at[self.sample_ns] = self.clock.t

    def publish_aux(self, t_ns, k):
        pass

    def progress(self, t):
        self.progress_calls.append((round(t, 6), self.gate.answered(int(round(t / T)) * T_NS)))
        if abs(t - round(t)) < 1e-9:  # the node's progress period: 1 s of sim time
            self.clock.t += self.progress_s

    def wait(self, seconds):
        due = sorted(
            ns
            for ns, at in self.published_at.items()
            if at + 0.0005 <= self.clock.t + seconds and ns > self.gate.cmd_ns
        )
        if due:  # the next answer arrives 0.5 ms after its sample
            ns = due[0]
            self.clock.t = max(self.clock.t, self.published_at[ns] + 0.0005)
            self.gate.offer(ns, [float(ns)] * 4)
        else:
            self.clock.t += seconds + 1e-6  # a real wake-up comes a little after the deadline

    def service(self):
        pass


@pytest.mark.parametrize('progress_s', [0.0, 0.0018])
def test_realtime_progress_waits_for_its_samples_answer_so_a_slow_report_misses_no_deadline(
    progress_s,
):
    """Progress (1.8 ms here, every 1 s of sim time) runs once the answer to its sample is in: run
    right after the publish it would keep the plant from taking that answer before the next
    deadline."""
    clock = FakeClock(100.0)
    gate = CommandGate(0.0, 1e9, 0.0, clock=clock)
    settings = PlantNodeSettings(time_mode='realtime', duration=2.1)
    plant = _FakePlant()
    loop = RealtimeLoop(plant, gate, settings, T, T_NS, clock=clock)
    io = FakeRealtimeIo(clock, gate, progress_s)
    final_ns = loop.run(io)
    assert final_ns == 1050 * T_NS
    assert loop.latch.missed == 0 and loop.latch.answered == 1050
    assert [t for t, _ in io.progress_calls] == [round(k * T, 6) for k in range(1, 1051)]
    # every sample's answer came before its report; the last sample is not answered
    assert all(answered for t, answered in io.progress_calls[:-1])


TICK = 2.0**-10  # s: one wait for commands on the fake clock (about 1 ms, exact sums)


class FakeLockstepIo(LockstepTransport):
    """A controller that answers sample k after ``delays[k]`` s of (fake) wall time, or never
    (None); each wait for commands advances the clock by TICK."""

    def __init__(self, clock, gate, delays):
        self.clock, self.gate, self.delays = clock, gate, delays
        self.published = []  # (stamp, wall time), re-sends included
        self.progress_calls = []
        self.services = 0

    def publish_imu(self, t_ns):
        self.published.append((t_ns, self.clock.t))

    def resend(self):
        self.published.append((self.published[-1][0], self.clock.t))

    def publish_aux(self, t_ns, k):
        pass

    def wait_command(self):
        self.clock.t += TICK
        t_ns, _ = self.published[-1]
        k = t_ns // T_NS
        first = next(at for ns, at in self.published if ns == t_ns)
        delay = self.delays[k] if k < len(self.delays) else 0.0
        if delay is not None and self.clock.t >= first + delay - 1e-12:
            self.gate.offer(t_ns, [float(k)] * 4)

    def service(self):
        self.services += 1

    def progress(self, t):
        self.progress_calls.append(round(t, 6))

    def missing_peer(self):
        return 'thrust_cmd publishers: 0'


def test_lockstep_steps_each_answer_and_stops_at_the_final_sample_unstepped():
    clock = FakeClock(10.0)
    gate = CommandGate(0.0, 1e9, 0.0)
    settings = PlantNodeSettings(duration=4 * T)
    plant = _FakePlant()
    loop = LockstepLoop(plant, gate, settings, T, T_NS, clock=clock, service_period=0.0025)
    io = FakeLockstepIo(clock, gate, delays=[0.0, 0.003, 0.0, 0.0])
    assert loop.run(io) == 4 * T_NS  # sample 4 published, not stepped
    assert plant.steps == [[0.0] * 4, [1.0] * 4, [2.0] * 4, [3.0] * 4]  # each its own answer
    assert [ns for ns, _ in io.published] == [0, T_NS, 2 * T_NS, 3 * T_NS, 4 * T_NS]
    assert io.progress_calls == [0.002, 0.004, 0.006, 0.008]
    assert loop.steps == 4 and loop.resent == 0 and gate.expect_ns is None
    # waits of 1, 4 (3 ms: 3 ticks are 2.93 ms), 1 and 1 ticks; the executor serviced once 2.5 ms
    # had passed (at the second tick of sample 1) and again 2.5 ms later (after step 2)
    assert loop.wait_s == 7 * TICK and io.services == 2


def test_lockstep_resends_an_unanswered_sample_then_gives_up_naming_the_missing_peer():
    clock = FakeClock(0.0)
    gate = CommandGate(0.0, 1e9, 0.0)
    settings = PlantNodeSettings(duration=0.0, lockstep_resend_s=0.5, lockstep_timeout_s=2.0)
    loop = LockstepLoop(_FakePlant(), gate, settings, T, T_NS, clock=clock)
    io = FakeLockstepIo(clock, gate, delays=[0.0, None])
    with pytest.raises(StartupError, match=r't=0\.002 s within 2\.0 s .*thrust_cmd publishers: 0'):
        loop.run(io)
    resends = [at for ns, at in io.published if ns == T_NS][1:]
    assert loop.resent == len(resends) == 3
    first = io.published[1][1]
    # every 0.5 s after the first publish; none at 2.0 s: there it gives up
    assert [at - first for at in resends] == [0.5, 1.0, 1.5]
    assert clock.t - first == 2.0
    assert loop.steps == 1 and gate.expect_ns is None
