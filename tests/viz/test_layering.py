"""The package layout follows the data flow, mocap -> features -> manifold -> dynamics -> control ->
evaluation, with viz a drawing package below manifold: a package never imports one above it, and
no modules import each other in a cycle (imports under TYPE_CHECKING included)."""

from __future__ import annotations

import ast
from pathlib import Path

import motionmanifold

ROOT = Path(motionmanifold.__file__).parent
LAYERS = ("mocap", "features", "viz", "manifold", "dynamics", "control", "evaluation")


def _module(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports() -> dict[str, set[str]]:
    """Module (dotted, relative to the package) -> the package's modules it imports."""
    found: dict[str, set[str]] = {}
    for path in ROOT.rglob("*.py"):
        mod = _module(path)
        here = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.level > 0:
                base = here[: len(here) - (node.level - 1)]
                target = ".".join([*base, *(node.module.split(".") if node.module else [])])
                names = [f"{target}.{a.name}" if target else a.name for a in node.names]
                # ``from . import x`` imports module x; ``from .m import y`` imports module m
                deps.update(n for n in names if (ROOT / (n.replace(".", "/") + ".py")).is_file())
                if target:
                    deps.add(target)
            elif isinstance(node, ast.Import):
                deps.update(
                    a.name.removeprefix("motionmanifold.")
                    for a in node.names
                    if a.name.startswith("motionmanifold.")
                )
        found[mod] = {d for d in deps if d and d != mod}
    return found


def test_no_package_imports_one_above_it() -> None:
    wrong = [
        f"{mod} imports {dep}"
        for mod, deps in _imports().items()
        for dep in deps
        if mod.split(".")[0] in LAYERS
        and dep.split(".")[0] in LAYERS
        and LAYERS.index(dep.split(".")[0]) > LAYERS.index(mod.split(".")[0])
    ]
    assert wrong == []


def test_no_modules_import_each_other() -> None:
    graph = _imports()
    cycles: list[list[str]] = []

    def visit(mod: str, stack: list[str]) -> None:
        for dep in sorted(graph.get(mod, ())):
            if dep in stack:
                cycles.append([*stack[stack.index(dep) :], dep])
            elif dep not in done:
                visit(dep, [*stack, dep])
        done.add(mod)

    done: set[str] = set()
    for mod in sorted(graph):
        if mod not in done:
            visit(mod, [mod])
    assert cycles == []


def test_the_checks_see_the_imports() -> None:
    # the walk must find what is there, or the two tests above would pass on nothing
    graph = _imports()
    assert "viz.backend" in graph["viz.manifold_plot"]
    assert "evaluation.report" in graph["evaluation.reproduce"]
    assert "evaluation.experiments" in graph["evaluation.types"]


def test_the_facades_stay_on_top_and_the_server_calls_only_the_api() -> None:
    """api.py and cli.py sit beside each other over the packages, which import neither; the server
    package is a layer over the public API alone (its own modules and ``api``, nothing below)."""
    graph = _imports()
    on_top = ("api", "cli", "server")
    entry = ("", "__main__")  # the package's lazy re-export of the API, and `python -m`
    wrong = [
        f"{mod} imports {dep}"
        for mod, deps in graph.items()
        for dep in deps
        if mod.split(".")[0] not in (*on_top, *entry) and dep.split(".")[0] in on_top
    ]
    assert wrong == []
    server = {mod: deps for mod, deps in graph.items() if mod.split(".")[0] == "server"}
    assert {"server.app", "server.stage", "server.protocol"} <= set(server)
    below = [
        f"{m} imports {d}"
        for m, deps in server.items()
        for d in deps
        if d.split(".")[0] not in ("server", "api")
    ]
    assert below == []
    assert "api" in server["server.stage"]
