"""Message <-> numpy conversion for the controller node (the only place that knows ROS layouts).

Quaternion order: the cores use scalar-first ``wxyz`` (paper's q = [q0, qv]); ROS messages store
``x, y, z, w``. The function names say which order they take and return.
This package depends on neither the simulator nor the fault package (it must run against a real
rig), so these few helpers are deliberately written here and not shared.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion, QuaternionStamped, Vector3Stamped
from sensor_msgs.msg import Imu, JointState

ROTOR_NAMES = ('rotor_1', 'rotor_2', 'rotor_3', 'rotor_4')
_NS = 1_000_000_000


def ns_from_stamp(stamp: Time) -> int:
    return stamp.sec * _NS + stamp.nanosec


def sec_from_stamp(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def quat_wxyz_from_msg(msg: Quaternion) -> np.ndarray:
    """ROS ``x, y, z, w`` quaternion message -> numpy ``[w, x, y, z]``."""
    return np.array([msg.w, msg.x, msg.y, msg.z], dtype=float)


def quat_msg_from_wxyz(q_wxyz: Sequence[float], msg: Quaternion | None = None) -> Quaternion:
    """numpy ``[w, x, y, z]`` -> ROS quaternion message (``x, y, z, w``)."""
    msg = Quaternion() if msg is None else msg
    msg.w, msg.x, msg.y, msg.z = (float(v) for v in q_wxyz)
    return msg


def imu_sample(msg: Imu) -> tuple[float, np.ndarray, np.ndarray]:
    """sensor_msgs/Imu -> (t [s], q_wxyz(4) base_link -> world, omega(3) body [rad/s])."""
    av = msg.angular_velocity
    return (sec_from_stamp(msg.header.stamp), quat_wxyz_from_msg(msg.orientation),
            np.array([av.x, av.y, av.z], dtype=float))


def make_joint_state(names: Sequence[str] = ROTOR_NAMES) -> JointState:
    msg = JointState()
    msg.name = list(names)
    return msg


def fill_effort(msg: JointState, stamp: Time, values: Sequence[float]) -> JointState:
    """Per-rotor vector in ``effort`` (thrust [N]); the stamp is copied, not re-derived."""
    msg.header.stamp = stamp
    msg.effort = [float(v) for v in values]
    return msg


def fill_position(msg: JointState, stamp: Time, values: Sequence[float]) -> JointState:
    """Per-rotor (or scalar, name ``r``) vector in ``position`` (lambda-hat, r: unitless)."""
    msg.header.stamp = stamp
    msg.position = [float(v) for v in values]
    return msg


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
    msg.header.stamp = stamp
    quat_msg_from_wxyz(q_wxyz, msg.quaternion)
    return msg
