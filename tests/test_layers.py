"""The house's layering (`exojax.layers`): no module imports a higher layer, and no import cycle,
counting imports inside functions as well as at the top of a module."""

from __future__ import annotations

import ast
import pathlib

from exojax.layers import LAYERS

PACKAGE = pathlib.Path(__file__).resolve().parent.parent / "exojax"


def _modules() -> dict[str, pathlib.Path]:
    found = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found[".".join(parts)] = path
    return found


MODULES = _modules()


def _imports(name: str, path: pathlib.Path) -> set[str]:
    """The exojax modules `name` imports, wherever in the file the import stands."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([node.module] if node.module else []))
            for a in node.names:
                full = f"{base}.{a.name}"
                out.add(full if full in MODULES else base)
    return {m for m in out if m.split(".")[0] == "exojax" and m != name}


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def layer(name: str) -> int:
    """The index in LAYERS of the longest entry that is `name` or a package above it."""
    matches = [
        i for i, prefix in enumerate(LAYERS) if name == prefix or name.startswith(prefix + ".")
    ]
    assert matches, f"{name} is in no layer of exojax.layers"
    return max(matches, key=lambda i: len(LAYERS[i]))


def test_every_module_has_a_layer():
    """Every module of the package falls in a declared layer."""
    for name in MODULES:
        layer(name)


def test_no_module_imports_a_higher_layer():
    """A module imports only its own layer and the layers below it."""
    upward = sorted(
        f"{name} ({LAYERS[layer(name)]}) imports {dep} ({LAYERS[layer(dep)]})"
        for name, deps in GRAPH.items()
        for dep in deps
        if dep in MODULES and layer(dep) > layer(name)
    )
    assert not upward, "\n".join(upward)


def test_no_import_cycle():
    """The module import graph has no cycle."""
    state: dict[str, int] = {}
    cycles = []

    def visit(name, path):
        state[name] = 1
        for dep in sorted(GRAPH.get(name, ())):
            if dep not in MODULES:
                continue
            if state.get(dep) == 1:
                cycles.append(" -> ".join([*path[path.index(dep) :], dep]))
            elif dep not in state:
                visit(dep, [*path, dep])
        state[name] = 2

    for name in sorted(MODULES):
        if name not in state:
            visit(name, [name])
    assert not cycles, "\n".join(cycles)


def test_the_check_sees_function_local_and_relative_imports(tmp_path):
    """The walk reads an import inside a function and a relative one, so neither hides an edge."""
    source = tmp_path / "m.py"
    source.write_text("def f():\n    from exojax.cli import main\n    from ..runs import jsonio\n")
    found = _imports("exojax.core.m", source)
    assert "exojax.cli" in found and "exojax.runs.jsonio" in found
