"""Message <-> plain-number conversions of the rig's topics: the only place that knows ROS layouts.

Quaternion order: the cores use scalar-first ``wxyz`` (the paper's q = [q0, qv]); ROS messages store
``x, y, z, w``. Every function name says which order it takes and returns.

Time: stamps are integer nanoseconds wherever two times are compared (the lockstep match of an IMU
stamp with the stamp of the command answering it is exact). Where a time in seconds is needed,
:func:`sec_from_stamp` / :func:`sec_from_ns` compute it the one way every node and the offline tools
use, ``sec + nanosec * 1e-9``, so an offline re-run sees the very floats the node saw.

The hot paths (the plant's IMU publish, the controller's IMU read and command publish) work on plain
floats; :class:`ImuCdr` and :class:`JointStateCdr` pack a message's bytes into a template serialised
once, which skips rclpy's Python -> C message conversion, and check their layout by a round trip.
"""
from __future__ import annotations

import math
import struct
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion, QuaternionStamped, Vector3Stamped
from sensor_msgs.msg import Imu, JointState

from quad_ftc_common.stamps import NS_PER_S, ns_from_sec, sec_from_ns  # noqa: F401  (re-exported)
from quad_ftc_common.topics import ROTOR_NAMES


# ----- time -------------------------------------------------------------------------------------
def stamp_from_ns(ns: int, msg: Time | None = None) -> Time:
    """builtin_interfaces/Time from integer nanoseconds (``msg`` is filled in place if given)."""
    msg = Time() if msg is None else msg
    msg.sec, msg.nanosec = divmod(int(ns), NS_PER_S)
    return msg


def ns_from_stamp(stamp: Time) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def sec_from_stamp(stamp: Time) -> float:
    """Seconds of a stamp, ``sec + nanosec * 1e-9`` (the rig's one formula, see the module notes)."""
    return stamp.sec + stamp.nanosec * 1e-9


# ----- quaternions ------------------------------------------------------------------------------
def quat_wxyz_from_msg(msg: Quaternion) -> np.ndarray:
    """ROS ``x, y, z, w`` quaternion message -> numpy ``[w, x, y, z]``."""
    return np.array([msg.w, msg.x, msg.y, msg.z], dtype=float)


def quat_msg_from_wxyz(q_wxyz: Sequence[float], msg: Quaternion | None = None) -> Quaternion:
    """``[w, x, y, z]`` -> ROS quaternion message (``x, y, z, w``)."""
    msg = Quaternion() if msg is None else msg
    msg.w, msg.x, msg.y, msg.z = (float(v) for v in q_wxyz)
    return msg


# ----- imu ------------------------------------------------------------------------------------------
def make_imu(frame_id: str, orientation_var: Sequence[float], gyro_var: Sequence[float]) -> Imu:
    """An Imu message to be re-filled every sample, covariances set per the message convention.

    ``orientation_var`` / ``gyro_var`` are per-axis variances [rad^2], [(rad/s)^2] on the diagonal
    (all zero is, by the convention, "covariance unknown": that is the ideal, noise-free sensor).
    Linear acceleration is not provided: ``linear_acceleration_covariance[0] = -1``.
    """
    msg = Imu()
    msg.header.frame_id = frame_id
    msg.orientation_covariance = np.diag(np.asarray(orientation_var, dtype=float)).ravel()
    msg.angular_velocity_covariance = np.diag(np.asarray(gyro_var, dtype=float)).ravel()
    acc = np.zeros(9)
    acc[0] = -1.0
    msg.linear_acceleration_covariance = acc
    return msg


def fill_imu(msg: Imu, t_ns: int, q_wxyz: Sequence[float], omega: Sequence[float]) -> Imu:
    """Write a sample into ``msg``: stamp, orientation (base_link -> world, wxyz in), body rate [rad/s]."""
    stamp_from_ns(t_ns, msg.header.stamp)
    quat_msg_from_wxyz(q_wxyz, msg.orientation)
    av = msg.angular_velocity
    av.x, av.y, av.z = (float(v) for v in omega)
    return msg


class InputRejected(ValueError):
    """A subscribed message that must not enter a core; ``reason`` is the counter key."""

    def __init__(self, reason: str, text: str):
        super().__init__(text)
        self.reason = reason


# Reasons an IMU sample is rejected (the keys of the controller's per-reason counters).
REJECT_REASONS = ('non_finite', 'quaternion_norm', 'rate_range', 'bad_stamp', 'old_stamp',
                  'future_stamp', 'invalid')


def imu_checked(msg: Imu, norm_tolerance: float,
                max_rate: float) -> tuple[int, float, list[float], list[float]]:
    """sensor_msgs/Imu -> (stamp [ns], t [s], unit q_wxyz (4 floats), omega (3 floats) [rad/s]),
    checked by :func:`imu_values_checked`."""
    st = msg.header.stamp
    o = msg.orientation
    av = msg.angular_velocity
    return imu_values_checked(st.sec, st.nanosec, [o.w, o.x, o.y, o.z], [av.x, av.y, av.z],
                              norm_tolerance, max_rate)


def imu_values_checked(sec: int, nanosec: int, q: list, w: list, norm_tolerance: float,
                       max_rate: float) -> tuple[int, float, list[float], list[float]]:
    """Checks what an IMU sample itself can tell (the stamp order and the clock are the node's
    business) and raises :class:`InputRejected` with the reason: ``bad_stamp`` (nanosec >= 1e9 or a
    negative time), ``non_finite`` (NaN/Inf in orientation or angular_velocity), ``quaternion_norm``
    (|1 - ||q||| > ``norm_tolerance``; within it q is normalised), ``rate_range`` (a component of the
    body rate beyond +/- ``max_rate``: no gyro measures that, and the control law's arithmetic must stay
    far from overflow). Plain floats: this runs once per control step. The offline re-run calls it on
    recorded values, so it sees what the node saw.
    """
    if nanosec >= NS_PER_S or sec < 0:
        raise InputRejected('bad_stamp', f'stamp sec={sec} nanosec={nanosec} is not a valid time')
    isfinite = math.isfinite
    if not (isfinite(q[0]) and isfinite(q[1]) and isfinite(q[2]) and isfinite(q[3])
            and isfinite(w[0]) and isfinite(w[1]) and isfinite(w[2])):
        raise InputRejected('non_finite', f'non-finite value in orientation {q} (wxyz) or angular_velocity {w}')
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not abs(n - 1.0) <= norm_tolerance:
        raise InputRejected('quaternion_norm', f'orientation norm {n:.6g} is outside 1 +/- {norm_tolerance:g}')
    if not (abs(w[0]) <= max_rate and abs(w[1]) <= max_rate and abs(w[2]) <= max_rate):
        raise InputRejected('rate_range', f'angular_velocity {w} exceeds +/- {max_rate:g} rad/s')
    if n != 1.0:
        q = [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
    return sec * NS_PER_S + nanosec, sec + nanosec * 1e-9, q, w


_STAMP = struct.Struct('<iI')
_QUAT_XYZW = struct.Struct('<4d')
_VEC3 = struct.Struct('<3d')
_VEC4 = struct.Struct('<4d')


def cdr_packer(cls, template):
    """``cls(template)`` (ImuCdr, JointStateCdr, OdometryCdr) if its layout check holds, else None
    (the caller then publishes messages)."""
    packer = cls(template)
    return packer if packer.ok else None


class ImuCdr:
    """An Imu sample as CDR bytes, for ``Publisher.publish(bytes)`` on the plant's hot path.

    The constant parts (encapsulation, frame_id, the covariances, the absent linear acceleration)
    are serialised once from ``template`` (a message made by :func:`make_imu`); per sample only the
    stamp, the orientation and the body rate are packed. The layout is checked at construction by a
    round trip through rclpy's deserialiser; ``ok`` is False if it does not hold (then publish
    messages).
    """

    def __init__(self, template: Imu):
        from rclpy.serialization import deserialize_message, serialize_message
        data = serialize_message(template)
        n = len(template.header.frame_id.encode()) + 1                 # string length incl. NUL
        o = 4 + ((12 + n + 7) // 8) * 8                                # orientation: 8-aligned
        w = o + 32 + 72                                                # angular_velocity
        self._head, self._frame = data[:4], data[12:o]
        self._cov_o, self._rest = data[o + 32:w], data[w + 24:]
        probe = self.pack(1_234_567_890_123, [0.5, -0.5, 0.25, -0.625], [0.1, -0.2, 0.3])
        try:
            m = deserialize_message(probe, Imu)
            self.ok = (len(probe) == len(data) and m.header.frame_id == template.header.frame_id
                       and (m.header.stamp.sec, m.header.stamp.nanosec) == (1234, 567_890_123)
                       and [m.orientation.w, m.orientation.x, m.orientation.y, m.orientation.z]
                       == [0.5, -0.5, 0.25, -0.625]
                       and [m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] == [0.1, -0.2, 0.3]
                       and list(m.orientation_covariance) == list(template.orientation_covariance)
                       and list(m.angular_velocity_covariance) == list(template.angular_velocity_covariance)
                       and list(m.linear_acceleration_covariance) == list(template.linear_acceleration_covariance))
        except Exception:  # noqa: BLE001 - any mismatch: not usable
            self.ok = False

    def pack(self, t_ns: int, q_wxyz: Sequence[float], omega: Sequence[float]) -> bytes:
        """CDR of the template with stamp ``t_ns``, orientation ``q_wxyz`` (stored xyzw) and rate."""
        sec, nsec = divmod(int(t_ns), NS_PER_S)
        w, x, y, z = q_wxyz
        return b''.join((self._head, _STAMP.pack(sec, nsec), self._frame, _QUAT_XYZW.pack(x, y, z, w),
                         self._cov_o, _VEC3.pack(*omega), self._rest))


# ----- per-rotor vectors: sensor_msgs/JointState -------------------------------------------------
def make_joint_state(names: Sequence[str] = ROTOR_NAMES) -> JointState:
    """A JointState with the rotor names (or ``names``), to be re-filled every sample."""
    msg = JointState()
    msg.name = list(names)
    return msg


def fill_effort(msg: JointState, stamp: Time, values: Sequence[float]) -> JointState:
    """Per-rotor vector in ``effort`` (thrust [N]); the stamp is copied, not re-derived."""
    msg.header.stamp = stamp
    msg.effort = [float(v) for v in values]
    return msg


def fill_position(msg: JointState, stamp: Time, values: Sequence[float]) -> JointState:
    """Per-rotor (or scalar, name ``r``) vector in ``position`` (lambda, lambda-hat, r: unitless)."""
    msg.header.stamp = stamp
    msg.position = [float(v) for v in values]
    return msg


def fill_rotor_state(msg: JointState, t_ns: int, speed: Sequence[float],
                     thrust: Sequence[float]) -> JointState:
    """rotors/state: velocity = rotor speed [rad/s], effort = actual thrust [N]."""
    stamp_from_ns(t_ns, msg.header.stamp)
    msg.velocity = [float(v) for v in speed]
    msg.effort = [float(v) for v in thrust]
    return msg


class JointStateCdr:
    """A JointState with the rotor names, 4 velocities and 4 efforts as CDR bytes, packed per sample
    into a template serialised once (see :class:`ImuCdr`); ``ok`` False if the layout check fails."""

    _V = (1.0e-300, 2.0e-300, 3.0e-300, 4.0e-300)     # sentinels that locate the arrays
    _E = (5.0e-300, 6.0e-300, 7.0e-300, 8.0e-300)

    def __init__(self, template: JointState):
        from rclpy.serialization import deserialize_message, serialize_message
        msg = JointState()
        msg.header.frame_id = template.header.frame_id
        msg.name = list(template.name)
        msg.velocity, msg.effort = list(self._V), list(self._E)
        data = serialize_message(msg)
        v, e = data.find(_VEC4.pack(*self._V)), data.find(_VEC4.pack(*self._E))
        self.ok = False
        if 8 <= v < e:
            self._head, self._mid, self._tail = data[:4], data[12:v], data[v + 32:e]
            self._end = data[e + 32:]
            probe = self.pack(3_000_000_007, [1.0, 2.0, 3.0, 4.0], [5.0, 6.0, 7.5, 8.0])
            try:
                m = deserialize_message(probe, JointState)
                self.ok = (len(probe) == len(data) and list(m.name) == list(msg.name)
                           and (m.header.stamp.sec, m.header.stamp.nanosec) == (3, 7) and len(m.position) == 0
                           and list(m.velocity) == [1.0, 2.0, 3.0, 4.0] and list(m.effort) == [5.0, 6.0, 7.5, 8.0])
            except Exception:  # noqa: BLE001 - any mismatch: not usable
                self.ok = False

    def pack(self, t_ns: int, velocity: Sequence[float], effort: Sequence[float]) -> bytes:
        sec, nsec = divmod(int(t_ns), NS_PER_S)
        return b''.join((self._head, _STAMP.pack(sec, nsec), self._mid, _VEC4.pack(*velocity), self._tail,
                         _VEC4.pack(*effort), self._end))


_ROTOR_NAME_LIST = list(ROTOR_NAMES)


def thrust_list_from_joint_state(msg: JointState) -> list:
    """rotors/thrust_cmd -> thrust [N] as a list of 4 floats ordered rotor_1..rotor_4.

    The hot path of the plant node: plain floats, no numpy, when the message is in the usual
    layout (four efforts, names absent or exactly rotor_1..rotor_4); anything else goes through
    :func:`thrust_from_joint_state` (any name order, ValueError on a malformed message).
    """
    effort = msg.effort
    names = msg.name
    if len(effort) == 4 and (not names or names == _ROTOR_NAME_LIST):
        return [float(effort[0]), float(effort[1]), float(effort[2]), float(effort[3])]
    return thrust_from_joint_state(msg).tolist()


def thrust_from_joint_state(msg: JointState) -> np.ndarray:
    """rotors/thrust_cmd -> thrust [N] ordered rotor_1..rotor_4.

    Names, when given, must be exactly the four rotor names (any order); without names the
    effort array is taken in rotor order. Raises ValueError on a malformed message.
    """
    effort = np.asarray(msg.effort, dtype=float)
    if effort.shape != (4,):
        raise ValueError(f'thrust_cmd effort has {effort.size} entries, expected 4')
    if len(msg.name) == 0:
        return effort
    names = list(msg.name)
    if sorted(names) != sorted(ROTOR_NAMES) or len(names) != 4:
        raise ValueError(f'thrust_cmd names {names}, expected {list(ROTOR_NAMES)}')
    if names == list(ROTOR_NAMES):
        return effort
    return np.array([effort[names.index(n)] for n in ROTOR_NAMES])


# ----- ground truth: nav_msgs/Odometry ------------------------------------------------------------
def make_odometry(frame_id: str, child_frame_id: str):
    """An Odometry to be re-filled every sample: the true attitude of ``child_frame_id`` in
    ``frame_id`` and its body rate (twist expressed in the child frame, as the message defines it).
    Position and linear velocity stay zero (an attitude-only rig); covariances zero (exact)."""
    from nav_msgs.msg import Odometry
    msg = Odometry()
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    return msg


def fill_odometry(msg, t_ns: int, q_wxyz: Sequence[float], omega: Sequence[float]):
    stamp_from_ns(t_ns, msg.header.stamp)
    quat_msg_from_wxyz(q_wxyz, msg.pose.pose.orientation)
    w = msg.twist.twist.angular
    w.x, w.y, w.z = (float(v) for v in omega)
    return msg


class OdometryCdr:
    """A ground-truth Odometry as CDR bytes packed into a template serialised once (see
    :class:`ImuCdr`): per sample the stamp, the orientation and the body rate. ``ok`` False if the
    layout check fails (then publish messages)."""

    _Q = (1.0e-300, 2.0e-300, 3.0e-300, 4.0e-300)    # sentinels that locate the fields (xyzw)
    _W = (5.0e-300, 6.0e-300, 7.0e-300)

    def __init__(self, template):
        from nav_msgs.msg import Odometry
        from rclpy.serialization import deserialize_message, serialize_message
        msg = Odometry()
        msg.header.frame_id, msg.child_frame_id = template.header.frame_id, template.child_frame_id
        o = msg.pose.pose.orientation
        o.x, o.y, o.z, o.w = self._Q
        a = msg.twist.twist.angular
        a.x, a.y, a.z = self._W
        data = serialize_message(msg)
        q, w = data.find(_VEC4.pack(*self._Q)), data.find(_VEC3.pack(*self._W))
        self.ok = False
        if 8 <= q < w:
            self._head, self._mid, self._between, self._end = data[:4], data[12:q], data[q + 32:w], data[w + 24:]
            probe = self.pack(5_000_000_011, [0.5, -0.5, 0.25, -0.625], [0.1, -0.2, 0.3])
            try:
                m = deserialize_message(probe, Odometry)
                self.ok = (len(probe) == len(data) and m.child_frame_id == template.child_frame_id
                           and m.header.frame_id == template.header.frame_id
                           and (m.header.stamp.sec, m.header.stamp.nanosec) == (5, 11)
                           and quat_wxyz_from_msg(m.pose.pose.orientation).tolist() == [0.5, -0.5, 0.25, -0.625]
                           and [m.twist.twist.angular.x, m.twist.twist.angular.y, m.twist.twist.angular.z]
                           == [0.1, -0.2, 0.3] and m.pose.pose.position.x == 0.0)
            except Exception:  # noqa: BLE001 - any mismatch: not usable
                self.ok = False

    def pack(self, t_ns: int, q_wxyz: Sequence[float], omega: Sequence[float]) -> bytes:
        sec, nsec = divmod(int(t_ns), NS_PER_S)
        w, x, y, z = q_wxyz
        return b''.join((self._head, _STAMP.pack(sec, nsec), self._mid, _QUAT_XYZW.pack(x, y, z, w),
                         self._between, _VEC3.pack(*omega), self._end))


# ----- geometry_msgs --------------------------------------------------------------------------
def make_vector3_stamped(frame_id: str) -> Vector3Stamped:
    msg = Vector3Stamped()
    msg.header.frame_id = frame_id
    return msg


def fill_vector3(msg: Vector3Stamped, stamp: Time, v: Sequence[float]) -> Vector3Stamped:
    msg.header.stamp = stamp
    vec = msg.vector
    vec.x, vec.y, vec.z = (float(x) for x in v)
    return msg


def make_quaternion_stamped(frame_id: str) -> QuaternionStamped:
    msg = QuaternionStamped()
    msg.header.frame_id = frame_id
    return msg


def fill_quaternion_wxyz(msg: QuaternionStamped, stamp: Time,
                         q_wxyz: Sequence[float]) -> QuaternionStamped:
    """A ``wxyz`` quaternion into a QuaternionStamped (stored ``xyzw``)."""
    msg.header.stamp = stamp
    quat_msg_from_wxyz(q_wxyz, msg.quaternion)
    return msg


# ----- diagnostic_msgs ------------------------------------------------------------------------
DIAGNOSTIC_LEVELS = {'ok': 0, 'warn': 1, 'error': 2}
HARDWARE_ID = 'quad_ftc_rig'


def diagnostic_status(name: str, level: str, message: str, values, hardware_id: str = HARDWARE_ID):
    """A DiagnosticStatus (level ``ok`` / ``warn`` / ``error``) with ``values`` (pairs or a mapping) as
    key/value strings (floats as repr, exact)."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    items = values.items() if hasattr(values, 'items') else values
    st = DiagnosticStatus(name=name, hardware_id=hardware_id, message=message,
                          level=bytes([DIAGNOSTIC_LEVELS[level]]))
    st.values = [KeyValue(key=str(k), value=repr(v) if isinstance(v, float) else str(v)) for k, v in items]
    return st


def diagnostic_array(stamp: Time, statuses) -> 'DiagnosticArray':  # noqa: F821
    from diagnostic_msgs.msg import DiagnosticArray
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    msg.status = list(statuses)
    return msg
