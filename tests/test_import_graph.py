"""The layering of the packages, checked on the source: ``lineup ← jobs ← {service, worker}``.

Every ``import`` statement of every module is read with :mod:`ast` -- function-local
ones included, since a lazy import is still a dependency -- and resolved to the module
it names. The rules (docs/architecture.md says why each boundary exists):

* ``lineup`` (library + CLI) imports none of ``jobs``, ``service``, ``worker`` and no
  web or queue framework;
* ``jobs`` (the shared core) imports neither ``service`` nor ``worker``;
* ``service`` and ``worker`` never import each other;
* ``lineup_client`` imports nothing of ours (integrations install it alone);
* no cycle between modules anywhere.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("lineup", "lineup_client", "jobs", "service", "worker")

#: package -> the packages (ours and frameworks) it must never import
FORBIDDEN: dict[str, set[str]] = {
    "lineup": {"jobs", "service", "worker", "lineup_client", "fastapi", "starlette",
               "celery", "kombu", "redis", "uvicorn"},
    "jobs": {"service", "worker", "fastapi", "starlette"},
    "service": {"worker"},
    "worker": {"service", "fastapi", "starlette"},
    "lineup_client": {"lineup", "jobs", "service", "worker"},
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _sources() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in (REPO / pkg).rglob("*.py"):
            out[_module_name(path)] = path
    return out


def _imports(module: str, path: Path) -> set[str]:
    """Absolute names of everything ``module`` imports (relative imports resolved)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_pkg = path.name == "__init__.py"
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                base = base if is_pkg else base[:-1]
                base = base[: len(base) - (node.level - 1)]
                stem = ".".join([*base, node.module] if node.module else base)
            else:
                stem = node.module or ""
            names.add(stem)
            # `from pkg import module` imports a module, not just a name
            names.update(f"{stem}.{a.name}" for a in node.names)
    return names


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    """module -> the modules of ours it imports (names that are not modules dropped)."""
    src = _sources()
    return {m: {n for n in _imports(m, p) if n in src and n != m} for m, p in src.items()}


@pytest.fixture(scope="module")
def raw_imports() -> dict[str, set[str]]:
    return {m: _imports(m, p) for m, p in _sources().items()}


def test_the_walker_sees_known_edges(graph: dict[str, set[str]]) -> None:
    # a walker that found nothing would pass every rule below
    assert "jobs.records" in graph["jobs.dispatch"]
    assert "jobs.config" in graph["service.main"]
    assert "lineup.meshio" in graph["lineup.cli"]  # a function-local import
    assert "worker.runner" in graph["worker.tasks"]


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_forbidden_edge(package: str, raw_imports: dict[str, set[str]]) -> None:
    bad = sorted(
        f"{mod} imports {name}"
        for mod, names in raw_imports.items()
        if mod.split(".")[0] == package
        for name in names
        if name.split(".")[0] in FORBIDDEN[package]
    )
    assert not bad, "\n".join(bad)


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, it = work[-1]
            nxt = next(it, None)
            if nxt is not None:
                if nxt not in index:
                    index[nxt] = low[nxt] = counter
                    counter += 1
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(sorted(graph[nxt]))))
                elif nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == node:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def test_cycle_finder_finds_a_cycle() -> None:
    g = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(g) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle(graph: dict[str, set[str]]) -> None:
    # a package's __init__ importing its own submodules is not a cycle of layers
    g = {m: {n for n in deps if not m.startswith(n + ".")} for m, deps in graph.items()}
    assert _cycles(g) == []
