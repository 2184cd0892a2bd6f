"""The topic table of the rig: the one source of every topic's name, type, QoS and meaning.

Every node creates its publishers and subscriptions from here (through
:mod:`quad_ftc_common.qos`), the recorder records this table, the replayer republishes it, and
``docs/interfaces.md`` carries the table :func:`markdown_table` prints (a test checks that they
agree).

Names are relative (they resolve under the run's namespace) except ``/clock``. Types are ROS 2 type
strings as rosbag2 writes them (``pkg/msg/Type``). Pure Python: no rclpy import here, so the
analysis side (bag loader, metrics, report) uses the table without a ROS install.
"""

from __future__ import annotations

from dataclasses import dataclass
import importlib

ROTOR_NAMES = ('rotor_1', 'rotor_2', 'rotor_3', 'rotor_4')  # rotor i = 1..4 of eq. (3)
WORLD_FRAME = 'world'  # the paper's inertial frame {I}, z up
BODY_FRAME = 'base_link'  # the paper's body frame {B}: x forward, z up (FLU)


@dataclass(frozen=True)
class QosSpec:
    """A QoS class of the table (plain fields; :func:`quad_ftc_common.qos.profile` builds
    rclpy's)."""

    name: str
    depth: int  # KEEP_LAST history depth
    reliable: bool  # RELIABLE (else BEST_EFFORT)
    transient_local: bool  # TRANSIENT_LOCAL durability (latched; else VOLATILE)
    why: str


# One sample per control step. A reliable keep-last writer drops what a reader has not acknowledged
# once its history is full, so the depth covers a recorder that falls seconds behind (2000 samples
# are 4 s at 500 Hz).
STREAM = QosSpec(
    'stream',
    2000,
    True,
    False,
    'per control step; deep enough that a lagging recorder loses nothing',
)
# Published once and kept for late joiners (the plant may start after the injector).
LATCHED = QosSpec('latched', 1, True, True, 'published once; late subscribers still get it')
# Periodic ground truth of the injector (50 Hz on sim time). As deep as STREAM, for the same
# reason: a recorder that falls behind under load loses samples of a shallower history (the run
# behind this choice: docs/performance.md, "Measurements behind design choices").
SAMPLED = QosSpec(
    'sampled',
    2000,
    True,
    False,
    'periodic (injector rate); deep enough that a lagging recorder loses nothing',
)
DIAGNOSTICS = QosSpec('diagnostics', 10, True, False, 'about 1 Hz, wall clock')
QOS_CLASSES = (STREAM, LATCHED, SAMPLED, DIAGNOSTICS)
# The two topics of the control loop, whose reliability a run may set to best effort (many real HIL
# links do: a lost sample is better dropped than retransmitted late). Every endpoint of both must
# then be best effort: a best-effort writer matches no reliable reader.
CONTROL_TOPICS = ('imu', 'rotors/thrust_cmd')
CONTROL_QOS = ('reliable', 'best_effort')


@dataclass(frozen=True)
class TopicSpec:
    """One topic of the rig.

    Attributes
    ----------
    name : str
        Relative name (absolute for ``/clock``).
    msgtype : str
        ROS 2 type string, e.g. ``sensor_msgs/msg/Imu``.
    publisher : str
        Node that publishes it (``plant``, ``controller``, ``injector``, ``link``; ``all`` for
        diagnostics).
    qos : QosSpec
        QoS class of publisher and subscribers.
    content : str
        What the message carries (fields, units, frames).
    field : str
        Controller telemetry: the field of the controller core's output this topic carries (''
        for the other topics). The controller node publishes it when the registered core gives
        that field (``quad_ftc_control.plugin.Registration.telemetry``), and the recorder waits
        for it only then.
    lockstep_only : bool
        Only in lockstep mode (``/clock`` is also published in real time, but not waited for).
    optional : bool
        Published only by a node that a run may leave out (the link node's ``link/events``): the
        recorder records it when it appears and never waits for it.
    """

    name: str
    msgtype: str
    publisher: str
    qos: QosSpec
    content: str
    field: str = ''
    lockstep_only: bool = False
    optional: bool = False

    @property
    def latched(self) -> bool:
        return self.qos.transient_local


TOPICS: tuple[TopicSpec, ...] = (
    TopicSpec(
        '/clock',
        'rosgraph_msgs/msg/Clock',
        'plant',
        STREAM,
        'sim time t_k (every `clock_every`-th step)',
        lockstep_only=True,
    ),
    TopicSpec(
        'imu',
        'sensor_msgs/msg/Imu',
        'plant',
        STREAM,
        'orientation (xyzw, base_link -> world), angular_velocity (body, rad/s); linear '
        'acceleration not provided (covariance[0] = -1); stamp = sample time t_k',
    ),
    TopicSpec(
        'rotors/thrust_cmd',
        'sensor_msgs/msg/JointState',
        'controller',
        STREAM,
        'name rotor_1..4, effort = commanded thrust [N]; stamp = stamp of the imu sample answered',
    ),
    TopicSpec(
        'rotors/state',
        'sensor_msgs/msg/JointState',
        'plant',
        STREAM,
        'velocity = rotor speed [rad/s], effort = actual thrust after lag, limits and fault [N]',
    ),
    TopicSpec(
        'ground_truth/odometry',
        'nav_msgs/msg/Odometry',
        'plant',
        STREAM,
        'the true state, every control step: pose.orientation = attitude of base_link in '
        'world (xyzw), twist.angular = body rate in base_link [rad/s]; stamp = t_k; '
        'position and linear velocity zero (attitude-only rig)',
    ),
    TopicSpec(
        'fault/schedule',
        'std_msgs/msg/String',
        'injector',
        LATCHED,
        'JSON of the validated fault schedule (`FaultSchedule.to_json()`)',
    ),
    TopicSpec(
        'fault/lambda',
        'sensor_msgs/msg/JointState',
        'injector',
        SAMPLED,
        'position = true LOE effectiveness lambda_i (1 when no LOE is active)',
    ),
    TopicSpec(
        'fault/state',
        'diagnostic_msgs/msg/DiagnosticArray',
        'injector',
        SAMPLED,
        'per rotor: pattern, parameters, start time',
    ),
    TopicSpec(
        'control/attitude_error',
        'geometry_msgs/msg/QuaternionStamped',
        'controller',
        STREAM,
        'e_q of eq. (12), xyzw',
        field='e_q_wxyz',
    ),
    TopicSpec(
        'control/omega_error',
        'geometry_msgs/msg/Vector3Stamped',
        'controller',
        STREAM,
        'omega-tilde of eq. (15) [rad/s]',
        field='omega_tilde',
    ),
    TopicSpec(
        'control/sliding_surface',
        'geometry_msgs/msg/Vector3Stamped',
        'controller',
        STREAM,
        's of eq. (52) [rad/s]',
        field='s',
    ),
    TopicSpec(
        'control/torque_cmd',
        'geometry_msgs/msg/Vector3Stamped',
        'controller',
        STREAM,
        'torque the core asks of the allocation [N m] (tau of eq. (58) for the sliding-mode '
        'cores; zero in the safe output)',
        field='torque',
    ),
    TopicSpec(
        'observer/lambda_hat',
        'sensor_msgs/msg/JointState',
        'controller',
        STREAM,
        'position = lambda-hat_i',
        field='lambda_hat',
    ),
    TopicSpec(
        'observer/omega_error',
        'geometry_msgs/msg/Vector3Stamped',
        'controller',
        STREAM,
        'e_omega = omega_hat - omega [rad/s]',
        field='e_omega',
    ),
    TopicSpec(
        'observer/scaling',
        'sensor_msgs/msg/JointState',
        'controller',
        STREAM,
        'name ["r"], position [r] (dynamic scaling, eq. 42)',
        field='r',
    ),
    TopicSpec(
        'observer/fault_torque',
        'geometry_msgs/msg/Vector3Stamped',
        'controller',
        STREAM,
        'L diag(f) lambda-hat over the last interval [N m]',
        field='fault_torque',
    ),
    TopicSpec(
        'diagnostics',
        'diagnostic_msgs/msg/DiagnosticArray',
        'all',
        DIAGNOSTICS,
        'counters (rejected input, clamped commands), stale flags, per node',
    ),
    TopicSpec(
        'link/events',
        'sensor_msgs/msg/JointState',
        'link',
        STREAM,
        "one per message the link node relayed or lost: stamp = the message's own stamp, "
        'frame_id = its topic (`imu` or `rotors/thrust_cmd`), name [delay, drawn_delay, '
        'received, seq], position = [delay as released [s] (NaN: lost), delay drawn [s] (NaN: '
        "lost), reception [s on the link node's steady clock], sequence number in its direction]",
        optional=True,
    ),
)

TOPIC_NAMES: tuple[str, ...] = tuple(t.name for t in TOPICS)
TOPIC_TYPES: dict[str, str] = {t.name: t.msgtype for t in TOPICS}
BY_NAME: dict[str, TopicSpec] = {t.name: t for t in TOPICS}
# The controller telemetry topics, in table order, and the output fields they carry.
TELEMETRY_TOPICS: tuple[TopicSpec, ...] = tuple(t for t in TOPICS if t.field)
TELEMETRY_FIELDS: tuple[str, ...] = tuple(t.field for t in TELEMETRY_TOPICS)

# The topic whose subscription the recorder creates last (the plant waits for its subscribers).
READINESS_TOPIC = 'imu'


def spec(name: str) -> TopicSpec:
    """The table entry of ``name`` (KeyError naming the known topics otherwise)."""
    try:
        return BY_NAME[name]
    except KeyError:
        raise KeyError(
            f'{name!r} is not a topic of the rig; known: {", ".join(TOPIC_NAMES)}'
        ) from None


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
        rel = full_name[len(ns) + 1 :]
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


def _qos_text(q: QosSpec) -> str:
    rel = 'reliable' if q.reliable else 'best effort'
    dur = 'transient local' if q.transient_local else 'volatile'
    return f'{q.name}: {rel}, {dur}, depth {q.depth}'


def markdown_table() -> str:
    """The topic table as markdown (the block between the markers in docs/interfaces.md)."""
    lines = ['| topic | type | publisher | QoS | content |', '|---|---|---|---|---|']
    for t in TOPICS:
        who = t.publisher + (f' (output field `{t.field}`)' if t.field else '')
        lines.append(f'| `{t.name}` | {t.msgtype} | {who} | {_qos_text(t.qos)} | {t.content} |')
    return '\n'.join(lines) + '\n'


if __name__ == '__main__':  # python -m quad_ftc_common.topics: print the table for the docs
    print(markdown_table(), end='')
