"""Message conversion for the fault injector node (the only place that knows ROS layouts).

Per-rotor vectors travel as ``sensor_msgs/JointState`` with names ``rotor_1``..``rotor_4``; the fault
state as a ``diagnostic_msgs/DiagnosticArray`` with one status per rotor. (No quaternions here; the
``quat_*`` helpers live in the sim and control packages' own ``ros_conv``.)
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState

ROTOR_NAMES = ('rotor_1', 'rotor_2', 'rotor_3', 'rotor_4')
_NS = 1_000_000_000


def ns_from_stamp(stamp: Time) -> int:
    return stamp.sec * _NS + stamp.nanosec


def sec_from_stamp(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def lambda_msg(stamp: Time, lam: Sequence[float]) -> JointState:
    """fault/lambda: position = true LOE effectiveness lambda_i (1 when no LOE is active)."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(ROTOR_NAMES)
    msg.position = [float(v) for v in lam]
    return msg


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return repr(value)
    return str(value)


def fault_state_msg(stamp: Time, describe: Sequence[Mapping[str, Any]],
                    hardware_id: str = 'quad_ftc_rig') -> DiagnosticArray:
    """fault/state from ``FaultSchedule.describe(t)``: one status per rotor.

    Status name ``fault/rotor_<i>``, message = pattern, level OK when healthy and WARN otherwise;
    every key of the entry (pattern, start, lambda, end, period, duty, level, lambda_now) as a
    key/value pair.
    """
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    for d in describe:
        st = DiagnosticStatus()
        st.name = f'fault/rotor_{d["rotor"]}'
        st.hardware_id = hardware_id
        pattern = str(d.get('pattern', 'none'))
        st.level = DiagnosticStatus.OK if pattern == 'none' else DiagnosticStatus.WARN
        st.message = pattern
        st.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in d.items()]
        msg.status.append(st)
    return msg


# ----- start-up: the rcl command line and its --params-file YAML -------------------------------
# (the same code as quad_ftc_control.ros_conv, which must not depend on this package;
#  tests/test_robustness_startup.py checks both copies alike)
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
