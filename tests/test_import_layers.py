"""Import layers of the library, read from the source with ``ast`` (nothing is imported).

Every ``import`` / ``from ... import`` of a module counts, at module level or inside a function, except those under
``if TYPE_CHECKING:``, and so does a string constant that names a module of ours (``"gcpgp_opt.x.y"`` or
``"gcpgp_opt.x.y:attribute"``: what the CLI and the planner registry import by name). The rules:

- no import cycle between modules of ``gcpgp_opt`` (a module importing its own package's ``__init__`` aside);
- ``gcpgp_opt.commands`` (the CLI's subcommands) is imported only by ``gcpgp_opt.cli`` and by other commands;
- the package root ``gcpgp_opt`` (the public API) is imported by no module of the library;
- ``solvers`` (the standalone QP / trajectory solvers) never imports ``gcpgp_opt``.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("gcpgp_opt", "solvers")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    out: dict[str, Path] = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            out[_module_name(path)] = path
    return out


MODULES = _modules()


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _import_nodes(node: ast.AST) -> Iterator[ast.Import | ast.ImportFrom]:
    for child in ast.iter_child_nodes(node):
        # the body of ``if TYPE_CHECKING:`` never runs; its ``else:`` does
        children = child.orelse if isinstance(child, ast.If) and _is_type_checking(child.test) else [child]
        for c in children:
            if isinstance(c, (ast.Import, ast.ImportFrom)):
                yield c
            else:
                yield from _import_nodes(c)


def _resolve(name: str) -> str | None:
    """The module of ours that ``name`` denotes (the longest known prefix), or None for a third-party one."""
    parts = name.split(".")
    while parts:
        candidate = ".".join(parts)
        if candidate in MODULES:
            return candidate
        parts.pop()
    return None


def _imports(module: str) -> set[str]:
    """The modules of ours that ``module`` imports."""
    path = MODULES[module]
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out: set[str] = set()
    for node in _import_nodes(tree):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        else:
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            # ``from pkg import name``: the submodule pkg.name when there is one, else pkg itself
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in MODULES else base for alias in node.names]
        for target in targets:
            resolved = _resolve(target)
            if resolved is not None and resolved != module:
                out.add(resolved)
    # dynamic imports: a string that names one of our modules, "pkg.module" or "pkg.module:attribute"
    # (importlib.import_module in the CLI, the planner registry)
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            name = node.value.partition(":")[0]
            if name in MODULES and name != module and "." in name:
                out.add(name)
    return out


GRAPH = {module: _imports(module) for module in MODULES}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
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
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def _within(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def test_the_parser_sees_known_edges() -> None:
    assert "gcpgp_opt.benchmark.results" in GRAPH["gcpgp_opt.benchmark.report"]  # module level
    assert "gcpgp_opt.planners.registry" in GRAPH["gcpgp_opt.benchmark.runner"]  # inside a function
    assert "gcpgp_opt.sim.history" in GRAPH["gcpgp_opt.benchmark.results"]


# Edges that close a cycle and are accepted, with the reason. Each must still exist (else delete it here).
ACCEPTED_CYCLE_EDGES: dict[tuple[str, str], str] = {
    ("gcpgp_opt.opt.planner", "gcpgp_opt.planners.registry"): (
        "the gcpgp-opt planner builds its predictor planner by registry name inside a method; the registry names "
        "gcpgp-opt among the planners it builds"
    ),
}


def test_no_import_cycles() -> None:
    graph = {
        m: {t for t in targets if _within(t, "gcpgp_opt") and not _is_parent_package(t, m)}
        for m, targets in GRAPH.items()
        if _within(m, "gcpgp_opt")
    }
    for (src, dst), _reason in ACCEPTED_CYCLE_EDGES.items():
        assert dst in graph[src], f"{src} no longer imports {dst}: drop it from ACCEPTED_CYCLE_EDGES"
        graph[src].discard(dst)
    cycles = _cycles(graph)
    details = [
        "cycle: " + ", ".join(f"{a} -> {b}" for a in component for b in sorted(graph[a]) if b in component)
        for component in cycles
    ]
    assert not cycles, "import cycles (the edges inside each):\n" + "\n".join(details)


def _is_parent_package(target: str, module: str) -> bool:
    return module.startswith(target + ".")


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _within(m, "gcpgp_opt")))
def test_only_the_cli_imports_commands(module: str) -> None:
    if module == "gcpgp_opt.cli" or _within(module, "gcpgp_opt.commands"):
        return
    bad = sorted(t for t in GRAPH[module] if _within(t, "gcpgp_opt.commands"))
    assert not bad, f"{module} imports the CLI's commands: {bad}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _within(m, "gcpgp_opt") and m != "gcpgp_opt"))
def test_the_library_does_not_import_the_public_api(module: str) -> None:
    assert "gcpgp_opt" not in GRAPH[module], f"{module} imports the package root gcpgp_opt (the public API)"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _within(m, "solvers")))
def test_solvers_do_not_import_gcpgp_opt(module: str) -> None:
    path = MODULES[module]
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = [
        alias.name if isinstance(node, ast.Import) else (node.module or "")
        for node in ast.walk(tree)
        if isinstance(node, (ast.Import, ast.ImportFrom))
        for alias in (node.names if isinstance(node, ast.Import) else node.names[:1])
    ]
    bad = sorted(n for n in names if _within(n, "gcpgp_opt"))
    assert not bad, f"{module} imports {bad}"
