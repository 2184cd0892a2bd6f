"""The layout rules of ros2_ws/src, read from the code (imports inside functions count): no import
cycle between modules, no import of another module's ``_private`` names, and the experiment
package's subpackages importing only downwards, in the order docs/interfaces.md gives. And no
function in ros2_ws/src, tests or scripts of 80 lines or more, but the allowed ones."""

import ast
from pathlib import Path

from helpers import ROOT, SRC
import pytest

pytestmark = pytest.mark.unit

# quad_ftc_experiment's subpackages, lowest first (docs/interfaces.md, "Packages")
EXPERIMENT_LAYERS = (
    'config',
    'host',
    'bags',
    'nodes',
    'analysis',
    'runner',
    'conform',
    'sweep',
    'calibrate',
    'bench',
)


def module_files() -> dict[str, Path]:
    """Dotted module name -> file, for every module of every package (tests and setup.py aside)."""
    found = {}
    for path in sorted(SRC.glob('*/*/**/*.py')):
        rel = path.relative_to(SRC)
        if rel.parts[1] in ('test', 'build') or path.name == 'setup.py':
            continue
        parts = list(rel.with_suffix('').parts[1:])
        if parts[-1] == '__init__':
            parts = parts[:-1]
        found['.'.join(parts)] = path
    return found


def imported_names(name: str, path: Path) -> list[tuple[str, str | None]]:
    """(module, imported name or None) for each import of a module, absolute or relative."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(a.name, None) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                package = name.split('.') if path.name == '__init__.py' else name.split('.')[:-1]
                package = package[: len(package) - node.level + 1]
                base = '.'.join(package + ([node.module] if node.module else []))
            out += [(base, a.name) for a in node.names]
    return out


def import_graph() -> tuple[dict[str, set[str]], list[str]]:
    """Module -> the modules of ros2_ws/src it imports; and the private names imported."""
    modules = module_files()
    graph, private = {}, []
    for name, path in modules.items():
        deps = set()
        for module, imported in imported_names(name, path):
            if imported and f'{module}.{imported}' in modules:
                deps.add(f'{module}.{imported}')  # `from pkg import submodule`
            elif module in modules:
                deps.add(module)
                if (
                    imported
                    and imported.startswith('_')
                    and not imported.startswith('__')
                    and module != name
                ):
                    private.append(f'{name} imports {module}.{imported}')
        graph[name] = deps - {name}
    return graph, private


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), a package's __init__
    importing its own submodule aside."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return [c for c in found if not (len(c) == 2 and c[1].startswith(c[0] + '.'))]


def test_the_cycle_finder_finds_a_cycle_and_a_clean_graph_has_none():
    assert cycles({'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': {'a'}}) == [['a', 'b', 'c']]
    assert cycles({'a': {'b'}, 'b': {'c'}, 'c': set()}) == []


def test_no_import_cycle_in_ros2_ws_src():
    graph, _ = import_graph()
    assert len(graph) > 40, 'the module scan found too little'
    assert cycles(graph) == []


def test_no_module_imports_another_modules_private_names():
    _, private = import_graph()
    assert private == []


def test_experiment_subpackages_import_only_downwards():
    graph, _ = import_graph()
    layer = {name: i for i, name in enumerate(EXPERIMENT_LAYERS)}
    upward = []
    for module, deps in graph.items():
        parts = module.split('.')
        if parts[0] != 'quad_ftc_experiment' or len(parts) < 3:
            continue
        for dep in deps:
            dparts = dep.split('.')
            if (
                dparts[0] == 'quad_ftc_experiment'
                and len(dparts) >= 2
                and dparts[1] in layer
                and layer[dparts[1]] > layer[parts[1]]
            ):
                upward.append(f'{module} imports {dep}')
    assert upward == []


def test_every_experiment_subpackage_is_in_the_layer_order_and_the_docs():
    pkg = SRC / 'quad_ftc_experiment' / 'quad_ftc_experiment'
    found = sorted(p.parent.name for p in pkg.glob('*/__init__.py'))
    assert found == sorted(EXPERIMENT_LAYERS)
    assert not [p.name for p in pkg.glob('*.py') if p.name != '__init__.py'], (
        'modules beside the subpackages'
    )
    docs = (ROOT / 'docs' / 'interfaces.md').read_text()
    rows = [
        line.split('`')[1]
        for line in docs.splitlines()
        if line.startswith('| `') and line.split('`')[1] in EXPERIMENT_LAYERS
    ]
    assert tuple(rows) == EXPERIMENT_LAYERS


# -- function length ------------------------------------------------------------------------------
MAX_FUNCTION_LINES = 80  # a function or method of this many lines or more is split into steps

# (file under the repository, qualified name) of the functions allowed to be longer
LONG_FUNCTIONS_ALLOWED = {
    # the plant's hot path, inlined on local floats on purpose (its docstring says why)
    ('ros2_ws/src/quad_ftc_sim/quad_ftc_sim/plant.py', 'Plant._integrate'),
}


def function_lengths(tree: ast.AST, prefix: str = '') -> dict[str, int]:
    """Qualified name (``Class.method``, ``outer.inner``) -> lines (end_lineno - lineno + 1) of
    every function and method of a module, nested ones included."""
    out = {}
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            name = prefix + node.name
            if not isinstance(node, ast.ClassDef):
                out[name] = node.end_lineno - node.lineno + 1
            out.update(function_lengths(node, name + '.'))
        else:
            out.update(function_lengths(node, prefix))
    return out


def long_functions() -> dict[tuple[str, str], int]:
    """(file, qualified name) -> lines of every function of ros2_ws/src, tests and scripts of
    MAX_FUNCTION_LINES or more (build output aside)."""
    found = {}
    files = [p for d in (SRC, ROOT / 'tests', ROOT / 'scripts') for p in sorted(d.rglob('*.py'))]
    for path in files:
        rel = path.relative_to(ROOT)
        if 'build' in rel.parts or any(part.endswith('.egg-info') for part in rel.parts):
            continue
        for name, lines in function_lengths(ast.parse(path.read_text())).items():
            if lines >= MAX_FUNCTION_LINES:
                found[(rel.as_posix(), name)] = lines
    return found


def test_the_length_measure_counts_every_line_of_nested_functions_and_methods():
    source = (
        'def f():\n    def g():\n        pass\n    return g\n\n\n'
        'class C:\n    async def m(self):\n        x = 1\n\n        return x\n'
    )
    assert function_lengths(ast.parse(source)) == {'f': 4, 'f.g': 2, 'C.m': 4}


def test_no_function_is_80_lines_or_longer_but_the_allowed_ones():
    too_long = [
        f'{path}: {name} ({lines} lines)'
        for (path, name), lines in long_functions().items()
        if (path, name) not in LONG_FUNCTIONS_ALLOWED
    ]
    assert too_long == []


def test_every_allowed_long_function_is_still_long():
    # an allowance left behind after its function was split or removed is taken out of the set
    assert sorted(LONG_FUNCTIONS_ALLOWED - set(long_functions())) == []
