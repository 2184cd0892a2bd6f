"""Message <-> numpy conversion for the plant node (the only place that knows ROS layouts).

Quaternion order: the cores use scalar-first ``wxyz`` (paper's q = [q0, qv]); ROS messages store
``x, y, z, w``. The function names say which order they take and return.
Time: stamps are handled as integer nanoseconds so that the lockstep comparison of an IMU stamp
with the stamp of the command answering it is exact.
"""
from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion
from sensor_msgs.msg import Imu, JointState

ROTOR_NAMES = ('rotor_1', 'rotor_2', 'rotor_3', 'rotor_4')
_NS = 1_000_000_000


def stamp_from_ns(ns: int, msg: Time | None = None) -> Time:
    """builtin_interfaces/Time from integer nanoseconds (``msg`` is filled in place if given)."""
    msg = Time() if msg is None else msg
    msg.sec, msg.nanosec = divmod(int(ns), _NS)
    return msg


def ns_from_stamp(stamp: Time) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time."""
    return stamp.sec * _NS + stamp.nanosec


def sec_from_stamp(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def ns_from_sec(t: float) -> int:
    """Nearest integer nanoseconds of a time in seconds."""
    return int(round(float(t) * _NS))


def quat_wxyz_from_msg(msg: Quaternion) -> np.ndarray:
    """ROS ``x, y, z, w`` quaternion message -> numpy ``[w, x, y, z]``."""
    return np.array([msg.w, msg.x, msg.y, msg.z], dtype=float)


def quat_msg_from_wxyz(q_wxyz: Sequence[float], msg: Quaternion | None = None) -> Quaternion:
    """numpy ``[w, x, y, z]`` -> ROS quaternion message (``x, y, z, w``)."""
    msg = Quaternion() if msg is None else msg
    msg.w, msg.x, msg.y, msg.z = (float(v) for v in q_wxyz)
    return msg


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
    """Write a sample into ``msg``: stamp, orientation (base_link -> world), body rate [rad/s]."""
    stamp_from_ns(t_ns, msg.header.stamp)
    quat_msg_from_wxyz(q_wxyz, msg.orientation)
    av = msg.angular_velocity
    av.x, av.y, av.z = (float(v) for v in omega)
    return msg


_STAMP = struct.Struct('<iI')
_QUAT_XYZW = struct.Struct('<4d')
_VEC3 = struct.Struct('<3d')


class ImuCdr:
    """An Imu sample as CDR bytes, for ``Publisher.publish(bytes)`` on the plant's hot path.

    The constant parts (encapsulation, frame_id, the covariances, the absent linear acceleration)
    are serialised once from ``template`` (a message made by :func:`make_imu`); per sample only the
    stamp, the orientation and the body rate are packed. That skips rclpy's Python -> C message
    conversion (about 10 us a publish here). The layout is checked at construction by a round
    trip through rclpy's deserialiser; ``ok`` is False if it does not hold (then publish messages).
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
        sec, nsec = divmod(int(t_ns), _NS)
        w, x, y, z = q_wxyz
        return b''.join((self._head, _STAMP.pack(sec, nsec), self._frame, _QUAT_XYZW.pack(x, y, z, w),
                         self._cov_o, _VEC3.pack(*omega), self._rest))


_VEC4 = struct.Struct('<4d')


class RotorStateCdr:
    """rotors/state (JointState: the rotor names, velocity and effort of 4) as CDR bytes, packed per
    sample into a template serialised once (see :class:`ImuCdr`); ``ok`` False if the layout check
    fails."""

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
        sec, nsec = divmod(int(t_ns), _NS)
        return b''.join((self._head, _STAMP.pack(sec, nsec), self._mid, _VEC4.pack(*velocity), self._tail,
                         _VEC4.pack(*effort), self._end))


def make_rotor_state() -> JointState:
    msg = JointState()
    msg.name = list(ROTOR_NAMES)
    return msg


def fill_rotor_state(msg: JointState, t_ns: int, speed: Sequence[float],
                     thrust: Sequence[float]) -> JointState:
    """rotors/state: velocity = rotor speed [rad/s], effort = actual thrust [N]."""
    stamp_from_ns(t_ns, msg.header.stamp)
    msg.velocity = [float(v) for v in speed]
    msg.effort = [float(v) for v in thrust]
    return msg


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
