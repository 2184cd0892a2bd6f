"""The recorded topic table (docs/design.md, section "Topics"; that table is binding).

Names are relative (they resolve under the run's namespace) except ``/clock``. Types are ROS 2
type strings as rosbag2 writes them (``pkg/msg/Type``). Pure Python: no rclpy import here, so the
analysis side (bag loader, metrics, report) can use the table without a ROS install.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass


@dataclass(frozen=True)
class TopicSpec:
    """One recorded topic.

    Attributes
    ----------
    name : str
        Topic name as in docs/design.md (relative, or absolute for ``/clock``).
    msgtype : str
        ROS 2 type string, e.g. ``sensor_msgs/msg/Imu``.
    latched : bool
        Published with transient_local durability (the recorder subscribes transient_local).
    iifc_only : bool
        Published only by the IIFC controller (absent in SMC runs).
    lockstep_only : bool
        Published only in lockstep mode (``/clock``).
    """

    name: str
    msgtype: str
    latched: bool = False
    iifc_only: bool = False
    lockstep_only: bool = False


TOPICS: tuple[TopicSpec, ...] = (
    TopicSpec('/clock', 'rosgraph_msgs/msg/Clock', lockstep_only=True),
    TopicSpec('imu', 'sensor_msgs/msg/Imu'),
    TopicSpec('rotors/thrust_cmd', 'sensor_msgs/msg/JointState'),
    TopicSpec('rotors/state', 'sensor_msgs/msg/JointState'),
    TopicSpec('fault/schedule', 'std_msgs/msg/String', latched=True),
    TopicSpec('fault/lambda', 'sensor_msgs/msg/JointState'),
    TopicSpec('fault/state', 'diagnostic_msgs/msg/DiagnosticArray'),
    TopicSpec('control/attitude_error', 'geometry_msgs/msg/QuaternionStamped'),
    TopicSpec('control/omega_error', 'geometry_msgs/msg/Vector3Stamped'),
    TopicSpec('control/sliding_surface', 'geometry_msgs/msg/Vector3Stamped'),
    TopicSpec('control/torque_cmd', 'geometry_msgs/msg/Vector3Stamped'),
    TopicSpec('observer/lambda_hat', 'sensor_msgs/msg/JointState', iifc_only=True),
    TopicSpec('observer/omega_error', 'geometry_msgs/msg/Vector3Stamped', iifc_only=True),
    TopicSpec('observer/scaling', 'sensor_msgs/msg/JointState', iifc_only=True),
    TopicSpec('observer/fault_torque', 'geometry_msgs/msg/Vector3Stamped', iifc_only=True),
    TopicSpec('diagnostics', 'diagnostic_msgs/msg/DiagnosticArray'),
)

TOPIC_NAMES: tuple[str, ...] = tuple(t.name for t in TOPICS)
TOPIC_TYPES: dict[str, str] = {t.name: t.msgtype for t in TOPICS}
BY_NAME: dict[str, TopicSpec] = {t.name: t for t in TOPICS}

# The topic whose subscription the recorder creates last (the plant waits for its subscribers).
READINESS_TOPIC = 'imu'


def resolve(name: str, namespace: str = '') -> str:
    """Fully qualified name of a table topic under ``namespace`` (as ROS would resolve it).

    >>> resolve('imu', '/run7')
    '/run7/imu'
    >>> resolve('/clock', '/run7')
    '/clock'
    """
    if name.startswith('/'):
        return name
    ns = '/' + namespace.strip('/') if namespace.strip('/') else ''
    return f'{ns}/{name}'


def relative(full_name: str, namespace: str = '') -> str:
    """Inverse of :func:`resolve`: table name of a recorded full topic name.

    A name that is not under ``namespace`` is returned unchanged; ``/clock`` stays absolute.
    """
    if full_name in BY_NAME:
        return full_name
    ns = '/' + namespace.strip('/') if namespace.strip('/') else ''
    if ns and full_name.startswith(ns + '/'):
        rel = full_name[len(ns) + 1:]
    elif not ns and full_name.startswith('/'):
        rel = full_name[1:]
    else:
        return full_name
    return rel if rel in BY_NAME else full_name


def message_class(msgtype: str):
    """Import the rclpy message class for a type string (``pkg/msg/Type`` or ``pkg/Type``).

    ``rosidl_runtime_py`` (which has ``get_message``) is not on PyPI, so this does the same with
    importlib. Needs the ROS Python message packages on ``sys.path``.
    """
    parts = msgtype.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise ValueError(f'not a ROS message type string: {msgtype!r}')
    pkg, sub, cls = parts
    module = importlib.import_module(f'{pkg}.{sub}')
    return getattr(module, cls)
