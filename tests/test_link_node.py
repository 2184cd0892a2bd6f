"""The link node (quad_ftc_experiment.nodes.link) in process: it relays imu and rotors/thrust_cmd
between the plant's and the controller's prefixes with the configured delay and loss (the lost
messages the very ones its seeded model loses), records each message on link/events and its
counters on diagnostics, refuses to start without impairment, and a lockstep plant recovers a lost
command by re-sending its sample after ``lockstep_resend_s``; with the shipped controller node
behind a link lossy both ways the lockstep flight is the headless one, bit for bit."""

from __future__ import annotations

import math
import os
import threading
import time

from helpers import HOVER, ROTORS, P, make_executor, spin_until
import numpy as np
import pytest

pytestmark = pytest.mark.node

CONTROLLER_PREFIX = 'link/controller'


def control_profile(name: str, reliable: bool):
    """The table's QoS of a control topic, reliable or best effort."""
    import dataclasses

    from quad_ftc_common import qos, topics

    return qos.profile(dataclasses.replace(topics.spec(name).qos, reliable=reliable))


class ControllerSide:
    """Stand-in controller under the controller prefix: answers each imu with hover thrusts and
    the imu's stamp, and keeps what it received."""

    def __init__(self, context, namespace: str, reliable: bool = True):
        from rclpy.node import Node
        from sensor_msgs.msg import Imu, JointState

        self.node = Node('ctrl_side', namespace=namespace, context=context)
        self.imu = []
        self.pub = self.node.create_publisher(
            JointState, 'rotors/thrust_cmd', control_profile('rotors/thrust_cmd', reliable)
        )
        self.sub = self.node.create_subscription(
            Imu, 'imu', self._on_imu, control_profile('imu', reliable)
        )

    def _on_imu(self, msg):
        from sensor_msgs.msg import JointState

        self.imu.append((time.monotonic(), msg))
        cmd = JointState()
        cmd.header.stamp = msg.header.stamp
        cmd.name = list(ROTORS)
        cmd.effort = [HOVER] * 4
        self.pub.publish(cmd)


class PlantSide:
    """Stand-in plant: publishes imu samples, keeps the commands and the link's records."""

    def __init__(self, context, namespace: str, reliable: bool = True):
        from rclpy.node import Node
        from sensor_msgs.msg import Imu, JointState

        from quad_ftc_common import qos

        self.node = Node('plant_side', namespace=namespace, context=context)
        self.cmds, self.events, self.diagnostics = [], [], []
        self.pub = self.node.create_publisher(Imu, 'imu', control_profile('imu', reliable))
        self.node.create_subscription(
            JointState,
            'rotors/thrust_cmd',
            self._on_cmd,
            control_profile('rotors/thrust_cmd', reliable),
        )
        qos.subscription(self.node, 'link/events', self.events.append)
        qos.subscription(self.node, 'diagnostics', self.diagnostics.append)

    def _on_cmd(self, msg):
        self.cmds.append((time.monotonic(), msg))

    def publish(self, k: int) -> float:
        from quad_ftc_common import conversions as conv

        msg = conv.make_imu('base_link', [0.0] * 3, [0.0] * 3)
        conv.fill_imu(msg, k * 2_000_000, [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        self.pub.publish(msg)
        return time.monotonic()


def link_node(context, namespace: str, **params):
    from quad_ftc_experiment.nodes.link import LinkNode

    return LinkNode(
        namespace=namespace,
        context=context,
        parameter_overrides=[P(k, v) for k, v in params.items()],
    )


def matched(link) -> bool:
    """Both relays' endpoints matched with a peer."""
    return all(
        r.pub.get_subscription_count() >= 1
        and r.sub is not None  # the plant's side: subscribed once the controller's listens
        and r.sub.get_publisher_count() >= 1
        for r in link.relays
    )


def spin_link(link, executor, predicate, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return bool(predicate())
        link.spin_once(executor)
    return True


def relay_thread(link, executor):
    """A thread (not started) running the link node's loop on ``executor`` until the event
    returned with it is set."""
    stop = threading.Event()

    def loop():
        while not stop.is_set():
            link.spin_once(executor)

    return threading.Thread(target=loop, daemon=True), stop


def event_table(events, topic: str) -> dict:
    """{seq: (stamp_ns, delay, drawn_delay, received)} of the link events of ``topic``."""
    from quad_ftc_common.conversions import ns_from_stamp

    out = {}
    for e in events:
        if e.header.frame_id == topic:
            assert list(e.name) == ['delay', 'drawn_delay', 'received', 'seq']
            delay, drawn, received, seq = e.position
            out[int(seq)] = (ns_from_stamp(e.header.stamp), delay, drawn, received)
    return out


@pytest.fixture
def rig(ros_context):
    """A plant side, a controller side and a link node factory in one namespace; all destroyed
    after the test."""
    ns = '/lnk'
    made = {}
    nodes = []

    def start(**params):
        reliable = params.get('control_qos', 'reliable') == 'reliable'
        made['plant'] = PlantSide(ros_context, ns, reliable)
        made['ctrl'] = ControllerSide(ros_context, f'{ns}/{CONTROLLER_PREFIX}', reliable)
        nodes.extend([made['plant'].node, made['ctrl'].node])
        link = link_node(ros_context, ns, **params)
        nodes.append(link)
        ex = make_executor(ros_context, *nodes)
        made['executor'] = ex
        assert spin_link(link, ex, lambda: matched(link), 10.0), 'link endpoints never matched'
        spin_link(link, ex, lambda: False, 0.3)  # the peers' own matching of our endpoints
        return link, ex

    yield made, start
    if 'executor' in made:
        made['executor'].shutdown()
    for node in reversed(nodes):
        node.destroy_node()


def test_both_directions_are_delayed_and_every_message_is_recorded(rig):
    made, start = rig
    # diagnostics only when asked for below (not every second meanwhile)
    link, ex = start(
        **{'imu.delay_s': 0.020, 'thrust_cmd.delay_s': 0.010, 'diagnostics_period_s': 1e3}
    )
    plant = made['plant']
    sent = {}
    for k in range(10):
        sent[k] = plant.publish(k)
        assert spin_link(link, ex, lambda k=k: len(plant.cmds) > k, 5.0), k
    # each round trip waited at least both delays (the relay never releases early); the upper
    # bound leaves a loaded machine's scheduling room
    rtt = [plant.cmds[k][0] - sent[k] for k in range(10)]
    assert min(rtt) >= 0.030 and np.median(rtt) < 0.030 + 0.1, rtt
    stamps = [c.header.stamp.nanosec for _t, c in plant.cmds]
    assert stamps == [k * 2_000_000 for k in range(10)]  # in order, stamps unchanged
    assert spin_link(link, ex, lambda: len(plant.events) >= 20, 5.0)
    for topic, delay in (('imu', 0.020), ('rotors/thrust_cmd', 0.010)):
        table = event_table(plant.events, topic)
        assert sorted(table) == list(range(10))
        for seq, (stamp_ns, actual, drawn, _received) in table.items():
            assert stamp_ns == seq * 2_000_000
            assert drawn == pytest.approx(delay, abs=1e-9)  # no jitter configured
            assert actual >= drawn - 1e-9  # released at or after the drawn arrival
    link.publish_diagnostics()
    assert spin_link(link, ex, lambda: plant.diagnostics, 5.0)
    last = plant.diagnostics[-1].status
    statuses = {s.name: {kv.key: kv.value for kv in s.values} for s in last}
    imu = statuses['link: link imu']
    assert (imu['sent'], imu['delivered'], imu['lost'], imu['released']) == ('10', '10', '0', '10')
    assert float(imu['mean_delay_s']) >= 0.020
    assert statuses['link: link rotors/thrust_cmd']['released'] == '10'


def test_lost_messages_are_the_ones_the_seeded_model_loses(rig):
    from quad_ftc_common.link import LinkDirection, LinkParams, direction_seeds

    made, start = rig
    seed, n = 11, 40
    link, ex = start(**{'imu.loss_model': 'bernoulli', 'imu.loss_prob': 0.3, 'seed': seed})
    plant, ctrl = made['plant'], made['ctrl']
    params = LinkParams(loss_model='bernoulli', loss_prob=0.3)
    model = LinkDirection(params, direction_seeds(seed)[0])
    expected_lost = {k for k in range(n) if model.transmit(float(k)) is None}
    assert 0 < len(expected_lost) < n
    for k in range(n):
        plant.publish(k)
        spin_link(link, ex, lambda k=k: link.relays[0].link.counters['sent'] > k, 5.0)
    delivered = n - len(expected_lost)
    assert spin_link(link, ex, lambda: len(plant.cmds) >= delivered, 5.0)
    spin_link(link, ex, lambda: False, 0.2)  # nothing more comes
    got = {m.header.stamp.nanosec // 2_000_000 for _t, m in ctrl.imu}
    assert got == set(range(n)) - expected_lost and len(ctrl.imu) == delivered
    assert spin_link(link, ex, lambda: len(event_table(plant.events, 'imu')) >= n, 5.0)
    table = event_table(plant.events, 'imu')
    assert {s for s, (_ns, d, _dr, _r) in table.items() if math.isnan(d)} == expected_lost
    assert link.relays[0].link.counters['lost'] == len(expected_lost)


def test_best_effort_control_qos_applies_to_the_relayed_topics(rig):
    from rclpy.qos import ReliabilityPolicy

    made, start = rig
    # best-effort peers: a best-effort writer matches only best-effort readers
    link, ex = start(**{'imu.delay_s': 0.001, 'control_qos': 'best_effort'})
    for relay in link.relays:
        assert relay.pub.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
        assert relay.sub.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
    assert link.events.qos_profile.reliability == ReliabilityPolicy.RELIABLE  # the table's
    plant = made['plant']
    for k in range(5):
        plant.publish(k)
        assert spin_link(link, ex, lambda k=k: len(plant.cmds) > k, 5.0), k


def test_no_impairment_refuses_to_start_unless_asked_to_relay(ros_context):
    from quad_ftc_common.node_main import StartupError, construct_node
    from quad_ftc_common.params import ParamError

    with pytest.raises(StartupError, match='no impairment in either direction'):
        construct_node(lambda: link_node(ros_context, '/lnk0'))
    node = link_node(ros_context, '/lnk0', relay_unimpaired=True)
    try:
        assert [r.immediate for r in node.relays] == [True, True]
        targets = [r.target for r in node.relays]
        assert targets == ['/lnk0/link/controller/imu', '/lnk0/rotors/thrust_cmd']
    finally:
        node.destroy_node()
    bad = [
        ({'imu.delay_s': -0.001}, r'link: imu\.delay_s=-0\.001 is invalid'),
        ({'thrust_cmd.loss_prob': 1.2}, r'link: thrust_cmd\.loss_prob=1\.2 is invalid'),
        ({'imu.delay': 0.1}, r"link: unknown parameter\(s\) \['imu\.delay'\]"),
        ({'control_qos': 'fast'}, r"link: control_qos='fast' is invalid"),
        ({'controller_prefix': ''}, r"link: controller_prefix='' is invalid; .*plant_prefix"),
        ({'plant_prefix': 'a//b'}, r"link: plant_prefix='a//b' is invalid"),
    ]
    for params, match in bad:
        with pytest.raises(ParamError, match=match):
            construct_node(lambda params=params: link_node(ros_context, '/lnk0', **params))


def test_a_lost_command_is_recovered_by_the_plants_resend_after_its_period(ros_context):
    from quad_ftc_common.link import LinkDirection, LinkParams, direction_seeds
    from quad_ftc_sim.plant_node import PlantNode

    ns, resend_s, steps, seed = '/lnk_rs', 0.25, 30, 5
    loss = {'loss_model': 'bernoulli', 'loss_prob': 0.1}
    model = LinkDirection(LinkParams(**loss), direction_seeds(seed)[1])
    # the commands of the run, in order, are the 30 answers plus one repeat per loss
    lost, k = 0, 0
    while k < steps:
        if model.transmit(0.0) is None:
            lost += 1
        else:
            k += 1
    assert lost >= 1  # this seed loses commands within the run
    plant = PlantNode(
        namespace=ns,
        context=ros_context,
        parameter_overrides=[
            P('wait_for_fault_schedule', False),
            P('lockstep_resend_s', resend_s),
            P('lockstep_timeout_s', 10.0),
            P('progress_period', 0.0),
        ],
    )
    ctrl = ControllerSide(ros_context, f'{ns}/{CONTROLLER_PREFIX}')
    link = link_node(ros_context, ns, seed=seed, **{f'thrust_cmd.{k}': v for k, v in loss.items()})
    events = []
    from quad_ftc_common import qos

    qos.subscription(plant, 'link/events', events.append)
    link_ex = make_executor(ros_context, link)
    plant_ex = make_executor(ros_context, plant, ctrl.node)
    thread, stop = relay_thread(link, link_ex)
    try:
        assert spin_link(link, link_ex, lambda: matched(link), 10.0)
        spin_until(plant_ex, lambda: ctrl.sub.get_publisher_count() >= 1, 10.0)
        thread.start()
        spin_until(plant_ex, lambda: False, 0.3)
        plant.wait_for_peers(plant_ex, timeout=10.0)
        t0 = time.monotonic()
        plant.run_lockstep(plant_ex, max_steps=steps)
        wall = time.monotonic() - t0
        commands = steps + lost

        def all_in():
            return len(event_table(events, 'rotors/thrust_cmd')) >= commands

        spin_until(plant_ex, all_in, 5.0)
    finally:
        stop.set()
        thread.join(timeout=5.0)
        link_ex.shutdown()
        plant_ex.shutdown()
        for node in (link, ctrl.node, plant):
            node.destroy_node()
    assert plant.steps == steps
    assert link.relays[1].link.counters['lost'] == lost
    assert plant.counters['imu_resent'] == lost  # one re-send per lost command, no other
    assert wall >= lost * resend_s
    # each loss cost one re-send period: from the lost answer to the answer to the re-sent sample
    table = event_table(events, 'rotors/thrust_cmd')
    for seq, (stamp_ns, delay, _drawn, received) in table.items():
        if math.isnan(delay):
            nxt = table[seq + 1]
            assert nxt[0] == stamp_ns and not math.isnan(nxt[1])  # the same sample, answered again
            assert resend_s - 0.05 < nxt[3] - received < resend_s + 0.25, (seq, nxt[3] - received)


def test_the_executable_reads_nested_direction_parameters_and_names_a_bad_one(
    tmp_path, ros_domain
):
    import subprocess

    from helpers import ros_env

    from quad_ftc_experiment.config import paths

    params = tmp_path / 'link.yaml'
    params.write_text(
        'link:\n  ros__parameters:\n    seed: 3\n'
        '    imu: {delay_s: 0.005, jitter_s: 0.001}\n'
        '    thrust_cmd: {loss_model: bernoulli, loss_prob: 1.5}\n'
    )
    exe = paths.executable('quad_ftc_experiment', 'link_node')
    proc = subprocess.run(
        [str(exe), '--ros-args', '--params-file', str(params)],
        capture_output=True,
        text=True,
        timeout=60,
        env=ros_env(ros_domain),
    )
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = [ln for ln in proc.stderr.splitlines() if 'error' in ln]
    assert lines == [
        'link_node: error: link: thrust_cmd.loss_prob=1.5 is invalid; accepted: a probability '
        'in [0, 1]'
    ]


def test_lockstep_through_a_lossy_link_flies_the_headless_flight_bit_for_bit(ros_context):
    """The plant node, the shipped controller node and the link node losing both ways: every loss
    is recovered by a re-send (the controller answers a repeated stamp without stepping), and the
    plant's state after the run is the headless lockstep loop's, bit for bit."""
    from quad_ftc_control import registry
    from quad_ftc_control.controller_node import ControllerNode
    from quad_ftc_control.params import ControllerParams
    from quad_ftc_sim.closed_loop import run_closed_loop
    from quad_ftc_sim.plant import Plant, PlantParams

    ns, steps, q0 = '/lnk_eq', 100, [0.9990482215818578, 0.043619387365336, 0.0, 0.0]
    plant = plant_node(ros_context, ns, q0)
    ctl = ControllerNode(namespace=f'{ns}/{CONTROLLER_PREFIX}', context=ros_context)
    lossy = {'loss_model': 'bernoulli', 'loss_prob': 0.1}
    link = link_node(
        ros_context,
        ns,
        seed=2,
        **{f'{d}.{k}': v for d in ('imu', 'thrust_cmd') for k, v in lossy.items()},
    )
    link_ex, plant_ex = make_executor(ros_context, link), make_executor(ros_context, plant, ctl)
    thread, stop = relay_thread(link, link_ex)
    try:
        assert spin_link(link, link_ex, lambda: matched(link), 10.0)
        thread.start()
        spin_until(plant_ex, lambda: False, 0.3)
        plant.wait_for_peers(plant_ex, timeout=10.0)
        plant.run_lockstep(plant_ex, max_steps=steps)
    finally:
        stop.set()
        thread.join(timeout=5.0)
        link_ex.shutdown()
        plant_ex.shutdown()
        for node in (link, ctl, plant):
            node.destroy_node()
    lost = [r.link.counters['lost'] for r in link.relays]
    assert min(lost) >= 1  # both directions lost messages
    assert plant.counters['imu_resent'] == sum(lost)
    headless = Plant(PlantParams(initial_attitude_wxyz=q0))
    core = registry.resolve('iifc').build(ControllerParams())
    flight = run_closed_loop(headless, core, steps / 500.0, 500.0)
    np.testing.assert_array_equal(plant.plant.true_state, headless.true_state)
    assert len(flight['t']) == steps + 1


def test_a_controller_node_of_your_own_runs_across_a_lossy_link_unchanged(ros_context, ros_domain):
    """The example controller of examples/my_controller (rclpy and the messages only, nothing of
    the rig's), a process of its own in the link's controller namespace (``-r __ns:=...``),
    across a link losing both ways: every loss recovered by a re-send, and the plant's state is
    the headless loop's with the same constant hover command, bit for bit."""
    import signal
    import subprocess
    import sys

    from helpers import ROOT, ros_env

    from quad_ftc_sim.closed_loop import run_closed_loop
    from quad_ftc_sim.plant import Plant, PlantParams

    ns, steps, q0 = '/lnk_own', 100, [0.9990482215818578, 0.043619387365336, 0.0, 0.0]
    example = ROOT / 'examples' / 'my_controller' / 'my_controller' / 'hover_node.py'
    proc = subprocess.Popen(
        [sys.executable, str(example), '--ros-args', '-r', f'__ns:={ns}/{CONTROLLER_PREFIX}'],
        env=ros_env(ros_domain),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    plant = plant_node(ros_context, ns, q0)
    lossy = {'loss_model': 'bernoulli', 'loss_prob': 0.1}
    link = link_node(
        ros_context,
        ns,
        seed=5,
        **{f'{d}.{k}': v for d in ('imu', 'thrust_cmd') for k, v in lossy.items()},
    )
    link_ex, plant_ex = make_executor(ros_context, link), make_executor(ros_context, plant)
    thread, stop = relay_thread(link, link_ex)
    try:
        assert spin_link(link, link_ex, lambda: matched(link), 30.0), 'the example never matched'
        thread.start()
        spin_until(plant_ex, lambda: False, 0.3)
        plant.wait_for_peers(plant_ex, timeout=10.0)
        plant.run_lockstep(plant_ex, max_steps=steps)
    finally:
        stop.set()
        thread.join(timeout=5.0)
        os.killpg(proc.pid, signal.SIGTERM)
        _out, err = proc.communicate(timeout=20)
        link_ex.shutdown()
        plant_ex.shutdown()
        for node in (link, plant):
            node.destroy_node()
    assert proc.returncode == 0 and 'Traceback' not in err, err
    lost = [r.link.counters['lost'] for r in link.relays]
    assert min(lost) >= 1 and plant.counters['imu_resent'] == sum(lost)
    headless = Plant(PlantParams(initial_attitude_wxyz=q0))
    run_closed_loop(headless, ConstantHover(), steps / 500.0, 500.0)
    np.testing.assert_array_equal(plant.plant.true_state, headless.true_state)


class ConstantHover:
    """The example controller's law as a core: the hover thrust on every rotor, always."""

    def update(self, t, q_wxyz, omega):
        from collections import namedtuple

        return namedtuple('Output', ['t', 'thrust'])(t, np.full(4, 14.715 / 4.0))  # its default


def plant_node(context, namespace: str, q0):
    from quad_ftc_sim.plant_node import PlantNode

    return PlantNode(
        namespace=namespace,
        context=context,
        parameter_overrides=[
            P('wait_for_fault_schedule', False),
            P('lockstep_resend_s', 0.1),
            P('progress_period', 0.0),
            P('initial_attitude_wxyz', q0),
        ],
    )


def test_the_executable_relays_on_its_wait_set_path_and_ends_on_sigterm(ros_context, ros_domain):
    import signal
    import subprocess

    from helpers import ros_env

    from quad_ftc_experiment.config import paths

    ns = '/lnk_exe'
    plant = PlantSide(ros_context, ns)
    ctrl = ControllerSide(ros_context, f'{ns}/{CONTROLLER_PREFIX}')
    exe = paths.executable('quad_ftc_experiment', 'link_node')
    proc = subprocess.Popen(
        [str(exe), '--ros-args', '-r', f'__ns:={ns}', '-p', 'imu.delay_s:=0.02'],
        env=ros_env(ros_domain),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    ex = make_executor(ros_context, plant.node, ctrl.node)
    try:
        assert spin_until(
            ex,
            lambda: (
                plant.pub.get_subscription_count() >= 1 and ctrl.pub.get_subscription_count() >= 1
            ),
            30.0,
        ), 'the link node never matched'
        spin_until(ex, lambda: False, 0.5)
        for k in range(5):
            sent = plant.publish(k)
            assert spin_until(ex, lambda k=k: len(plant.cmds) > k, 10.0), k
            assert plant.cmds[k][0] - sent >= 0.02
        assert spin_until(ex, lambda: len(plant.events) >= 10, 5.0)
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            _out, err = proc.communicate(timeout=20)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        ex.shutdown()
        plant.node.destroy_node()
        ctrl.node.destroy_node()
    assert proc.returncode == 0, err[-2000:]
    assert 'Traceback' not in err
