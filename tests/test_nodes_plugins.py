"""The controller node with another registered core (``-p controller:=pid``, ``:=oracle``): it
answers the lockstep protocol (one command per sample, stamped with it; a re-sent sample answered
again, identically, without stepping the core), its commands are the core's own, it publishes the
telemetry its core gives and has no publisher for the rest, the oracle takes ``fault/lambda``, and
a bad name or parameter is a one-line error. In-process, on a private ROS domain."""

from __future__ import annotations

from helpers import P, make_executor, quat_about, spin_until
import numpy as np
import pytest

from quad_ftc_common import qos
from quad_ftc_common.conversions import imu_checked
from quad_ftc_common.params import ParamError
from quad_ftc_control import registry
from quad_ftc_control.controller import QUATERNION_NORM_TOLERANCE

pytestmark = pytest.mark.node

# (sec, nanosec, q_wxyz, omega): four samples 2 ms apart, the third sent twice (the re-send with
# other numbers: a lockstep re-send is answered by stamp alone)
SAMPLES = [
    (1, 0, quat_about([1, 0.2, 0], 8.0), [0.1, 0.0, -0.05]),
    (1, 2_000_000, quat_about([1, 0.2, 0], 7.5), [0.2, -0.1, 0.0]),
    (1, 4_000_000, quat_about([1, 0.3, 0.1], 7.0), [0.25, -0.1, 0.02]),
    (1, 4_000_000, quat_about([0, 1, 0], 30.0), [2.0, 2.0, 2.0]),
    (1, 6_000_000, quat_about([1, 0.3, 0.1], 6.4), [0.3, -0.05, 0.03]),
]
TRUE_LAMBDA = [1.0, 1.0, 0.5, 1.0]


def imu_msg(sec, nanosec, q_wxyz, omega):
    from sensor_msgs.msg import Imu

    m = Imu()
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
    m.header.frame_id = 'base_link'
    m.orientation.w, m.orientation.x, m.orientation.y, m.orientation.z = q_wxyz
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = omega
    return m


def expected(name: str, true_lambda=None):
    """The commands and torques of the registered core on SAMPLES, with the node's conversion;
    a repeated stamp answered with the previous output."""
    core = registry.resolve(name).build()
    if true_lambda is not None:
        core.set_true_lambda(true_lambda)
    outs = []
    for s in SAMPLES:
        _, t, q, w = imu_checked(imu_msg(*s), QUATERNION_NORM_TOLERANCE, 1000.0)
        outs.append(core.update(t, q, w))
    return outs


def fly_node(ros_context, name: str, true_lambda=None):
    """Start the node with ``controller:=name``, send SAMPLES one at a time (each after the
    previous answer), and return (commands, {telemetry topic: messages}, node counters,
    {topic: publisher count})."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from quad_ftc_control.controller_node import ControllerNode

    ctl = ControllerNode(context=ros_context, parameter_overrides=[P('controller', name)])
    probe = Node('probe', context=ros_context)
    cmds = []
    heard = {t: [] for t in ('control/torque_cmd', 'control/sliding_surface', 'observer/scaling')}
    qos.subscription(probe, 'rotors/thrust_cmd', cmds.append)
    for topic, sink in heard.items():
        qos.subscription(probe, topic, sink.append)
    imu_pub = qos.publisher(probe, 'imu')
    lambda_pub = qos.publisher(probe, 'fault/lambda')
    ex = make_executor(ros_context, ctl, probe)
    try:
        assert spin_until(ex, lambda: imu_pub.get_subscription_count() >= 1, 5.0)
        # the node publishes telemetry only once someone listens (qos.ListenerCheck)
        assert spin_until(ex, lambda: ctl._pub_torque.get_subscription_count() >= 1, 5.0)
        if true_lambda is not None:
            assert spin_until(ex, lambda: lambda_pub.get_subscription_count() >= 1, 5.0)
            msg = JointState(name=[f'rotor_{i}' for i in range(1, 5)], position=true_lambda)
            lambda_pub.publish(msg)
            assert spin_until(ex, lambda: ctl._true_lambda == true_lambda, 5.0)
        for k, s in enumerate(SAMPLES):
            imu_pub.publish(imu_msg(*s))
            assert spin_until(ex, lambda: len(cmds) >= k + 1, 5.0), f'no answer to sample {k}'
        publishers = {t: probe.count_publishers('/' + t) for t in heard}
        stepped = len(SAMPLES) - 1  # telemetry goes out for each stepped sample, not a re-send
        spin_until(
            ex, lambda: all(len(heard[t]) >= stepped for t, n in publishers.items() if n), 2.0
        )
        return cmds, heard, dict(ctl.counters), publishers
    finally:
        ex.shutdown()
        ctl.destroy_node()
        probe.destroy_node()


def check_lockstep_answers(cmds, outs):
    assert len(cmds) == len(SAMPLES)
    for cmd, sample, out in zip(cmds, SAMPLES, outs):
        assert (cmd.header.stamp.sec, cmd.header.stamp.nanosec) == sample[:2]
        assert list(cmd.name) == ['rotor_1', 'rotor_2', 'rotor_3', 'rotor_4']
        np.testing.assert_array_equal(np.array(cmd.effort), np.asarray(out.thrust))
    assert list(cmds[3].effort) == list(cmds[2].effort)  # the re-send: the same answer
    # the sample after it is answered as by a core that was not stepped on the re-send
    assert not np.array_equal(outs[4].thrust, outs[2].thrust)


def test_the_node_flies_the_pid_core_by_its_name(ros_context):
    cmds, heard, counters, publishers = fly_node(ros_context, 'pid')
    outs = expected('pid')
    check_lockstep_answers(cmds, outs)
    assert counters == {'answered': 4, 'repeated': 1, 'rejected_imu': 0, 'skipped': 0}
    torques = [[m.vector.x, m.vector.y, m.vector.z] for m in heard['control/torque_cmd']]
    unique = [outs[i].torque.tolist() for i in (0, 1, 2, 4)]
    assert torques == unique  # telemetry once per stepped sample, the core's torque
    # PID gives no sliding surface and no observer: no publisher, nothing heard
    assert publishers == {
        'control/torque_cmd': 1,
        'control/sliding_surface': 0,
        'observer/scaling': 0,
    }
    assert heard['control/sliding_surface'] == [] and heard['observer/scaling'] == []


def test_the_node_gives_the_oracle_the_true_lambda_of_fault_lambda(ros_context):
    cmds, heard, counters, publishers = fly_node(ros_context, 'oracle', TRUE_LAMBDA)
    outs = expected('oracle', TRUE_LAMBDA)
    check_lockstep_answers(cmds, outs)
    assert counters['answered'] == 4 and counters['repeated'] == 1
    # the halved rotor 3 is asked for about twice the thrust of a healthy allocation
    healthy = expected('oracle')
    assert cmds[0].effort[2] > 1.5 * healthy[0].thrust[2]
    assert publishers['control/sliding_surface'] == 1 and publishers['observer/scaling'] == 0
    assert len(heard['control/sliding_surface']) == 4


def test_in_stamped_mode_a_sample_waits_for_the_lambda_in_force_at_its_stamp(ros_context):
    """``true_lambda_stamped`` (the launcher's lockstep setting for the oracle): no answer until a
    fault/lambda stamped at or after the sample has come; the answer uses the one stamped at or
    before it (not the newest), as the core gives it."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from quad_ftc_control.controller_node import ControllerNode

    overrides = [P('controller', 'oracle'), P('true_lambda_stamped', True)]
    ctl = ControllerNode(context=ros_context, parameter_overrides=overrides)
    probe = Node('probe', context=ros_context)
    cmds = []
    qos.subscription(probe, 'rotors/thrust_cmd', cmds.append)
    imu_pub = qos.publisher(probe, 'imu')
    lambda_pub = qos.publisher(probe, 'fault/lambda')

    def send_lambda(sec, nanosec, lam):
        msg = JointState(name=[f'rotor_{i}' for i in range(1, 5)], position=lam)
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        lambda_pub.publish(msg)

    ex = make_executor(ros_context, ctl, probe)
    try:
        assert spin_until(ex, lambda: imu_pub.get_subscription_count() >= 1, 5.0)
        assert spin_until(ex, lambda: lambda_pub.get_subscription_count() >= 1, 5.0)
        sample = SAMPLES[1]  # t = 1.002 s
        imu_pub.publish(imu_msg(*sample))
        assert not spin_until(ex, lambda: len(cmds) > 0, 0.5)  # held: no lambda known at 1.002
        send_lambda(1, 0, TRUE_LAMBDA)  # in force from 1.000 s
        assert not spin_until(ex, lambda: len(cmds) > 0, 0.5)  # still: one of 1.002 may come
        send_lambda(1, 4_000_000, [0.3, 0.3, 0.3, 0.3])  # from 1.004 s: the sample is known now
        assert spin_until(ex, lambda: len(cmds) == 1, 5.0)
        assert (cmds[0].header.stamp.sec, cmds[0].header.stamp.nanosec) == sample[:2]
        core = registry.resolve('oracle').build()
        core.set_true_lambda(TRUE_LAMBDA)
        _, t, q, w = imu_checked(imu_msg(*sample), QUATERNION_NORM_TOLERANCE, 1000.0)
        np.testing.assert_array_equal(np.array(cmds[0].effort), core.update(t, q, w).thrust)
        assert ctl.true_lambda_late == 0
    finally:
        ex.shutdown()
        ctl.destroy_node()
        probe.destroy_node()


def test_a_bad_name_or_bad_core_parameters_stop_the_node_with_one_line(ros_context):
    from quad_ftc_control.controller_node import ControllerNode

    cases = [
        ([P('controller', 'pdi')], "controller: unknown controller 'pdi'; registered: iifc, "),
        (
            [P('controller', 'pid'), P('k_s', [1.0, 1.0, 1.0])],
            "controller: unknown parameter(s) ['k_s']; accepted: [",
        ),
        ([P('controller', 'pid'), P('yaw_weight', 0.0)], 'pid: yaw_weight=0.0 is invalid'),
        ([P('controller', 'indi'), P('filter_cutoff_hz', 300.0)], 'indi: filter_cutoff_hz='),
    ]
    for overrides, needle in cases:
        with pytest.raises(ParamError) as err:
            ControllerNode(context=ros_context, parameter_overrides=overrides)
        message = str(err.value)
        assert needle in message and '\n' not in message, message
    with pytest.raises(ParamError) as err:
        ControllerNode(context=ros_context, parameter_overrides=cases[1][0])
    assert "'rate_p'" in str(err.value) and "'frame_id'" in str(err.value)
