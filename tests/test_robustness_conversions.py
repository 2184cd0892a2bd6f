"""Issue 6, point 7: property-based tests (hypothesis) of the message conversions of the three packages.

Every message built by a ``ros_conv`` goes through rclpy's CDR serialisation and back, so what
is checked is what a subscriber receives. No rclpy.init needed.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

NS = 1_000_000_000
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
bounded = st.floats(-1e6, 1e6, allow_nan=False)
stamps_ns = st.integers(0, (2**31 - 1) * NS + NS - 1)           # builtin_interfaces/Time, sec >= 0
quat = st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(lambda v: sum(x * x for x in v) > 1e-6)
ROTORS = ['rotor_1', 'rotor_2', 'rotor_3', 'rotor_4']
# derandomize: CI runs the same examples every time (a property failure is then reproducible)
SETTINGS = settings(max_examples=100, deadline=None, derandomize=True)


def wire(msg):
    """The message as a subscriber gets it (CDR round trip)."""
    from rclpy.serialization import deserialize_message, serialize_message
    return deserialize_message(serialize_message(msg), type(msg))


def unit(v):
    n = math.sqrt(sum(x * x for x in v))
    return [x / n for x in v]


def imu(q_wxyz, omega, ns=NS):
    from sensor_msgs.msg import Imu
    m = Imu()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, NS)
    m.orientation.w, m.orientation.x, m.orientation.y, m.orientation.z = q_wxyz
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = omega
    return m


# ----- quaternion order and stamps (the three packages agree) --------------------------------------
@SETTINGS
@given(q=st.lists(finite, min_size=4, max_size=4))
def test_quaternion_wxyz_round_trip_is_exact_and_xyzw_on_the_wire(q):
    from quad_ftc_control import ros_conv as ctl
    from quad_ftc_sim import ros_conv as sim
    for mod in (ctl, sim):
        msg = wire(mod.quat_msg_from_wxyz(q))
        assert [msg.x, msg.y, msg.z, msg.w] == [q[1], q[2], q[3], q[0]]
        assert mod.quat_wxyz_from_msg(msg).tolist() == q


@SETTINGS
@given(ns=stamps_ns)
def test_stamp_conversions_are_exact_integer_nanoseconds(ns):
    from quad_ftc_control import ros_conv as ctl
    from quad_ftc_fault import ros_conv as fault
    from quad_ftc_sim import ros_conv as sim
    stamp = wire(sim.stamp_from_ns(ns))
    assert 0 <= stamp.nanosec < NS
    for mod in (ctl, sim, fault):
        assert mod.ns_from_stamp(stamp) == ns
        assert mod.sec_from_stamp(stamp) == stamp.sec + stamp.nanosec * 1e-9
    # ns * 1e-9 and back: two float64 roundings (and 1e-9 is not exact), <= 3 ulp relative
    assert abs(sim.ns_from_sec(ns * 1e-9) - ns) <= max(1, ns * 4e-16)


# ----- controller input: imu_checked ----------------------------------------------------------------
@SETTINGS
@given(q=quat, scale=st.floats(1 - 9.99e-4, 1 + 9.99e-4), w=st.lists(st.floats(-1000, 1000), min_size=3, max_size=3),
       ns=stamps_ns)
def test_imu_inside_the_norm_tolerance_is_normalised_and_kept(q, scale, w, ns):
    from quad_ftc_control import ros_conv
    qs = [x * scale for x in unit(q)]
    got_ns, t, q_out, w_out = ros_conv.imu_checked(wire(imu(qs, w, ns)), 1e-3, 1000.0)
    assert got_ns == ns and t == ros_conv.sec_from_stamp(wire(imu(qs, w, ns)).header.stamp)
    assert abs(math.sqrt(sum(x * x for x in q_out)) - 1.0) < 1e-15
    np.testing.assert_allclose(q_out, unit(q), rtol=0, atol=1e-15)   # same direction
    assert w_out == w


@SETTINGS
@given(q=quat, scale=st.one_of(st.floats(0.0, 1 - 1.001e-3), st.floats(1 + 1.001e-3, 1e150)))
def test_imu_outside_the_norm_tolerance_is_rejected(q, scale):
    from quad_ftc_control import ros_conv
    with pytest.raises(ros_conv.InputRejected) as exc:
        ros_conv.imu_checked(imu([x * scale for x in unit(q)], [0.0, 0.0, 0.0]), 1e-3, 1000.0)
    assert exc.value.reason == 'quaternion_norm'


@SETTINGS
@given(values=st.lists(finite, min_size=7, max_size=7), where=st.integers(0, 6),
       bad=st.sampled_from([math.nan, math.inf, -math.inf]))
def test_imu_with_any_non_finite_field_is_rejected_and_rates_are_bounded(values, where, bad):
    from quad_ftc_control import ros_conv
    v = list(values)
    v[where] = bad
    with pytest.raises(ros_conv.InputRejected) as exc:
        ros_conv.imu_checked(imu(v[:4], v[4:]), 1e-3, 1000.0)
    assert exc.value.reason == 'non_finite'
    w = values[4:]
    try:
        ros_conv.imu_checked(imu([1.0, 0.0, 0.0, 0.0], w), 1e-3, 1000.0)
        assert max(abs(x) for x in w) <= 1000.0
    except ros_conv.InputRejected as e:
        assert e.reason == 'rate_range' and max(abs(x) for x in w) > 1000.0


@SETTINGS
@given(sec=st.integers(-2**31, 2**31 - 1), nanosec=st.integers(0, 2**32 - 1))
def test_imu_stamp_must_be_a_valid_time(sec, nanosec):
    from quad_ftc_control import ros_conv
    m = imu([1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
    try:
        ns, _, _, _ = ros_conv.imu_checked(m, 1e-3, 1000.0)
        assert sec >= 0 and nanosec < NS and ns == sec * NS + nanosec
    except ros_conv.InputRejected as e:
        assert e.reason == 'bad_stamp' and (sec < 0 or nanosec >= NS)


# ----- controller output ----------------------------------------------------------------------------
@SETTINGS
@given(ns=stamps_ns, f=st.lists(bounded, min_size=4, max_size=4), v=st.lists(bounded, min_size=3, max_size=3),
       q=st.lists(bounded, min_size=4, max_size=4))
def test_controller_output_messages_carry_values_and_stamp_exactly(ns, f, v, q):
    from quad_ftc_control import ros_conv
    from quad_ftc_sim import ros_conv as sim
    stamp = sim.stamp_from_ns(ns)
    cmd = wire(ros_conv.fill_effort(ros_conv.make_joint_state(), stamp, np.array(f)))
    assert list(cmd.name) == ROTORS and list(cmd.effort) == f and ros_conv.ns_from_stamp(cmd.header.stamp) == ns
    # what the plant reads back from it is the same vector, in rotor order
    assert sim.thrust_from_joint_state(cmd).tolist() == f
    lam = wire(ros_conv.fill_position(ros_conv.make_joint_state(), stamp, f))
    assert list(lam.position) == f and list(lam.effort) == []
    vec = wire(ros_conv.fill_vector3(ros_conv.make_vector3_stamped('base_link'), stamp, v))
    assert [vec.vector.x, vec.vector.y, vec.vector.z] == v and vec.header.frame_id == 'base_link'
    eq = wire(ros_conv.fill_quaternion_wxyz(ros_conv.make_quaternion_stamped('base_link'), stamp, q))
    assert ros_conv.quat_wxyz_from_msg(eq.quaternion).tolist() == q


# ----- plant: thrust_cmd parsing, imu building --------------------------------------------------------
@SETTINGS
@given(f=st.lists(bounded, min_size=4, max_size=4), perm=st.permutations(range(4)), named=st.booleans())
def test_plant_reads_thrust_by_rotor_name_in_any_order(f, perm, named):
    from sensor_msgs.msg import JointState

    from quad_ftc_sim import ros_conv
    m = JointState()
    if named:
        m.name = [ROTORS[i] for i in perm]
        m.effort = [f[i] for i in perm]
    else:
        m.effort = f
    assert ros_conv.thrust_from_joint_state(wire(m)).tolist() == f


@SETTINGS
@given(names=st.lists(st.sampled_from(ROTORS + ['rotor_5', 'a', '']), max_size=6),
       n_effort=st.integers(0, 6))
def test_plant_rejects_malformed_thrust_commands(names, n_effort):
    from sensor_msgs.msg import JointState

    from quad_ftc_sim import ros_conv
    m = JointState()
    m.name = names
    m.effort = [1.0] * n_effort
    valid = n_effort == 4 and (names == [] or sorted(names) == ROTORS)
    try:
        out = ros_conv.thrust_from_joint_state(wire(m))
        assert valid and out.tolist() == [1.0] * 4
    except ValueError:
        assert not valid


@SETTINGS
@given(ns=stamps_ns, q=quat, w=st.lists(bounded, min_size=3, max_size=3),
       var=st.lists(st.floats(0.0, 1.0), min_size=2, max_size=2))
def test_plant_imu_round_trips_through_the_controller_reader(ns, q, w, var):
    from quad_ftc_control import ros_conv as ctl
    from quad_ftc_sim import ros_conv as sim
    qu = unit(q)
    msg = wire(sim.fill_imu(sim.make_imu('base_link', [var[0]] * 3, [var[1]] * 3), ns, qu, w))
    assert msg.linear_acceleration_covariance[0] == -1.0
    assert list(np.reshape(msg.orientation_covariance, (3, 3)).diagonal()) == [var[0]] * 3
    got_ns, _, q_out, w_out = ctl.imu_checked(msg, 1e-3, 1e6)
    assert got_ns == ns and w_out == w
    np.testing.assert_allclose(q_out, qu, rtol=0, atol=4.5e-16)   # a re-normalisation moves the last bits


# ----- fault package ----------------------------------------------------------------------------------
@SETTINGS
@given(ns=stamps_ns, lam=st.lists(st.floats(0.0, 1.0, exclude_min=True), min_size=4, max_size=4))
def test_fault_lambda_and_state_messages(ns, lam):
    from quad_ftc_fault import ros_conv
    from quad_ftc_fault.faults import FaultSchedule
    from quad_ftc_sim import ros_conv as sim
    stamp = sim.stamp_from_ns(ns)
    m = wire(ros_conv.lambda_msg(stamp, lam))
    assert list(m.name) == ROTORS and list(m.position) == lam and ros_conv.ns_from_stamp(m.header.stamp) == ns
    entries = [{'rotor': i + 1, 'pattern': 'loe', 'start': float(i), 'lambda': lam[i]} for i in range(4)]
    sched = FaultSchedule.from_entries(entries)
    state = wire(ros_conv.fault_state_msg(stamp, sched.describe(10.0)))
    assert [s.name for s in state.status] == [f'fault/rotor_{i}' for i in range(1, 5)]
    for s, x in zip(state.status, lam):
        kv = {k.key: k.value for k in s.values}
        assert s.message == 'loe' and float(kv['lambda']) == x and float(kv['lambda_now']) == x
