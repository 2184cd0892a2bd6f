"""The reference tables of docs/interfaces.md, generated from the code (the one source):
``python -m quad_ftc_experiment.config.docs_tables [--write docs/interfaces.md]`` prints them (or
rewrites the marked blocks of the file); tests/test_packaging.py checks the docs.

* the topic table: :func:`quad_ftc_common.topics.markdown_table`;
* one parameter table per node: every field of the node's parameter dataclasses, its default, and
  the comment of its line in the source (units and meaning are written there, once); the
  controller node's with its default core (iifc: ControllerParams, also smc's and oracle's);
* one table per built-in core with a params dataclass of its own (:data:`CORE_TABLES`: pid,
  indi): the parameters the controller node declares instead of ControllerParams' for it;
* the link node's parameters (:func:`link_parameter_table`).
"""

from __future__ import annotations

import inspect
import re

from quad_ftc_common.link import DIRECTIONS, LinkParams, LinkRelaySettings
from quad_ftc_common.params import defaults
from quad_ftc_common.topics import markdown_table
from quad_ftc_control import registry
from quad_ftc_experiment.config.scenario import NODE_NAMES, node_defaults, parameter_classes

CORE_TABLES = ('pid', 'indi')  # built-in cores whose params dataclass is not ControllerParams

_FIELD = re.compile(r'^\s+(\w+)\s*:[^=]*=.*?#\s?(.*)$')
_MORE = re.compile(r'^\s+#\s?(.*)$')


def field_comments(cls) -> dict[str, str]:
    """``{field: its source comment}`` (a comment-only line right after a field continues it),
    inherited fields too (a base class's, e.g. the reference fields of ReferenceParams)."""
    out: dict[str, str] = {}
    for base in reversed(cls.__mro__):
        if base is not object and '__dataclass_fields__' in vars(base):
            out.update(_own_field_comments(base))
    return out


def _own_field_comments(cls) -> dict[str, str]:
    """:func:`field_comments` of the fields written in ``cls``'s own source."""
    out: dict[str, str] = {}
    last = None
    for line in inspect.getsource(cls).splitlines():
        m = _FIELD.match(line)
        if m:
            last = m.group(1)
            out[last] = m.group(2).strip()
            continue
        m = _MORE.match(line)
        if (
            m
            and last is not None
            and out.get(last) is not None
            and not line.strip().startswith('# ---')
        ):
            out[last] += ' ' + m.group(1).strip()
            continue
        last = None
    return out


def _default_text(value) -> str:
    if isinstance(value, str):
        return f"`'{value}'`"
    if isinstance(value, tuple):
        return '`[' + ', '.join(repr(v) for v in value) + ']`'
    return f'`{value!r}`'


def parameter_table(node: str, controller: str | None = None, only=None) -> str:
    """The rows of every parameter ``node`` declares (for the controller node: with the
    registered ``controller``), in declaration order; ``only``: just these names."""
    classes = parameter_classes(node, controller)
    if node == 'controller':  # the name is the node's setting, not the core's law field
        classes = classes[::-1]
    comments = [(cls, field_comments(cls), set(defaults(cls))) for cls in classes]
    lines = ['| parameter | default | meaning |', '|---|---|---|']
    for name, value in node_defaults(node, controller).items():
        if only is not None and name not in only:
            continue
        cls, text = next((c, t.get(name, '')) for c, t, names in comments if name in names)
        text = text.replace('|', '\\|')
        lines.append(f'| `{name}` | {_default_text(value)} | {text} ({cls.__name__}) |')
    return '\n'.join(lines) + '\n'


def core_parameter_table(controller: str) -> str:
    """The controller node's parameters of a core's own (without the node's settings)."""
    return parameter_table(
        'controller', controller, only=registry.resolve(controller).parameter_defaults()
    )


def link_parameter_table() -> str:
    """The link node's parameters: its settings, then each LinkParams field once for both
    directions (``imu.<field>`` and ``thrust_cmd.<field>``, each with its own value)."""
    lines = ['| parameter | default | meaning |', '|---|---|---|']
    for cls, prefixes in (
        (LinkRelaySettings, ('',)),
        (LinkParams, tuple(f'{prefix}.' for prefix, *_ in DIRECTIONS)),
    ):
        comments = field_comments(cls)
        for name, value in defaults(cls).items():
            names = ' / '.join(f'`{prefix}{name}`' for prefix in prefixes)
            text = comments.get(name, '').replace('|', '\\|')
            lines.append(f'| {names} | {_default_text(value)} | {text} ({cls.__name__}) |')
    return '\n'.join(lines) + '\n'


def blocks() -> dict[str, str]:
    """``{marker name: table}`` of every generated block of docs/interfaces.md."""
    out = {'topic table': markdown_table()}
    for node in NODE_NAMES:
        out[f'{node} parameters'] = parameter_table(node)
    for controller in CORE_TABLES:
        out[f'{controller} parameters'] = core_parameter_table(controller)
    out['link parameters'] = link_parameter_table()
    return out


def markers(name: str) -> tuple[str, str]:
    return f'<!-- {name}: begin -->\n', f'<!-- {name}: end -->'


def stale_blocks(text: str) -> list[str]:
    """Names of the generated blocks of ``text`` that differ from the code (or are missing)."""
    out = []
    for name, table in blocks().items():
        begin, end = markers(name)
        if (
            begin not in text
            or end not in text
            or text.split(begin, 1)[1].split(end, 1)[0] != table
        ):
            out.append(name)
    return out


def rewrite(text: str) -> str:
    for name, table in blocks().items():
        begin, end = markers(name)
        i, j = text.index(begin) + len(begin), text.index(end)
        text = text[:i] + table + text[j:]
    return text


def main(argv=None) -> int:
    import argparse
    from pathlib import Path
    import sys

    ap = argparse.ArgumentParser(prog='docs_tables', description=__doc__.split('\n\n')[0])
    ap.add_argument('--write', type=Path, help='rewrite the marked blocks of this file')
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    if args.write:
        args.write.write_text(rewrite(args.write.read_text()))
        return 0
    for name, table in blocks().items():
        begin, end = markers(name)
        print(f'{begin}{table}{end}\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
