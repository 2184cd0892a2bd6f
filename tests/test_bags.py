"""Recording, reading, interrupting and replaying rosbag2 MCAP bags of the topic table.

Publishers here are our own (the table's types, private rclpy Context, own ROS_DOMAIN_ID,
localhost discovery), so these tests need no plant/controller nodes. Subprocesses run in their own
process group and are always reaped.
"""

from collections import Counter
import os
from pathlib import Path
import queue
import signal
import subprocess
import sys
import threading
import time

from helpers import ROOT, ros_env
import numpy as np
from numpy.testing import assert_allclose
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from table_stream import TablePublishers, make_messages, quat_xyzw

from quad_ftc_common import topics
from quad_ftc_common.waitset import SubscriptionSet
from quad_ftc_experiment.bags import run_info
from quad_ftc_experiment.bags.reader import load_run
from quad_ftc_experiment.bags.repair import repair_bag
from quad_ftc_experiment.bags.writer import write_bag
from quad_ftc_experiment.config import paths
from quad_ftc_experiment.host import fastdds_profile
from quad_ftc_experiment.nodes.recorder import Recorder

pytestmark = pytest.mark.node

PY = sys.executable


@pytest.fixture
def ctx(ros_context):
    return ros_context


@pytest.fixture
def child_env(ros_domain, tmp_path):
    """Environment of the processes of one test: its domain, and the rig's writer profile (50 ms
    heartbeat): without it a sample lost in transport on a loaded machine freezes its topic."""
    env = ros_env(ros_domain, PYTHONUNBUFFERED=1)
    fastdds_profile.apply(env, path=tmp_path / 'fastdds_profile.xml')
    return env


# -- readers --------------------------------------------------------------------------------------
def read_anyreader(bag):
    from rosbags.highlevel import AnyReader

    counts, types, values = Counter(), {}, {}
    with AnyReader([Path(bag)]) as reader:
        for conn, log_ns, raw in reader.messages():
            counts[conn.topic] += 1
            types[conn.topic] = conn.msgtype
            if conn.topic.endswith('/imu'):
                values.setdefault('imu', []).append(reader.deserialize(raw, conn.msgtype))
                values.setdefault('imu_log', []).append(log_ns)
    return counts, types, values


def read_mcap(bag, tolerant=False):
    """mcap's reader + mcap_ros2 decoding. tolerant: linear reader, stop at a truncated tail."""
    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader, make_reader
    from mcap_ros2.decoder import DecoderFactory

    mcap_file = next(Path(bag).glob('*.mcap'))
    counts, types, imu_stamps = Counter(), {}, []
    with open(mcap_file, 'rb') as fh:
        if tolerant:
            reader = NonSeekingReader(fh, decoder_factories=[DecoderFactory()])
        else:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        it = reader.iter_decoded_messages(log_time_order=False)
        truncated = False
        while True:
            try:
                schema, channel, message, msg = next(it)
            except StopIteration:
                break
            except McapError:
                truncated = True
                break
            counts[channel.topic] += 1
            types[channel.topic] = schema.name
            if channel.topic.endswith('/imu'):
                imu_stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
    return counts, types, imu_stamps, truncated


def read_metadata(bag):
    from ruamel.yaml import YAML

    doc = YAML(typ='safe').load((Path(bag) / 'metadata.yaml').read_text())
    return doc['rosbag2_bagfile_information']


# -- tests: in-process recording
# --------------------------------------------------------------------
DT = 0.01  # 100 Hz steps
STEPS = 1000  # 10 s of sim time, a fault at 5 s


def test_record_short_scenario_in_process_and_read_back_with_both_readers(ctx, tmp_path):
    ns = '/rec_t1'
    pubs = TablePublishers(ctx, namespace=ns)
    bag = tmp_path / 'iifc' / 'bag'
    rec = Recorder(
        bag,
        namespace=ns,
        context=ctx,
        flush_period=0.2,
        parameter_overrides=[Parameter('use_sim_time', value=True)],
        custom_data={run_info.CONTROLLER_KEY: 'iifc'},
    )
    try:
        missing = rec.setup([s.name for s in topics.TOPICS], timeout=10.0)
        assert missing == []
        # the readiness contract: imu was subscribed last
        assert list(rec.stats)[-1] == 'imu'
        assert pubs.wait_matched(1, 10.0, spin=lambda: rec.spin_once(0.01))
        # the latched schedule arrives without being re-published
        deadline = time.monotonic() + 5
        while rec.stats['fault/schedule'].count < 1 and time.monotonic() < deadline:
            rec.spin_once(0.01)
        t0 = time.perf_counter()
        per_step = len(topics.TOPICS) - 1
        for i in range(STEPS):
            pubs.step(i, i * DT)
            target = 1 + (i + 1) * per_step
            deadline = time.monotonic() + 5
            while rec.total < target and time.monotonic() < deadline:
                rec.spin_once(0.01)  # lockstep-like: each step is written before the next
            assert rec.total == target, f'step {i}: {rec.total} of {target}'
        wall = time.perf_counter() - t0
        rec.close()
    finally:
        rec.destroy_node()
        pubs.destroy()
    expected = {topics.resolve(k, ns): v for k, v in pubs.published.items()}
    assert sum(expected.values()) == 1 + STEPS * (len(topics.TOPICS) - 1)
    print(f'\nin-process lockstep recording: {sum(expected.values())} messages in {wall:.2f} s')

    types = {topics.resolve(s.name, ns): s.msgtype for s in topics.TOPICS}
    counts, rtypes, values = read_anyreader(bag)
    assert dict(counts) == expected
    assert rtypes == types
    mcounts, mtypes, stamps, truncated = read_mcap(bag)
    assert not truncated
    assert dict(mcounts) == expected
    assert mtypes == types
    assert_allclose(stamps, np.arange(STEPS) * DT, atol=1e-9)
    meta = read_metadata(bag)
    assert meta['message_count'] == sum(expected.values())
    assert meta['storage_identifier'] == 'mcap'
    assert {
        t['topic_metadata']['name']: t['message_count'] for t in meta['topics_with_message_count']
    } == expected
    # log time = receive time on the node's clock = sim time (the step's /clock)
    assert_allclose(np.array(values['imu_log']) * 1e-9, np.arange(STEPS) * DT, atol=1e-9)
    # chunks are zstd-compressed
    from mcap.reader import make_reader

    with open(next(bag.glob('*.mcap')), 'rb') as fh:
        summary = make_reader(fh).get_summary()
    assert summary.chunk_indexes and {c.compression for c in summary.chunk_indexes} == {'zstd'}
    check_loaded_stream(bag)


def test_one_batch_logs_each_message_at_the_clock_received_before_it(ctx, tmp_path):
    """Steps that waited in DDS and are taken in one batch keep their own log times: each imu at
    the /clock of its step, received just before it (a log time read at the take would put all
    of them at the last step's clock)."""
    ns = '/rec_batch'
    pubs = TablePublishers(ctx, namespace=ns)
    bag = tmp_path / 'bag'
    rec = Recorder(
        bag, namespace=ns, context=ctx, parameter_overrides=[Parameter('use_sim_time', value=True)]
    )
    steps = 40
    try:
        assert rec.setup([s.name for s in topics.TOPICS], timeout=10.0) == []
        assert pubs.wait_matched(1, 10.0, spin=lambda: rec.spin_once(0.01))
        deadline = time.monotonic() + 5
        while rec.stats['fault/schedule'].count < 1 and time.monotonic() < deadline:
            rec.spin_once(0.01)
        for i in range(steps):
            pubs.step(i, 1.0 + i * DT)
        per_step = len(topics.TOPICS) - 1
        time.sleep(0.3)  # every step arrives in DDS before the first take
        first_batch = rec.spin_once(0.1, burst=100000)
        assert first_batch > 2 * per_step  # several steps in one take
        deadline = time.monotonic() + 5
        while rec.total < 1 + steps * per_step and time.monotonic() < deadline:
            rec.spin_once(0.01)
        assert rec.total == 1 + steps * per_step
        rec.close()
    finally:
        rec.destroy_node()
        pubs.destroy()
    _, _, values = read_anyreader(bag)
    assert_allclose(np.array(values['imu_log']) * 1e-9, 1.0 + np.arange(steps) * DT, atol=1e-9)


def check_loaded_stream(bag):
    """The loader on the recorded table stream: arrays by topic, wxyz, stamps, fault times from the
    schedule, and the numpy fast path equal to rosbags' deserialiser."""
    run = load_run(bag)
    assert run.complete and run.controller == 'iifc'
    assert run.fault_times == [5.0]
    assert run.counts['imu'] == STEPS and run.counts['/clock'] == STEPS
    assert_allclose(run.imu.t, np.arange(STEPS) * DT, atol=1e-9)
    q = np.array([quat_xyzw(i) for i in range(STEPS)])
    assert_allclose(run.imu.q_wxyz, q[:, [3, 0, 1, 2]], atol=1e-15)
    assert_allclose(run.imu.omega[:, 0], 0.1 * np.arange(STEPS))
    q_truth = np.array([quat_xyzw(i + 1) for i in range(STEPS)])
    assert_allclose(run.truth.q_wxyz, q_truth[:, [3, 0, 1, 2]], atol=1e-15)
    assert_allclose(
        run.truth.omega,
        np.column_stack([-0.1 * np.arange(STEPS), np.full(STEPS, 0.2), np.full(STEPS, -0.3)]),
        atol=1e-15,
    )
    assert_allclose(run.attitude_error.e_q_wxyz, q[:, [3, 0, 1, 2]], atol=1e-15)
    lam = run.fault_lambda.lam
    assert lam.shape == (STEPS, 4)
    assert_allclose(lam[:, 2], np.where(np.arange(STEPS) * DT >= 5.0, 0.9, 1.0))
    assert_allclose(run.thrust_cmd.thrust[:, 0], 3.0 + 0.001 * np.arange(STEPS))
    assert_allclose(run.rotors.speed[:, 0], 400.0 + np.arange(STEPS))
    assert run.rotors.thrust.shape == (STEPS, 4)
    assert_allclose(run.scaling.r, 1.0 + 0.5 * np.arange(STEPS) * DT)
    assert run.e_omega.e_omega.shape == (STEPS, 3)
    assert run.fault_torque.fault_torque.shape == (STEPS, 3)
    assert_allclose(run['/clock'].t, np.arange(STEPS) * DT, atol=1e-9)
    assert {d['topic'] for d in run.diagnostics} == {'fault/state', 'diagnostics'}
    # the numpy fast path decodes exactly what rosbags' deserialiser gives, message by message
    slow = load_run(bag, fast=False)
    assert sorted(slow.series) == sorted(run.series)
    for name, ser in run.series.items():
        assert np.array_equal(ser.t, slow.series[name].t), name
        for key, val in ser.fields.items():
            assert np.array_equal(val, slow.series[name].fields[key], equal_nan=True), (name, key)


def test_subscription_set_takes_each_ready_topic_in_order_with_its_sequence_numbers(ctx):
    """The recorder's wait set: the subscription added first=True is served first in a wake-up, at
    most ``burst`` messages of each topic per call, each with its publication sequence number."""
    from std_msgs.msg import String

    node = rclpy.create_node('subscription_set_test', context=ctx)
    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    got = []  # (call, topic, text, sequence number)
    call = [0]

    def taker(topic):
        return lambda raw, info: got.append(
            (call[0], topic, bytes(raw), info['publication_sequence_number'])
        )

    pubs = {t: node.create_publisher(String, f'/ss_test/{t}', reliable) for t in ('late', 'early')}
    waiting = SubscriptionSet(ctx)
    assert waiting.wait_and_take_all(10_000_000) == 0  # nothing to wait on yet: a sleep
    for topic, first in (('late', False), ('early', True)):
        sub = node.create_subscription(
            String, f'/ss_test/{topic}', taker(topic), reliable, raw=True
        )
        waiting.add(sub, first=first)
    try:
        deadline = time.monotonic() + 10
        while any(p.get_subscription_count() < 1 for p in pubs.values()):
            assert time.monotonic() < deadline, 'no match'
            time.sleep(0.01)
        for i in range(3):
            for topic in ('late', 'early'):
                pubs[topic].publish(String(data=f'{topic} {i}'))
        taken = 0
        deadline = time.monotonic() + 10
        while taken < 6 and time.monotonic() < deadline:
            call[0] += 1
            taken += waiting.wait_and_take_all(100_000_000, burst=2)
    finally:
        node.destroy_node()
    assert taken == 6 == len(got)
    for k in {c for c, *_ in got}:
        topics_in_call = [t for c, t, *_ in got if c == k]
        assert topics_in_call == sorted(topics_in_call)  # 'early' before 'late'
        assert all(topics_in_call.count(t) <= 2 for t in topics_in_call)
    for topic in ('late', 'early'):
        mine = [(raw, seq) for _c, t, raw, seq in got if t == topic]
        assert [seq for _raw, seq in mine] == [1, 2, 3]
        assert [raw[8:].rstrip(b'\0') for raw, _ in mine] == [
            f'{topic} {i}'.encode() for i in range(3)
        ]


# -- tests: recorder subprocess, SIGINT and kill -9
# ------------------------------------------------
class Proc:
    """A child in its own process group with its stdout lines on a queue; always reaped."""

    def __init__(self, cmd, env):
        self.p = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=env,
            cwd=ROOT,
            start_new_session=True,
        )
        self.lines = queue.Queue()
        self.all = []
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self):
        for line in self.p.stdout:
            self.all.append(line.rstrip('\n'))
            self.lines.put(line.rstrip('\n'))

    def wait_line(self, prefix, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.05)
            except queue.Empty:
                if self.p.poll() is not None and self.lines.empty():
                    return None
                continue
            if line.startswith(prefix):
                return line
        return None

    def signal(self, sig):
        os.killpg(self.p.pid, sig)

    def reap(self, timeout=15.0):
        try:
            return self.p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(self.p.pid, signal.SIGKILL)
            self.p.wait()
            raise

    def kill(self):
        if self.p.poll() is None:
            try:
                os.killpg(self.p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self.p.wait()


RATE = 400.0  # steps per second of the streaming publisher (x 15 topics = 6000 msg/s)


def start_recorder(env, bag, ns, *extra):
    """``ros2 run quad_ftc_experiment recorder`` (the installed executable)."""
    return Proc(
        [
            str(paths.executable('quad_ftc_experiment', 'recorder')),
            '--output',
            str(bag),
            '--namespace',
            ns,
            '--wait-timeout',
            '10',
            *extra,
        ],
        env,
    )


def start_publisher(env, ns, steps, signal_at=None, pgid=None, sig='SIGINT'):
    cmd = [PY, str(ROOT / 'tests' / 'table_stream.py'), ns, str(RATE), str(steps)]
    if signal_at is not None:
        cmd += ['--signal-at', str(signal_at), '--signal-pgid', str(pgid), '--signal', sig]
    return Proc(cmd, env)


@pytest.mark.parametrize('sig', ['SIGINT', 'SIGTERM'])
def test_signal_mid_stream_leaves_a_complete_bag_with_everything_before_it(
    tmp_path, child_env, sig
):
    ns = f'/rec_t2_{sig.lower()}'
    bag = tmp_path / 'smc' / 'bag'
    n_before, n_total = int(1.5 * RATE), int(1.8 * RATE)
    t_start = time.monotonic()
    rec = start_recorder(child_env, bag, ns, '--controller', 'iifc')
    pub = None
    try:
        # the publisher waits for the recorder's subscriptions, signals the recorder's process
        # group right after step n_before - 1 and goes on publishing while the recorder drains
        pub = start_publisher(child_env, ns, n_total, signal_at=n_before, pgid=rec.p.pid, sig=sig)
        assert rec.wait_line('recorder: ready', 20) is not None, rec.all
        assert pub.wait_line('pub: signalled at', 30) == f'pub: signalled at {n_before}', pub.all
        rc = rec.reap()
        assert pub.reap() == 0, pub.all
        wall = time.monotonic() - t_start
    finally:
        rec.kill()
        if pub is not None:
            pub.kill()
    assert rc == 0, rec.all
    wrote = [ln for ln in rec.all if ln.startswith('recorder: wrote')]
    assert wrote, rec.all
    n_written = int(wrote[0].split()[2])
    meta = read_metadata(bag)
    assert meta['message_count'] == n_written
    counts, types, _ = read_anyreader(bag)
    mcounts, mtypes, stamps, truncated = read_mcap(bag)
    assert not truncated and dict(mcounts) == dict(counts) and mtypes == types
    assert sum(counts.values()) == n_written
    # per-topic counts printed by the recorder = bag counts = metadata counts
    printed = {ln.split()[1]: int(ln.split()[2]) for ln in rec.all if ln.startswith('recorder: /')}
    assert printed == {
        t['topic_metadata']['name']: t['message_count'] for t in meta['topics_with_message_count']
    }
    assert {k: v for k, v in printed.items() if v} == dict(counts)
    # everything published before the signal is there, in order, without a gap
    idx = np.rint(np.array(stamps) * RATE).astype(int)
    assert idx[0] == 0 and np.all(np.diff(idx) == 1)
    assert n_before <= len(idx) <= n_total
    for spec in topics.TOPICS:
        if spec.name != 'fault/schedule':
            assert counts[topics.resolve(spec.name, ns)] >= n_before, (spec.name, rec.all)
    assert counts[topics.resolve('fault/schedule', ns)] == 1
    gaps = [ln for ln in rec.all if ln.startswith('recorder: /') and 'sequence gaps 0' not in ln]
    assert gaps == []
    # the custom data the recorder stores: its namespace, controller, clock, and counts by topic
    custom = meta['custom_data']
    assert (custom[run_info.NAMESPACE_KEY], custom[run_info.CONTROLLER_KEY]) == (ns, 'iifc')
    assert custom[run_info.LOG_TIME_KEY] == 'wall' and custom[run_info.MODE_KEY] == ''
    table = [s.name for s in topics.TOPICS]
    assert sorted(run_info.decode_by_topic(custom[run_info.SEQUENCE_GAPS_KEY]).items()) == sorted(
        (name, 0) for name in table
    )
    assert set(run_info.decode_by_topic(custom[run_info.SUBSCRIPTION_QOS_KEY])) == set(table)
    print(f'\n{sig} test: {n_written} messages ({n_before} steps before it), {wall:.1f} s')


def test_signal_while_waiting_for_publishers_exits_promptly_with_an_empty_valid_bag(
    tmp_path, child_env
):
    bag = tmp_path / 'bag'
    rec = start_recorder(child_env, bag, '/rec_t4_nobody')
    try:
        time.sleep(1.5)  # imported, node up, waiting for publishers (none come)
        t0 = time.monotonic()
        rec.signal(signal.SIGINT)
        rc = rec.reap(timeout=10)
        took = time.monotonic() - t0
    finally:
        rec.kill()
    assert rc == 0, rec.all
    assert took < 3.0, took
    assert 'recorder: ready' not in rec.all
    assert any(ln.startswith('recorder: wrote 0 messages') for ln in rec.all), rec.all
    meta = read_metadata(bag)
    assert meta['message_count'] == 0
    counts, _types, _ = read_anyreader(bag)
    assert sum(counts.values()) == 0


def test_kill9_loses_at_most_the_last_flush_period(tmp_path, child_env):
    ns = '/rec_t3'
    bag = tmp_path / 'bag'
    flush = 0.25
    n_kill = int(1.6 * RATE)
    rec = start_recorder(child_env, bag, ns, '--flush-period', str(flush))
    pub = None
    try:
        pub = start_publisher(
            child_env,
            ns,
            n_kill + int(0.2 * RATE),
            signal_at=n_kill,
            pgid=rec.p.pid,
            sig='SIGKILL',
        )
        assert rec.wait_line('recorder: ready', 20) is not None, rec.all
        assert pub.wait_line('pub: signalled at', 30) == f'pub: signalled at {n_kill}', pub.all
        rc = rec.reap()
        pub.reap()
    finally:
        rec.kill()
        if pub is not None:
            pub.kill()
    assert rc == -signal.SIGKILL
    assert not (bag / 'metadata.yaml').exists()
    counts, types, stamps, truncated = read_mcap(bag, tolerant=True)
    idx = np.rint(np.array(stamps) * RATE).astype(int)
    assert idx[0] == 0 and np.all(np.diff(idx) == 1)  # a gap-free prefix of the stream
    lost = n_kill - len(idx)
    # bound: what arrived after the last flush (<= flush period) + what was in flight
    bound = int((flush + 0.25) * RATE)
    print(
        f'\nkill -9: {len(idx)} of {n_kill} imu steps readable, {lost} lost '
        f'({lost / RATE * 1000:.0f} ms of data; bound {bound} = flush {flush} s + 0.25 s)'
    )
    assert 0 <= lost <= bound
    assert types[topics.resolve('imu', ns)] == 'sensor_msgs/msg/Imu'
    assert counts[topics.resolve('fault/schedule', ns)] == 1
    # the loader reads it too, and repair_bag makes a bag AnyReader opens
    run = load_run(bag)
    assert not run.complete and run.counts['imu'] == len(idx)
    assert run.fault_times == [5.0]
    fixed = tmp_path / 'repaired'
    rcounts = repair_bag(bag, fixed)
    acounts, atypes, _ = read_anyreader(fixed)
    assert dict(acounts) == dict(counts) == rcounts
    assert read_metadata(fixed)['message_count'] == sum(counts.values())


# -- tests: replay and offline re-run
# --------------------------------------------------------------
def test_replay_republishes_every_message_with_recorded_timing(ctx, tmp_path, child_env):
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu

    n, dt = 200, 0.005  # 1 s of sim time
    msgs = []
    for i in range(n):
        m = make_messages(i, i * dt)
        msgs += [
            ('/clock', round(i * dt * 1e9), m['/clock']),
            ('imu', round(i * dt * 1e9), m['imu']),
        ]
    bag = tmp_path / 'bag'
    write_bag(bag, msgs, namespace='/src_ns')
    node = rclpy.create_node('replay_sink', context=ctx)
    got = {'imu': [], 'clock': []}
    reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(
        Imu,
        '/dst_ns/imu',
        lambda m: got['imu'].append(
            (time.monotonic(), m.header.stamp.sec + m.header.stamp.nanosec * 1e-9)
        ),
        reliable,
    )
    node.create_subscription(Clock, '/clock', lambda m: got['clock'].append(m), reliable)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    rate = 2.0
    proc = Proc(
        [
            str(paths.executable('quad_ftc_experiment', 'replay')),
            str(bag),
            '--rate',
            str(rate),
            '--namespace',
            '/dst_ns',
            '--wait-subscribers',
            '1',
        ],
        child_env,
    )
    try:
        deadline = time.monotonic() + 30
        while (len(got['imu']) < n or len(got['clock']) < n) and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.01)
        rc = proc.reap(timeout=15)
    finally:
        proc.kill()
        ex.shutdown()
        node.destroy_node()
    assert rc == 0, proc.all
    assert len(got['imu']) == n and len(got['clock']) == n
    assert_allclose([s for _, s in got['imu']], np.arange(n) * dt, atol=1e-9)
    assert any(ln == 'replay: published 400 messages in 1 pass(es)' for ln in proc.all), proc.all
    # paced by the recorded log times / rate: 199 * 5 ms / 2 = 0.4975 s between the first and the
    # last publish, as the replayer measures it (pacing sleeps, so it cannot be shorter; under load
    # it may be longer; the receive times in this process are not used: a starved test process
    # takes a backlog in a burst)
    (line,) = [ln for ln in proc.all if ln.startswith('replay: last pass first-to-last publish')]
    span = float(line.split()[-3])
    assert span >= 0.4975 - 1e-3, span
    # and the order of reception is the recorded order
    assert all(a[1] < b[1] for a, b in zip(got['imu'], got['imu'][1:]))


def test_the_direct_mcap_reader_loads_what_anyreader_loads(tmp_path):
    """load_run's direct chunk reader = rosbags' AnyReader (the reference), array for array, on
    a bag of every decoded topic with varying layouts, diagnostics and the latched schedule."""
    import json

    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from table_stream import SCHEDULE

    from quad_ftc_experiment.bags.reader import load_run
    from quad_ftc_experiment.bags.writer import write_bag

    msgs = [('fault/schedule', 0, String(data=json.dumps(SCHEDULE)))]
    for i, t in enumerate(np.arange(0, 0.4, 0.002)):
        step = make_messages(i, float(t))
        for name, m in step.items():
            msgs.append((name, int(t * 1e9), m))
        if i % 50 == 7:  # a differently laid out command: the slow decode path
            odd = JointState()
            odd.header.stamp = step['rotors/thrust_cmd'].header.stamp
            odd.name = ['rotor_2', 'rotor_1', 'rotor_3', 'rotor_4']
            odd.effort = [1.0, 2.0, 3.0, 4.0]
            msgs.append(('rotors/thrust_cmd', int(t * 1e9) + 1, odd))
    write_bag(tmp_path / 'bag', msgs, namespace='ns')
    a, b = load_run(tmp_path / 'bag', reader='anyreader'), load_run(tmp_path / 'bag')
    assert (a.counts, a.types, a.fault_schedule, a.diagnostics) == (
        b.counts,
        b.types,
        b.fault_schedule,
        b.diagnostics,
    )
    assert set(a.series) == set(b.series) and len(a.series) >= 10
    for k, sa in a.series.items():
        sb = b.series[k]
        assert np.array_equal(sa.t, sb.t) and np.array_equal(sa.log_t, sb.log_t), k
        assert sa.fields.keys() == sb.fields.keys()
        for f in sa.fields:
            assert np.array_equal(sa.fields[f], sb.fields[f], equal_nan=True), (k, f)
