"""The layering of the packages, checked on the source:
``lineup ← jobs ← {service, worker} ← lineup_server``.

A dependency is anything that makes one of our modules load or start another, or
that names it. The walker reads, for every module of every package:

* ``import`` / ``from ... import`` statements (:mod:`ast`; function-local ones
  included, since a lazy import is still a dependency; relative ones resolved);
* ``importlib.import_module("x")`` / ``import_module("x")`` / ``__import__("x")``
  with a literal name;
* every string constant -- docstrings included -- that names one of our modules in
  dotted form (``worker.celery_app``, ``service.main:create_app`` as a uvicorn
  factory, ``include=["worker.tasks"]``, ``lineup_server.cli``): a module that names
  another by string depends on it as surely as one that imports it;
* ``-A module`` / ``--app module`` / ``-m module`` in a command line, as one string or
  as the items of a list or tuple (``["celery", "-A", "worker.celery_app"]``);
* the entry points of the pyproject files (``[project.scripts]``,
  ``[project.gui-scripts]``, ``[project.entry-points.*]``), attributed to the package
  that owns the distribution's commands: the root's to ``lineup_server`` (so the
  ``lineup`` script must target the composition root), the client's to
  ``lineup_client``.

The rules (docs/architecture.md says why each boundary exists):

* every edge goes down the layers of :data:`LAYERS` -- ``lineup`` names none of the
  others, ``jobs`` only ``lineup``, ``service`` and ``worker`` ``jobs`` and ``lineup``
  but never each other, ``lineup_server`` anything, ``lineup_client`` nothing of ours;
* no web or queue framework below where it belongs (:data:`FRAMEWORKS`);
* no cycle between packages, and no cycle between modules of code edges (docstrings
  are documentation, not a load order: they count for the layers only). Edges to an
  ancestor package count (``from . import x`` loads the package); only a package's
  ``__init__`` importing its own submodules is not a cycle. The one loop allowed is
  named in :data:`ALLOWED_LOOPS`.
"""

from __future__ import annotations

import ast
import re
import tomllib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("lineup", "lineup_client", "jobs", "service", "worker", "lineup_server")

#: package -> the packages of ours it may depend on (itself included)
LAYERS: dict[str, set[str]] = {
    "lineup": {"lineup"},
    "jobs": {"jobs", "lineup"},
    "service": {"service", "jobs", "lineup"},
    "worker": {"worker", "jobs", "lineup"},
    "lineup_server": set(PACKAGES),
    "lineup_client": {"lineup_client"},
}

#: package -> the frameworks it must never import
FRAMEWORKS: dict[str, set[str]] = {
    "lineup": {"fastapi", "starlette", "celery", "kombu", "redis", "uvicorn"},
    "jobs": {"fastapi", "starlette"},
    "worker": {"fastapi", "starlette"},
}

#: (module, module it names) -> why this one edge of a loop is allowed
ALLOWED_LOOPS: dict[tuple[str, str], str] = {
    ("worker.celery_app", "worker.tasks"): "Celery's include=['worker.tasks']: the app "
    "loads its tasks by name when a worker starts, and the tasks import the app",
}

#: pyproject file (relative to the repository) -> the package its entry points belong to
PYPROJECTS: dict[str, str] = {
    "pyproject.toml": "lineup_server",
    "lineup_client/pyproject.toml": "lineup_client",
}


@dataclass(frozen=True)
class Edge:
    """``source`` depends on ``target``: a module of ours, or (``ours`` False) the
    top-level name of an external import."""

    source: str
    target: str
    kind: str  # import | import_module | string | docstring | command line | entry point
    where: str  # file:line
    ours: bool = True

    def __str__(self) -> str:
        return f"{self.where}: {self.source} -> {self.target} ({self.kind})"


# --------------------------------------------------------------------------- walker


def module_index(root: Path, packages: Sequence[str]) -> dict[str, Path]:
    """Dotted module name -> source file, for every ``.py`` of ``packages`` under ``root``."""
    out: dict[str, Path] = {}
    for pkg in packages:
        for path in sorted((root / pkg).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def resolve(name: str, modules: Mapping[str, Path], *, min_parts: int = 1) -> str | None:
    """The longest dotted prefix of ``name`` that is one of ``modules`` (with at least
    ``min_parts`` components: ``lineup.lock`` names no module, only the word)."""
    parts = name.split(".")
    for n in range(len(parts), min_parts - 1, -1):
        if n and (cand := ".".join(parts[:n])) in modules:
            return cand
    return None


_LOADERS = {"import_module", "__import__"}
_APP_FLAGS = {"-A", "--app", "-m"}


class _Walker:
    """The edges of one module (see the module docstring for what counts)."""

    def __init__(self, module: str, path: Path, root: Path, modules: Mapping[str, Path],
                 packages: Sequence[str]) -> None:
        self.module, self.path, self.modules = module, path, modules
        self.rel = path.relative_to(root)
        self.is_pkg = path.name == "__init__.py"
        names = "|".join(sorted(map(re.escape, packages), key=len, reverse=True))
        # a dotted name starting at a word boundary that is not itself after a dot
        self.dotted = re.compile(rf"(?<![\w.])(?:{names})(?:\.[A-Za-z_]\w*)+")
        self.command = re.compile(r"(?:^|\s)(?:-A|--app|-m)(?:\s+|=)([A-Za-z_][\w.]*)")

    def edge(self, target: str, kind: str, node: ast.AST) -> Edge:
        return Edge(self.module, target, kind, f"{self.rel}:{getattr(node, 'lineno', 0)}")

    def named(self, name: str, kind: str, node: ast.AST, *, min_parts: int = 1) -> Iterator[Edge]:
        """An edge to the module ``name`` names, or to the external top-level name."""
        got = resolve(name, self.modules, min_parts=min_parts)
        if got is not None:
            yield self.edge(got, kind, node)
        elif kind in ("import", "import_module"):
            yield Edge(self.module, name.split(".")[0], kind, self.edge("", kind, node).where,
                       ours=False)

    def edges(self) -> Iterator[Edge]:
        tree = ast.parse(self.path.read_text(), filename=str(self.path))
        docstrings = {id(n.value) for n in ast.walk(tree)
                      if isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    yield from self.named(a.name, "import", node)
            elif isinstance(node, ast.ImportFrom):
                yield from self._import_from(node)
            elif isinstance(node, ast.Call):
                yield from self._loader_call(node)
            elif isinstance(node, ast.List | ast.Tuple):
                yield from self._command_list(node)
            elif isinstance(node, ast.Constant) and isinstance(node.value, str):
                kind = "docstring" if id(node) in docstrings else "string"
                for m in self.dotted.finditer(node.value):
                    yield from self.named(m.group(0), kind, node, min_parts=2)
                for m in self.command.finditer(node.value):
                    yield from self.named(m.group(1), "command line", node)

    def _import_from(self, node: ast.ImportFrom) -> Iterator[Edge]:
        if node.level:
            base = self.module.split(".")
            base = base if self.is_pkg else base[:-1]
            base = base[: len(base) - (node.level - 1)]
            stem = ".".join([*base, node.module] if node.module else base)
        else:
            stem = node.module or ""
        # `from pkg import x` loads pkg, and pkg.x when x is a module
        yield from self.named(stem, "import", node)
        for a in node.names:
            if f"{stem}.{a.name}" in self.modules:
                yield self.edge(f"{stem}.{a.name}", "import", node)

    def _loader_call(self, node: ast.Call) -> Iterator[Edge]:
        f = node.func
        name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""
        if name in _LOADERS and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            yield from self.named(node.args[0].value, "import_module", node)

    def _command_list(self, node: ast.List | ast.Tuple) -> Iterator[Edge]:
        items = [e.value if isinstance(e, ast.Constant) else None for e in node.elts]
        for flag, value in zip(items, items[1:], strict=False):
            if flag in _APP_FLAGS and isinstance(value, str):
                yield from self.named(value, "command line", node)


def entry_point_edges(root: Path, pyprojects: Mapping[str, str],
                      modules: Mapping[str, Path]) -> Iterator[Edge]:
    """``[project.scripts]`` and friends: ``owner -> module`` of each ``module:attr``."""
    for rel, owner in pyprojects.items():
        path = root / rel
        if not path.is_file():
            continue
        project = tomllib.loads(path.read_text()).get("project", {})
        tables = [project.get("scripts", {}), project.get("gui-scripts", {}),
                  *project.get("entry-points", {}).values()]
        for table in tables:
            for name, target in table.items():
                got = resolve(target.partition(":")[0].strip(), modules)
                if got is not None:
                    yield Edge(owner, got, "entry point", f"{rel}: {name}")


def scan(root: Path, packages: Sequence[str],
         pyprojects: Mapping[str, str] | None = None) -> list[Edge]:
    """Every edge of every module of ``packages`` (self-edges dropped)."""
    modules = module_index(root, packages)
    edges = [e for m, p in modules.items() for e in _Walker(m, p, root, modules,
                                                            packages).edges()]
    edges += entry_point_edges(root, pyprojects or {}, modules)
    return sorted({e for e in edges if e.target != e.source},
                  key=lambda e: (e.source, e.target, e.kind, e.where))


# --------------------------------------------------------------------------- checks


def _top(name: str) -> str:
    return name.split(".")[0]


def layer_violations(edges: Sequence[Edge], layers: Mapping[str, set[str]]) -> list[str]:
    """Edges from a package to one that is not below it in ``layers``."""
    return [str(e) for e in edges
            if e.ours and _top(e.target) not in layers.get(_top(e.source), set())]


def framework_violations(edges: Sequence[Edge], frameworks: Mapping[str, set[str]]) -> list[str]:
    return [str(e) for e in edges
            if not e.ours and e.target in frameworks.get(_top(e.source), set())]


def _cycles(graph: Mapping[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one node (Tarjan, iterative)."""
    nodes = sorted(set(graph) | {n for deps in graph.values() for n in deps})
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    for root in nodes:
        if root in index:
            continue
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        work = [(root, iter(sorted(graph.get(root, ()))))]
        while work:
            node, it = work[-1]
            nxt = next(it, None)
            if nxt is not None:
                if nxt not in index:
                    index[nxt] = low[nxt] = len(index)
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(sorted(graph.get(nxt, ())))))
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
    return sorted(out)


def module_cycles(edges: Sequence[Edge],
                  allowed: Mapping[tuple[str, str], str] | None = None) -> list[list[str]]:
    """Cycles between modules over the code edges (no docstrings), ``allowed`` left out
    and a package's ``__init__`` importing its own submodules not counted."""
    graph: dict[str, set[str]] = {}
    for e in edges:
        if not e.ours or e.kind == "docstring" or (e.source, e.target) in (allowed or {}):
            continue
        if e.target.startswith(e.source + "."):  # pkg/__init__ -> pkg.sub
            continue
        graph.setdefault(e.source, set()).add(e.target)
    return _cycles(graph)


def package_cycles(edges: Sequence[Edge]) -> list[list[str]]:
    graph: dict[str, set[str]] = {}
    for e in edges:
        if e.ours and _top(e.source) != _top(e.target):
            graph.setdefault(_top(e.source), set()).add(_top(e.target))
    return _cycles(graph)


# --------------------------------------------------------------------------- the repository


@pytest.fixture(scope="module")
def edges() -> list[Edge]:
    return scan(REPO, PACKAGES, PYPROJECTS)


def _has(edges: Sequence[Edge], source: str, target: str, kind: str | None = None) -> bool:
    return any(e.source == source and e.target == target and kind in (None, e.kind)
               for e in edges)


def test_the_walker_sees_known_edges(edges: list[Edge]) -> None:
    # a walker that found nothing would pass every rule below
    assert _has(edges, "jobs.dispatch", "jobs.config", "import")
    assert _has(edges, "service.main", "jobs.config", "import")
    assert _has(edges, "lineup.cli.spectral", "lineup.meshio", "import")  # function-local
    assert _has(edges, "worker.tasks", "worker.celery_app", "import")
    assert _has(edges, "worker.celery_app", "worker.tasks", "string")  # Celery's include
    assert _has(edges, "service.cli", "service.main", "string")  # the uvicorn factory
    assert _has(edges, "lineup_server.embedded", "worker.celery_app")  # celery -A
    assert _has(edges, "lineup_server", "lineup_server.cli", "entry point")


@pytest.mark.parametrize("package", sorted(LAYERS))
def test_no_edge_against_the_layers(package: str, edges: list[Edge]) -> None:
    bad = layer_violations([e for e in edges if _top(e.source) == package], LAYERS)
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("package", sorted(FRAMEWORKS))
def test_no_framework_below_its_layer(package: str, edges: list[Edge]) -> None:
    bad = framework_violations([e for e in edges if _top(e.source) == package], FRAMEWORKS)
    assert not bad, "\n".join(bad)


def test_no_cycle_between_packages(edges: list[Edge]) -> None:
    assert package_cycles(edges) == []


def test_no_cycle_between_modules(edges: list[Edge]) -> None:
    assert module_cycles(edges, ALLOWED_LOOPS) == []


def test_the_allowed_loop_is_real_and_the_only_exception(edges: list[Edge]) -> None:
    # without the exemption the Celery include is exactly one cycle; when it goes
    # away, so must its entry in ALLOWED_LOOPS
    assert module_cycles(edges) == [["worker.celery_app", "worker.tasks"]]


def test_console_scripts_target_the_composition_root() -> None:
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert project["scripts"] == {"lineup": "lineup_server.cli:main"}


# --------------------------------------------------------------------------- the walker itself


def _tree(root: Path, files: Mapping[str, str]) -> None:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


SYNTHETIC = {
    "core/__init__.py": '"""The core; see ``core.util``."""\nfrom . import util\n',
    "core/util.py": "import json\nfrom . import cmd\n",
    "core/loader.py": "import importlib\n\ndef f():\n"
                      "    importlib.import_module('top.app')\n    __import__('mid.x')\n",
    "core/cmd.py": "CMD = ['python', '-m', 'top', 'run']\n"
                   "APP = 'celery -A mid.app worker'\n",
    "mid/__init__.py": "",
    "mid/x.py": "from core.util import thing  # noqa\n",
    "mid/app.py": "INCLUDE = ['mid.tasks']\n",
    "mid/tasks.py": "from mid.app import INCLUDE\n",
    "top/__init__.py": "",
    "top/app.py": "FACTORY = 'mid.x:create_app'\n",
    "top/main.py": "def create_app():\n    '''Built by ``mid.x``.'''\n",
    "pyproject.toml": '[project]\nname = "t"\n[project.scripts]\nt = "mid.x:main"\n'
                      '[project.entry-points."x.plugins"]\np = "core.cmd:CMD"\n',
}


@pytest.fixture()
def synthetic(tmp_path: Path) -> list[Edge]:
    _tree(tmp_path, SYNTHETIC)
    return scan(tmp_path, ("core", "mid", "top"), {"pyproject.toml": "top"})


def test_walker_sees_every_kind_of_edge(synthetic: list[Edge]) -> None:
    got = {(e.source, e.target, e.kind) for e in synthetic if e.ours}
    assert {
        ("core", "core.util", "import"),  # package __init__ -> its submodule
        ("core", "core.util", "docstring"),
        ("core.util", "core", "import"),  # an ancestor edge is kept
        ("core.loader", "top.app", "import_module"),
        ("core.loader", "mid.x", "import_module"),  # __import__
        ("core.cmd", "top", "command line"),  # -m top in a list
        ("core.cmd", "mid.app", "command line"),  # -A mid.app in a string
        ("core.cmd", "mid.app", "string"),
        ("mid.x", "core.util", "import"),
        ("mid.app", "mid.tasks", "string"),  # the Celery include
        ("top.app", "mid.x", "string"),  # a uvicorn factory string
        ("mid.tasks", "mid.app", "import"),
        ("top.main", "mid.x", "docstring"),
        ("top", "mid.x", "entry point"),
        ("top", "core.cmd", "entry point"),
    } <= got
    externals = {(e.source, e.target) for e in synthetic if not e.ours}
    assert ("core.util", "json") in externals and ("core.loader", "importlib") in externals


def test_layers_cycles_and_the_allowed_loop(synthetic: list[Edge]) -> None:
    layers = {"core": {"core"}, "mid": {"mid", "core"}, "top": {"top", "mid", "core"}}
    bad = layer_violations(synthetic, layers)
    assert any("core.loader -> top.app (import_module)" in b for b in bad)
    assert any("core.cmd -> top (command line)" in b for b in bad)
    assert any("core.cmd -> mid.app (string)" in b for b in bad)
    assert all(b.split(": ", 1)[1].startswith("core") for b in bad), bad
    assert ["core", "mid", "top"] in package_cycles(synthetic)
    # core/__init__ -> core.util and core.util -> core is the plain package pattern
    loops = module_cycles(synthetic)
    assert ["mid.app", "mid.tasks"] in loops
    assert not any("core.util" in c and "core" in c and len(c) == 2 for c in loops)
    assert ["mid.app", "mid.tasks"] not in module_cycles(synthetic,
                                                         {("mid.app", "mid.tasks"): "x"})
    assert framework_violations(synthetic, {"core": {"json"}}) != []


def test_cycle_finder_finds_a_cycle() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []
