"""Parameters: frozen dataclasses filled from ROS parameters, and the ``--params-file`` checker.

Every component keeps its parameters in one frozen dataclass with units in the field comments and a
``validate()`` (the model: ``quad_ftc_sim.plant.PlantParams``). This module fills such a dataclass
from a mapping (unknown keys rejected, values coerced to the defaults' types), declares its fields
as ROS parameters of a node and reads them back, and checks a node's ``--params-file`` YAML before
rcl sees it (rcl would print a multi-line traceback for a bad file, and silently ignore a section
whose node name has a typo). Every error is one line,
``<what>: <name>=<value> ...; accepted: ...``.

Pure Python except :func:`declare_parameters`, :func:`read_parameters` and
:func:`declare_and_load`, which take an rclpy node.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import dataclasses
import math
from typing import Any

# Parameters every rclpy node may receive from the command line or the launcher.
ALWAYS_ACCEPTED = frozenset({'use_sim_time', 'start_type_description_service'})


class ParamError(ValueError):
    """A parameter is invalid; the message names it, the bad value and what is accepted."""


# ----- dataclasses ------------------------------------------------------------------------------
def fill_dataclass(cls, mapping: Mapping[str, Any], what: str):
    """Build ``cls`` from ``mapping``: unknown keys rejected, values coerced to the defaults'
    types.

    Tuple-valued fields take a sequence of the default's length of finite numbers; float fields a
    finite number (an integer is accepted); int, bool and str fields their own type. Missing keys
    keep their defaults. The result is not validated (call its ``validate()``).
    """
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(mapping) - set(fields))
    if unknown:
        raise ParamError(f'{what}: unknown parameter(s) {unknown}; accepted: {sorted(fields)}')
    return cls(
        **{
            name: coerce(what, name, value, fields[name].default)
            for name, value in mapping.items()
        }
    )


def coerce(what: str, name: str, value: Any, default: Any) -> Any:
    """``value`` as the type of ``default`` (see :func:`fill_dataclass`), else ParamError."""
    if isinstance(default, tuple):
        if (
            isinstance(value, (str, bytes))
            or not hasattr(value, '__len__')
            or len(value) != len(default)
        ):
            raise ParamError(f'{what}: {name}={value!r} must be a list of {len(default)} numbers')
        return tuple(coerce(what, f'{name}[{i}]', v, 0.0) for i, v in enumerate(value))
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ParamError(f'{what}: {name}={value!r} must be true or false')
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParamError(f'{what}: {name}={value!r} must be an integer')
        return value
    if isinstance(default, float):
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not math.isfinite(value)
        ):
            raise ParamError(f'{what}: {name}={value!r} must be a finite number')
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ParamError(f'{what}: {name}={value!r} must be a string')
        return value
    return value


class ParamsBase:
    """Base of a frozen parameter dataclass: ``from_mapping`` fills and validates it. A subclass
    sets ``WHAT`` (the name in error messages) and defines ``validate()``."""

    WHAT = 'parameters'

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any]):
        p = fill_dataclass(cls, mapping, cls.WHAT)
        p.validate()
        return p

    def validate(self) -> None:
        pass


def require(condition: bool, what: str, name: str, value: Any, accepted: str) -> None:
    """Raise ParamError('<what>: <name>=<value> is invalid; accepted: <accepted>') unless
    condition."""
    if not condition:
        raise ParamError(f'{what}: {name}={value!r} is invalid; accepted: {accepted}')


def require_control_qos(what: str, value: str) -> None:
    """The ``control_qos`` parameter of a node on the control topics (plant, controller, link
    node): one of topics.CONTROL_QOS, else ParamError."""
    from quad_ftc_common.topics import CONTROL_QOS

    require(value in CONTROL_QOS, what, 'control_qos', value, ' or '.join(map(repr, CONTROL_QOS)))


def defaults(cls) -> dict[str, Any]:
    """``{field: default}`` of a parameter dataclass."""
    return {f.name: f.default for f in dataclasses.fields(cls)}


def as_mapping(obj) -> dict[str, Any]:
    """A parameter dataclass as plain YAML/JSON values (tuples as lists), e.g. for a params
    file."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(obj).items()}


# ----- ROS node parameters ----------------------------------------------------------------------
def ros_value(value: Any) -> Any:
    """A dataclass default as a ROS parameter value (a tuple becomes a list of floats)."""
    if isinstance(value, tuple):
        return [float(v) for v in value]
    return value


def plain(value: Any) -> Any:
    """A ROS parameter value as plain Python (array.array / numpy -> list)."""
    if hasattr(value, 'tolist'):
        return value.tolist()
    if not isinstance(value, (str, bytes, bool, int, float)) and hasattr(value, '__iter__'):
        return list(value)
    return value


def unknown_overrides(node, declared: set[str]) -> list[str]:
    """Parameter overrides given to ``node`` (params file, -p, parameter_overrides) never
    declared."""
    overrides = getattr(node, '_parameter_overrides', {}) or {}
    return sorted(
        n
        for n in overrides
        if n not in declared and n not in ALWAYS_ACCEPTED and not n.startswith('qos_overrides.')
    )


def declare_parameters(node, defaults_by_name: Mapping[str, Any]) -> None:
    """Declare each ``{name: default}`` on ``node`` with dynamic typing (the types are checked when
    the values are read into a dataclass, with a one-line error)."""
    from rcl_interfaces.msg import ParameterDescriptor

    descriptor = ParameterDescriptor(dynamic_typing=True)
    for name, default in defaults_by_name.items():
        node.declare_parameter(name, ros_value(default), descriptor)


def read_parameters(node, what: str, declared: Sequence[str]) -> dict[str, Any]:
    """``{name: plain value}`` of the ``declared`` parameters of ``node``; raises ParamError for an
    override (params file, -p) that none of them names."""
    unknown = unknown_overrides(node, set(declared))
    if unknown:
        raise ParamError(f'{what}: unknown parameter(s) {unknown}; accepted: {sorted(declared)}')
    return {n: plain(node.get_parameter(n).value) for n in declared}


def declare_and_load(node, what: str, *classes):
    """Declare every field of the parameter dataclasses ``classes`` on ``node`` (dynamic typing:
    the types are checked here, with a one-line error) and return one validated instance of each,
    in order.

    Raises ParamError for an override that no class declares, a value of the wrong type, or one its
    class's ``validate()`` refuses.
    """
    names_of = []
    for cls in classes:
        fields = defaults(cls)
        clash = set(fields) & {n for names in names_of for n in names}
        if clash:
            raise ValueError(f'{what}: parameter(s) {sorted(clash)} declared by two classes')
        declare_parameters(node, fields)
        names_of.append(list(fields))
    values = read_parameters(node, what, [n for names in names_of for n in names])
    out = []
    for cls, names in zip(classes, names_of):
        obj = fill_dataclass(cls, {n: values[n] for n in names}, what)
        obj.validate()
        out.append(obj)
    return tuple(out)


# ----- the rcl command line and its --params-file YAML -------------------------------------------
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

    Checked: readable, valid YAML, ``{node: {ros__parameters: {...}}}`` layout (namespaces may be
    nested keys, as rcl allows), no empty or mixed-type list (rcl refuses ``[2.2, 2.5, 4]``: an
    integer among floats), and at least one section that names this node (``name``, ``/ns/name``)
    or is a wildcard (``/**``, ``/**/name``, ...).
    """
    doc = _read_params_yaml(path)
    layout = f'accepted: {{{node_name}: {{ros__parameters: {{name: value, ...}}}}}}'
    if not isinstance(doc, dict) or not doc:
        raise ParamsFileError(
            f'params file {path!r}: top level is {type(doc).__name__}, not a '
            f'mapping of node names; {layout}'
        )
    fqn = namespace.rstrip('/') + '/' + node_name
    sections = _ros_parameter_sections(path, doc, layout)
    matched = []
    for key, params in sections:
        _check_lists(path, key, params)
        k = key.replace('//', '/')
        if '*' in k or k.lstrip('/') in (node_name, fqn.lstrip('/')):
            matched.append(k)
    if not matched:
        names = [k for k, _ in sections]
        raise ParamsFileError(
            f'params file {path!r}: no section for node {fqn!r} (sections: '
            f"{names}); accepted: '{node_name}', '{fqn}' or a wildcard such as "
            f"'/**'"
        )


def _read_params_yaml(path: str) -> Any:
    """The YAML document of a params file; ParamsFileError if unreadable or not YAML."""
    import yaml

    try:
        with open(path, encoding='utf-8') as fh:
            text = fh.read()
    except OSError as exc:
        raise ParamsFileError(
            f'params file {path!r}: cannot read it ({exc.strerror}); accepted: '
            f'a readable YAML file'
        ) from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        what = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
        raise ParamsFileError(f'params file {path!r}: invalid YAML{where}: {what}') from None


def _ros_parameter_sections(path: str, doc: dict, layout: str) -> list[tuple[str, dict]]:
    """(node name pattern, ros__parameters) of every section of a params-file document, in file
    order (nested namespace keys joined with ``/``); ParamsFileError for a value outside a
    ``ros__parameters`` mapping, or one that is not a mapping."""
    sections: list[tuple[str, dict]] = []

    def walk(prefix: str, mapping: dict) -> None:
        for key, value in mapping.items():
            if key == 'ros__parameters' and prefix:
                if not isinstance(value, dict):
                    raise ParamsFileError(
                        f'params file {path!r}: {prefix}.ros__parameters is not '
                        f'a mapping; {layout}'
                    )
                sections.append((prefix, value))
            elif isinstance(value, dict):
                walk(f'{prefix}/{key}' if prefix else str(key), value)
            else:
                section = f'{prefix}/' if prefix else ''
                raise ParamsFileError(
                    f'params file {path!r}: {section}{key}={value!r} is outside '
                    f'a ros__parameters mapping; {layout}'
                )

    walk('', doc)
    return sections


def _check_lists(path: str, key: str, params: dict) -> None:
    """ParamsFileError for a list parameter of section ``key`` that rcl refuses: empty, of mixed
    types, or of something other than bool, integer, float or string."""
    flat: dict = {}
    _flatten('', params, flat)
    for pname, value in flat.items():
        if isinstance(value, list):
            kinds = sorted({_kind(v) for v in value})
            if (
                not value
                or len(kinds) > 1
                or kinds[0] not in ('bool', 'integer', 'float', 'string')
            ):
                raise ParamsFileError(
                    f'params file {path!r}: {key}.{pname}={value!r} is invalid; accepted: a '
                    f'non-empty list of one type (rcl rule: write 4.0, not 4, among floats)'
                )


def check_command_line(args: Sequence[str], node_name: str) -> None:
    """:func:`check_params_file` for every ``--params-file`` of ``args`` (this node's name
    remaps)."""
    files, name, ns = ros_args_files_and_name(args)
    for path in files:
        check_params_file(path, name or node_name, ns or '/')


def params_for_node(doc: Any, node_name: str, namespace: str = '/') -> dict[str, Any]:
    """The ``ros__parameters`` a params-file document gives ``node_name``, sections in file order
    (wildcards and exact names; later sections win, as in rcl). Nested namespaces are flattened."""
    fqn = namespace.rstrip('/') + '/' + node_name
    out: dict[str, Any] = {}

    def walk(prefix: str, mapping: dict) -> None:
        for key, value in mapping.items():
            if key == 'ros__parameters' and prefix and isinstance(value, dict):
                if node_pattern_matches(prefix, fqn):
                    flat: dict = {}
                    _flatten('', value, flat)
                    out.update(flat)
            elif isinstance(value, dict):
                walk(f'{prefix}/{key}' if prefix else str(key), value)

    if isinstance(doc, dict):
        walk('', doc)
    return out


def node_pattern_matches(pattern: str, fqn: str) -> bool:
    """Whether a params-file section key (``controller``, ``/ns/controller``, ``/**``,
    ``/**/controller``, ``/*/controller``) applies to the fully qualified node name ``fqn``, with
    rcl's wildcards: ``*`` one namespace token, ``**`` any number of them. A key without a leading
    ``/`` is relative to ``/``."""
    pat = [p for p in pattern.replace('//', '/').strip('/').split('/') if p]
    name = [p for p in fqn.strip('/').split('/') if p]

    def match(i: int, j: int) -> bool:
        if i == len(pat):
            return j == len(name)
        if pat[i] == '**':
            return any(match(i + 1, k) for k in range(j, len(name) + 1))
        if j == len(name):
            return False
        return (pat[i] == '*' or pat[i] == name[j]) and match(i + 1, j + 1)

    return match(0, 0)
