"""docs/architecture.md holds for the imports: no import circle, and every package imports only the layers
below it (module-level and function-level imports, read with ``ast`` from the source, nothing imported).

The layers, bottom first (the table ``LAYERS`` restates docs/architecture.md's):

* the base modules ``aniso_rl.keys``, ``validation``, ``precision``, ``machine``, ``files``, ``folder_lock``,
  ``goal_costs``: no subpackage;
* ``objectives`` and ``modules``: the base only (LeWMLoss takes the world model as an argument);
* ``theory``: ``objectives``; ``envs`` (the TorchRL glue): ``modules``;
* ``data``: ``envs``; ``planners``: ``envs`` and ``modules``; ``training``: ``objectives`` and ``modules``;
* ``eval``: any of them.

``aniso_envs`` (the repository's ``envs/``) imports nothing of ``aniso_rl``, and the library imports
nothing of ``recipes``, ``benchmarks`` or ``tests``.
"""

from __future__ import annotations

import ast
from pathlib import Path
from typing import NamedTuple

import pytest

ROOT = Path(__file__).resolve().parents[1]
BASE = frozenset({"aniso_rl", "keys", "validation", "precision", "machine", "files", "folder_lock", "goal_costs"})
#: package -> the packages it may import (besides its own modules and the base)
LAYERS: dict[str, frozenset[str]] = {
    **{base: frozenset() for base in BASE},
    "objectives": frozenset(),
    "modules": frozenset(),
    "theory": frozenset({"objectives"}),
    "envs": frozenset({"modules"}),
    "data": frozenset({"envs"}),
    "planners": frozenset({"envs", "modules"}),
    "training": frozenset({"objectives", "modules"}),
    "eval": frozenset({"objectives", "modules", "theory", "envs", "data", "planners", "training"}),
}
NOT_IMPORTED = ("recipes", "benchmarks", "tests", "conftest")


class Edge(NamedTuple):
    source: str  # the importing module
    target: str  # the imported module (``from pkg import name``: ``pkg.name`` where that is a module)
    line: int
    module_level: bool  # False: inside a function (runs when it is called)

    def __str__(self) -> str:
        where = "module level" if self.module_level else "in a function"
        return f"{self.source} -> {self.target} (line {self.line}, {where})"


def _modules(package_dir: Path, package: str) -> dict[str, Path]:
    out = {}
    for path in sorted(package_dir.rglob("*.py")):
        parts = [package, *path.relative_to(package_dir).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules(ROOT / "aniso_rl", "aniso_rl")


def _imports(name: str, path: Path, known: dict[str, Path]) -> list[Edge]:
    """Every import statement of a module: ``(source, target, line, module_level)``; targets outside
    ``known`` keep their dotted name (``torch.nn``)."""
    is_package = path.name == "__init__.py"
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    edges: list[Edge] = []

    def visit(node: ast.AST, module_level: bool) -> None:
        for child in ast.iter_child_nodes(node):
            in_function = isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                edges.extend(Edge(name, alias.name, child.lineno, module_level) for alias in child.names)
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = name.split(".") if is_package else name.split(".")[:-1]
                    base = base[: len(base) - (child.level - 1)]
                    origin = ".".join(base + ([child.module] if child.module else []))
                else:
                    origin = child.module or ""
                for alias in child.names:
                    full = f"{origin}.{alias.name}"
                    edges.append(Edge(name, full if full in known else origin, child.lineno, module_level))
            visit(child, module_level and not in_function)

    visit(tree, True)
    return list(dict.fromkeys(edges))  # ``from pkg import a, b``: one edge to pkg


EDGES = [e for name, path in MODULES.items() for e in _imports(name, path, MODULES)]
INTERNAL = [e for e in EDGES if e.target in MODULES and e.target != e.source]


def _package(module: str) -> str:
    """``aniso_rl.eval.planning`` -> ``eval``; ``aniso_rl.keys`` -> ``keys``; ``aniso_rl`` -> ``aniso_rl``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def _graph(edges: list[Edge]) -> dict[str, set[str]]:
    """Import edges, plus the packages an import runs first: importing ``aniso_rl.envs.factory`` from outside
    ``aniso_rl.envs`` runs ``aniso_rl/envs/__init__.py`` (from inside, that package is already importing)."""
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for e in edges:
        parts = e.target.split(".")
        for i in range(1, len(parts) + 1):
            target = ".".join(parts[:i])
            if target != e.source and not e.source.startswith(target + "."):
                graph[e.source].add(target)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                connect(w)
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
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return out


def _cycle_report(cycles: list[list[str]], edges: list[Edge]) -> str:
    lines = []
    for component in cycles:
        members = set(component)
        lines.append("circle of " + ", ".join(component) + ":")
        lines += [f"  {e}" for e in edges if e.source in members
                  and any(t in members for t in _graph([e])[e.source])]
    return "\n".join(lines)


def test_the_parser_sees_the_imports():
    # a broken parse would pass every check below with nothing checked
    assert {"aniso_rl.planners.cem", "aniso_rl.objectives.lewm", "aniso_rl.modules.world_model"} <= set(MODULES)
    assert any(e.source == "aniso_rl.planners.mpc" and e.target == "aniso_rl.envs.model_based" and e.module_level
               for e in INTERNAL)
    assert any(not e.module_level for e in INTERNAL)  # function-level imports are read too
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_circle_at_module_level():
    module_level = [e for e in INTERNAL if e.module_level]
    cycles = _cycles(_graph(module_level))
    assert not cycles, "module-level import circles:\n" + _cycle_report(cycles, module_level)


def test_no_import_circle_counting_the_imports_inside_functions():
    # a function-level import that closes a circle (world_model <-> lewm_checkpoint) hides a design
    # circle that the first import of the function runs into
    cycles = _cycles(_graph(INTERNAL))
    assert not cycles, "import circles (function-level imports included):\n" + _cycle_report(cycles, INTERNAL)


def test_every_package_imports_only_the_layers_below_it():
    assert set(LAYERS) == {_package(m) for m in MODULES}, "a package docs/architecture.md does not place"
    bad = [e for e in INTERNAL if (source := _package(e.source)) != (target := _package(e.target))
           and target not in BASE and target not in LAYERS[source]]
    assert not bad, "imports across the layers of docs/architecture.md:\n" + "\n".join(f"  {e}" for e in bad)


def test_only_eval_imports_the_planners_and_nothing_imports_eval():
    bad = [e for e in INTERNAL if (_package(e.target) == "planners" and _package(e.source) not in ("planners", "eval"))
           or (_package(e.target) == "eval" and _package(e.source) != "eval")]
    assert not bad, "only aniso_rl.eval imports the planners; nothing imports eval:\n" + "\n".join(
        f"  {e}" for e in bad)


@pytest.mark.parametrize("top", NOT_IMPORTED)
def test_the_library_imports_no_recipe_benchmark_or_test(top):
    bad = [e for e in EDGES if e.target == top or e.target.startswith(top + ".")]
    assert not bad, "\n".join(f"  {e}" for e in bad)


def test_the_environments_know_nothing_of_the_library():
    envs = _modules(ROOT / "envs", "aniso_envs")
    bad = [e for name, path in envs.items() for e in _imports(name, path, envs)
           if e.target == "aniso_rl" or e.target.startswith("aniso_rl.")]
    assert not bad, "aniso_envs imports aniso_rl:\n" + "\n".join(f"  {e}" for e in bad)
