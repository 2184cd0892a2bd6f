"""The controller's wait-set fast path (``controller_node.spin_fast``, as the node runs when
launched): sample stamps judged against the /clock it takes itself, and the newest waiting sample
answered.

rclpy's node clock follows /clock only when the executor runs, which the fast path lets it do only
every SERVICE_PERIOD_S of wall time; a fast lockstep plant can outrun that clock by more than
``imu_future_tolerance_s``, and a good sample would be rejected as a future stamp (and re-sent by
the plant later). Here the fast path services the executor at its first wake-up and then not for
60 s.
"""

from __future__ import annotations

from dataclasses import dataclass
import threading

from helpers import P, make_executor, quat_about, spin_until
import numpy as np
import pytest
from test_robustness_input import NS, Probe, clock_msg, imu_msg, stamp_ns

pytestmark = pytest.mark.node


@dataclass
class FastPath:
    ctl: object  # the ControllerNode, spun by spin_fast in a thread of its own context
    probe: Probe  # publishes /clock and imu, records the commands (its own context)
    probe_ex: object

    def wait(self, predicate, timeout: float = 5.0) -> bool:
        return spin_until(self.probe_ex, predicate, timeout)

    def settle(self, seconds: float) -> None:
        spin_until(self.probe_ex, lambda: False, seconds)


@pytest.fixture
def fast_path(ros_domain, monkeypatch, request):
    """A controller (``request.param``: its law) on spin_fast with a 60 s service period; the test
    calls ``start()`` once it has set the controller up."""
    import rclpy
    from rclpy.context import Context

    from quad_ftc_common import node_main
    from quad_ftc_control.controller_node import ControllerNode, spin_fast

    # process-wide settings of a node process, not for the test process
    monkeypatch.setattr(node_main, 'freeze_startup_objects', lambda: None)
    monkeypatch.setattr(node_main, 'lower_dds_event_threads', lambda: 0)
    ctl_ctx, probe_ctx = Context(), Context()
    rclpy.init(context=ctl_ctx, domain_id=ros_domain)
    rclpy.init(context=probe_ctx, domain_id=ros_domain)
    ctl = ControllerNode(
        context=ctl_ctx,
        parameter_overrides=[P('use_sim_time', True), P('controller', request.param)],
    )
    probe = Probe(probe_ctx)
    ctl_ex, probe_ex = make_executor(ctl_ctx, ctl), make_executor(probe_ctx, probe.node)
    worker = threading.Thread(target=spin_fast, args=(ctl, ctl_ex, 60.0), daemon=True)
    fp = FastPath(ctl, probe, probe_ex)
    try:
        assert fp.wait(
            lambda: (
                probe.imu.get_subscription_count() >= 1
                # rclpy's and the node's own
                and probe.clock.get_subscription_count() >= 2
                and probe.node.count_publishers('rotors/thrust_cmd') >= 1
            ),
            10.0,
        )
        fp.start = worker.start
        yield fp
    finally:
        rclpy.try_shutdown(context=ctl_ctx)  # ends spin_fast's loop at its next wake-up:
        probe.clock.publish(clock_msg(20 * NS))  # (its wait set does not hold the shutdown guard)
        if worker.is_alive():
            worker.join(timeout=10.0)
        ctl_ex.shutdown()
        probe_ex.shutdown()
        ctl.destroy_node()
        probe.node.destroy_node()
        rclpy.try_shutdown(context=probe_ctx)
    assert not worker.is_alive()


@pytest.mark.parametrize('fast_path', ['smc'], indirect=True)
def test_future_stamp_check_follows_the_fast_path_clock_not_the_executor(fast_path):
    """The node clock stays at 1 s or before: without the node's own /clock the samples at 10.4 s
    and 10.7 s would be rejected as future stamps."""
    fp, ctl, probe = fast_path, fast_path.ctl, fast_path.probe
    fp.start()
    probe.clock.publish(clock_msg(1 * NS))  # the first wake-up: the executor serviced once
    assert fp.wait(lambda: ctl.clock_ns == 1 * NS), 'the fast path did not take /clock'
    fp.settle(0.5)
    node_clock = ctl.get_clock().now().nanoseconds
    assert node_clock <= 1 * NS
    q = quat_about([1, 0, 0], 5.0)
    t = 10 * NS
    probe.clock.publish(clock_msg(t))
    assert fp.wait(lambda: ctl.clock_ns == t), 'the fast path did not take /clock'
    # 0.4 s ahead of /clock (tolerance 0.5 s): answered, though 9 s ahead of the node clock
    probe.imu.publish(imu_msg(t + 400_000_000, q, [0.0, 0.0, 0.0]))
    assert fp.wait(lambda: len(probe.cmds) == 1), ctl.rejected
    assert stamp_ns(probe.cmds[0]) == t + 400_000_000
    assert ctl.get_clock().now().nanoseconds == node_clock  # the executor did not run meanwhile
    # 0.6 s ahead of /clock: a future stamp, as before
    probe.imu.publish(imu_msg(t + 600_000_000, q, [0.0, 0.0, 0.0]))
    assert fp.wait(lambda: ctl.rejected['future_stamp'] == 1), ctl.rejected
    assert len(probe.cmds) == 1
    # the clock moves on: the same kind of sample is answered again
    probe.clock.publish(clock_msg(t + 300_000_000))
    probe.imu.publish(imu_msg(t + 700_000_000, q, [0.0, 0.0, 0.0]))
    assert fp.wait(lambda: len(probe.cmds) == 2), ctl.rejected


@pytest.mark.parametrize('fast_path', ['iifc'], indirect=True)
def test_the_fast_path_answers_the_newest_waiting_sample_and_counts_the_skipped(fast_path):
    """After a stall (real time) the plant has published every overdue sample: the controller steps
    the core through all of them but answers only the newest, instead of answering each in turn."""
    from quad_ftc_control.controller import AttitudeController

    fp, ctl, probe = fast_path, fast_path.ctl, fast_path.probe
    # the first sample's update blocks until released: the next five wait in the controller's queue
    entered, release = threading.Event(), threading.Event()
    update = ctl.controller.update
    stamps_seen = []

    def slow_update(t, q, w):
        stamps_seen.append(round(t, 6))
        if len(stamps_seen) == 1:
            entered.set()
            release.wait(10.0)
        return update(t, q, w)

    ctl.controller.update = slow_update
    fp.start()
    try:
        q = quat_about([0, 1, 0], 3.0)
        probe.clock.publish(clock_msg(1 * NS))
        assert fp.wait(lambda: ctl.clock_ns == 1 * NS)
        probe.imu.publish(imu_msg(1 * NS, q, [0.0, 0.0, 0.0]))
        assert entered.wait(5.0)
        for k in range(1, 6):  # samples at 1.002 .. 1.010 s pile up
            probe.imu.publish(imu_msg(1 * NS + k * 2_000_000, q, [0.0, 0.0, 0.0]))
        fp.settle(0.5)  # delivered into the controller's reader meanwhile
    finally:
        release.set()
    assert fp.wait(lambda: len(probe.cmds) == 2), ctl.counters
    fp.settle(0.3)
    assert [stamp_ns(c) for c in probe.cmds] == [1 * NS, 1 * NS + 10_000_000]
    # the core saw every sample, in order: its state is what the samples make it
    assert stamps_seen == [1.0, 1.002, 1.004, 1.006, 1.008, 1.01]
    assert ctl.counters['answered'] == 2 and ctl.counters['skipped'] == 4
    ref = AttitudeController(ctl.params)
    for k in range(6):
        out = ref.update(1.0 + k * 0.002, np.asarray(q), np.zeros(3))
    assert list(probe.cmds[-1].effort) == out.thrust.tolist()


@pytest.mark.parametrize('fast_path', ['iifc'], indirect=True)
def test_a_re_sent_copy_taken_with_its_original_is_answered_with_its_telemetry(fast_path):
    """Lockstep over a slow or lossy link: the plant re-sends a sample whose answer is late, and
    the original and its copy reach the controller together. The first is answered as if it came
    alone (command and telemetry), the copy repeats the answer; nothing counts as skipped."""
    fp, ctl, probe = fast_path, fast_path.ctl, fast_path.probe
    entered, release = threading.Event(), threading.Event()
    update = ctl.controller.update
    telemetry_stamps = []

    def slow_update(t, q, w):
        if not entered.is_set():
            entered.set()
            release.wait(10.0)
        return update(t, q, w)

    ctl.controller.update = slow_update
    ctl._telemetry_heard = lambda: True  # as with a recorder listening
    publish_telemetry = ctl._publish_telemetry

    def record_telemetry(ns, out):
        telemetry_stamps.append(ns)
        publish_telemetry(ns, out)

    ctl._publish_telemetry = record_telemetry
    fp.start()
    try:
        q = quat_about([0, 1, 0], 3.0)
        probe.clock.publish(clock_msg(1 * NS))
        assert fp.wait(lambda: ctl.clock_ns == 1 * NS)
        probe.imu.publish(imu_msg(1 * NS, q, [0.0, 0.0, 0.0]))
        assert entered.wait(5.0)
        for _copy in range(2):  # sample 1.002 s and its re-sent copy wait together
            probe.imu.publish(imu_msg(1 * NS + 2_000_000, q, [0.0, 0.0, 0.0]))
        fp.settle(0.5)
    finally:
        release.set()
    assert fp.wait(lambda: len(probe.cmds) == 3), ctl.counters
    assert [stamp_ns(c) for c in probe.cmds] == [1 * NS, 1 * NS + 2_000_000, 1 * NS + 2_000_000]
    assert telemetry_stamps == [1 * NS, 1 * NS + 2_000_000]
    assert ctl.counters == {'answered': 2, 'repeated': 1, 'rejected_imu': 0, 'skipped': 0}
