"""Message <-> numpy conversion for the controller node (the only place that knows ROS layouts).

Quaternion order: the cores use scalar-first ``wxyz`` (paper's q = [q0, qv]); ROS messages store
``x, y, z, w``. The function names say which order they take and return.
This package depends on neither the simulator nor the fault package (it must run against a real
rig), so these few helpers are deliberately written here and not shared.
"""
from __future__ import annotations

import math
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


class InputRejected(ValueError):
    """A subscribed message that must not enter the controller; ``reason`` is the counter key."""

    def __init__(self, reason: str, text: str):
        super().__init__(text)
        self.reason = reason


# Reasons an IMU sample is rejected (the keys of the controller's per-reason counters).
REJECT_REASONS = ('non_finite', 'quaternion_norm', 'rate_range', 'bad_stamp', 'old_stamp',
                  'future_stamp', 'invalid')


def imu_checked(msg: Imu, norm_tolerance: float,
                max_rate: float) -> tuple[int, float, list[float], list[float]]:
    """sensor_msgs/Imu -> (stamp [ns], t [s], unit q_wxyz (4 floats), omega (3 floats) [rad/s]).

    Checks what the message itself can tell (the stamp order and the clock are the node's business)
    and raises :class:`InputRejected` with the reason: ``bad_stamp`` (nanosec >= 1e9 or a negative
    time), ``non_finite`` (NaN/Inf in orientation or angular_velocity), ``quaternion_norm``
    (|1 - ||q||| > ``norm_tolerance``; within it q is normalised), ``rate_range`` (a component of
    the body rate beyond +/- ``max_rate``: no gyro measures that, and the control law's
    arithmetic must stay far from overflow). Plain floats: this runs once per control step.
    (The Imu message has fixed-size fields, so there is no length to check here.)
    """
    st = msg.header.stamp
    if st.nanosec >= _NS or st.sec < 0:
        raise InputRejected('bad_stamp', f'stamp sec={st.sec} nanosec={st.nanosec} is not a valid time')
    o = msg.orientation
    av = msg.angular_velocity
    q = [o.w, o.x, o.y, o.z]
    w = [av.x, av.y, av.z]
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
    return st.sec * _NS + st.nanosec, st.sec + st.nanosec * 1e-9, q, w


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


# ----- start-up: the rcl command line and its --params-file YAML -------------------------------
class ParamsFileError(ValueError):
    """A ``--params-file`` that rcl would reject, or that gives this node nothing (one line)."""


def ros_args_files_and_name(args: Sequence[str]) -> tuple[list[str], str | None, str | None]:
    """``--params-file`` paths and the ``__node:=`` / ``__ns:=`` remaps of a command line.

    Only tokens inside ``--ros-args`` ... (up to ``--``) count, as for rcl.
    """
    files, name, ns = [], None, None
    inside = False
    it = iter(args)
    for tok in it:
        if tok == '--ros-args':
            inside = True
        elif tok == '--':
            inside = False
        elif inside and tok == '--params-file':
            files.append(next(it, ''))
        elif inside and tok in ('-r', '--remap'):
            rule = next(it, '')
            if rule.startswith('__node:='):
                name = rule.split(':=', 1)[1]
            elif rule.startswith('__ns:='):
                ns = rule.split(':=', 1)[1]
    return files, name, ns


def _flatten(prefix: str, value, out: dict) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(f'{prefix}.{k}' if prefix else str(k), v, out)
    else:
        out[prefix] = value


def _kind(v) -> str:
    if isinstance(v, bool):
        return 'bool'
    if isinstance(v, int):
        return 'integer'
    if isinstance(v, float):
        return 'float'
    if isinstance(v, str):
        return 'string'
    return type(v).__name__


def check_params_file(path: str, node_name: str, namespace: str = '/') -> None:
    """Raise :class:`ParamsFileError` (one line) for a params file rcl would refuse or that has no
    section for this node; return None if it is fine.

    rcl itself would stop with a multi-line traceback on unreadable files, bad YAML and lists that
    mix types (``[2.2, 2.5, 4]``: an integer among floats), and would silently ignore a section
    whose node name has a typo. Checked here: readable, valid YAML, ``{node: {ros__parameters:
    {...}}}`` layout, no empty or mixed-type list, and at least one section that names this node
    (``name``, ``/ns/name``) or is a wildcard (``/**``, ``/**/name``, ...).
    """
    import yaml
    try:
        with open(path, encoding='utf-8') as fh:
            text = fh.read()
    except OSError as exc:
        raise ParamsFileError(f'params file {path!r}: cannot read it ({exc.strerror}); accepted: a readable '
                              f'YAML file') from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        what = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
        raise ParamsFileError(f'params file {path!r}: invalid YAML{where}: {what}') from None
    layout = f"accepted: {{{node_name}: {{ros__parameters: {{name: value, ...}}}}}}"
    if not isinstance(doc, dict) or not doc:
        raise ParamsFileError(f'params file {path!r}: top level is {type(doc).__name__}, not a mapping of node '
                              f'names; {layout}')
    fqn = namespace.rstrip('/') + '/' + node_name
    sections: list[tuple[str, dict]] = []      # (node name pattern, ros__parameters)

    def walk(prefix: str, mapping: dict) -> None:   # rcl allows namespaces as nested keys
        for key, value in mapping.items():
            if key == 'ros__parameters' and prefix:
                if not isinstance(value, dict):
                    raise ParamsFileError(f'params file {path!r}: {prefix}.ros__parameters is not a mapping; '
                                          f'{layout}')
                sections.append((prefix, value))
            elif isinstance(value, dict):
                walk(f'{prefix}/{key}' if prefix else str(key), value)
            else:
                raise ParamsFileError(f'params file {path!r}: {prefix + "/" if prefix else ""}{key}={value!r} is '
                                      f'outside a ros__parameters mapping; {layout}')

    walk('', doc)
    matched = []
    for key, params in sections:
        flat: dict = {}
        _flatten('', params, flat)
        for pname, value in flat.items():
            if isinstance(value, list):
                kinds = sorted({_kind(v) for v in value})
                if not value or len(kinds) > 1 or kinds[0] not in ('bool', 'integer', 'float', 'string'):
                    raise ParamsFileError(
                        f'params file {path!r}: {key}.{pname}={value!r} is invalid; accepted: a non-empty list '
                        f'of one type (rcl rule: write 4.0, not 4, among floats)')
        k = key.replace('//', '/')
        if '*' in k or k.lstrip('/') in (node_name, fqn.lstrip('/')):
            matched.append(k)
    if not matched:
        raise ParamsFileError(f'params file {path!r}: no section for node {fqn!r} (sections: {[k for k, _ in sections]}); '
                              f"accepted: '{node_name}', '{fqn}' or a wildcard such as '/**'")


def check_command_line(args: Sequence[str], node_name: str) -> None:
    """:func:`check_params_file` for every ``--params-file`` of ``args`` (this node's name remaps)."""
    files, name, ns = ros_args_files_and_name(args)
    for path in files:
        check_params_file(path, name or node_name, ns or '/')
