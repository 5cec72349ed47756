"""Code size: small modules in the server packages, short functions in the library.

Issue 18's targets, read from the AST:

* in ``jobs/``, ``service/`` and ``worker/`` no module is over :data:`MAX_MODULE_LINES`
  lines;
* in ``lineup/`` no function is over :data:`MAX_FUNCTION_LINES` lines or
  :data:`MAX_BRANCHES` branches, unless it says why it must stay whole: a comment
  ``# whole: <reason>`` in the comment block right above its ``def`` (above its
  decorators) or on the first line of its body (up to the docstring's first line).

A function's lines run from its ``def`` to its last line, less its docstring: the
derivations and paper references the library keeps in docstrings are what a reader
needs, not code to split. Its branches are the decision points of its own body
(:func:`branches`); a nested function is measured on its own. Nothing is skipped: a
file that must be exempt says so with the marker, where a reader sees it.
"""

from __future__ import annotations

import ast
import re
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 80
MAX_BRANCHES = 15
SERVER_PACKAGES = ("jobs", "service", "worker")
LIBRARY = "lineup"
#: the exemption marker; the reason after the colon must not be empty
WHOLE = re.compile(r"#\s*whole:\s*\S")

Function = ast.FunctionDef | ast.AsyncFunctionDef
#: statements and expressions that are one decision point each
_ONE = (ast.If, ast.IfExp, ast.For, ast.AsyncFor, ast.While, ast.Try, ast.TryStar,
        ast.With, ast.AsyncWith, ast.match_case)


def python_files(package: str) -> list[Path]:
    return sorted(p for p in (ROOT / package).rglob("*.py") if "node_modules" not in p.parts)


def _own_nodes(fn: Function) -> Iterator[ast.AST]:
    """Every node of ``fn``'s body, not descending into nested functions or classes."""
    scopes = (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)
    stack: list[ast.AST] = [n for n in fn.body if not isinstance(n, scopes)]
    while stack:
        node = stack.pop()
        yield node
        stack.extend(c for c in ast.iter_child_nodes(node) if not isinstance(c, scopes))


def branches(fn: Function) -> int:
    """Decision points of ``fn``: ``if`` (and ``elif``, conditional expressions),
    ``for``, ``while``, ``try``, ``with``, each ``case`` of a ``match``, each further
    operand of ``and`` / ``or``, and each ``for`` / ``if`` clause of a comprehension."""
    n = 0
    for node in _own_nodes(fn):
        if isinstance(node, _ONE):
            n += 1
        elif isinstance(node, ast.BoolOp):
            n += len(node.values) - 1
        elif isinstance(node, ast.comprehension):
            n += 1 + len(node.ifs)
    return n


def function_lines(fn: Function) -> int:
    """Lines from the ``def`` to the end, less the docstring's."""
    assert fn.end_lineno is not None
    total = fn.end_lineno - fn.lineno + 1
    first = fn.body[0]
    if (isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
            and isinstance(first.value.value, str)):
        assert first.end_lineno is not None
        total -= first.end_lineno - first.lineno + 1
    return total


def says_whole(fn: Function, lines: list[str]) -> bool:
    """The ``# whole: <reason>`` marker in the comment block right above the ``def``
    (above its decorators), or on a line from the ``def`` to the first line of its
    body (the docstring's first line)."""
    top = min([fn.lineno, *(d.lineno for d in fn.decorator_list)]) - 1  # 0-based
    above = top - 1
    while above >= 0 and lines[above].lstrip().startswith("#"):
        above -= 1
    candidates = [*range(above + 1, top), *range(fn.lineno - 1, fn.body[0].lineno)]
    return any(WHOLE.search(lines[i]) for i in candidates)


def functions(path: Path) -> Iterator[Function]:
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node


def long_functions(package: str = LIBRARY) -> list[str]:
    """``path:line name (n lines, b branches)`` of each function over a limit, unmarked."""
    found = []
    for path in python_files(package):
        lines = path.read_text().splitlines()
        for fn in functions(path):
            n, b = function_lines(fn), branches(fn)
            if (n > MAX_FUNCTION_LINES or b > MAX_BRANCHES) and not says_whole(fn, lines):
                found.append(f"{path.relative_to(ROOT)}:{fn.lineno} {fn.name} "
                             f"({n} lines, {b} branches)")
    return found


def big_modules(packages: tuple[str, ...] = SERVER_PACKAGES) -> list[str]:
    found = []
    for package in packages:
        for path in python_files(package):
            n = len(path.read_text().splitlines())
            if n > MAX_MODULE_LINES:
                found.append(f"{path.relative_to(ROOT)} ({n} lines)")
    return found


def test_server_modules_are_small() -> None:
    assert big_modules() == [], (
        f"modules over {MAX_MODULE_LINES} lines: split them along their seams")


def test_library_functions_are_short_or_say_why_not() -> None:
    assert long_functions() == [], (
        f"functions over {MAX_FUNCTION_LINES} lines or {MAX_BRANCHES} branches: split them "
        "into named steps, or say why one must stay whole with '# whole: <reason>' on the "
        "line above its def")


# --------------------------------------------------------------- the measure itself


def _fn(source: str) -> tuple[Function, list[str]]:
    tree = ast.parse(source)
    fn = next(n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef))
    return fn, source.splitlines()


def test_branches_count_each_decision_point_once() -> None:
    fn, _ = _fn(
        "def f(x):\n"
        "    if x and x > 1 or x < -1:\n"      # if + one per and / or
        "        pass\n"
        "    elif x:\n"                          # elif
        "        pass\n"
        "    for i in range(3):\n"               # for
        "        while i:\n"                     # while
        "            i -= 1\n"
        "    try:\n"                             # try
        "        with open('f') as fh:\n"        # with
        "            pass\n"
        "    except OSError:\n"
        "        pass\n"
        "    y = [i for i in x if i]\n"          # comprehension for + if
        "    match y:\n"
        "        case []: pass\n"                # 2 cases
        "        case _: pass\n"
        "    def inner():\n"                     # measured on its own
        "        if x: pass\n"
        "    return 1 if y else 2\n"             # conditional expression
    )
    assert branches(fn) == 3 + 1 + 1 + 1 + 1 + 1 + 2 + 2 + 1


def test_lines_leave_out_the_docstring_and_the_marker_is_found() -> None:
    fn, lines = _fn('x = 1\n# whole: a numeric kernel\ndef f():\n'
                    '    """Doc.\n\n    More.\n    """\n    return 1\n')
    assert function_lines(fn) == 2
    assert says_whole(fn, lines)
    fn, lines = _fn("def f():\n    # whole: one loop over the faces\n    return 1\n")
    assert says_whole(fn, lines)
    fn, lines = _fn("# whole: a table of cases,\n# one per line\n@deco\ndef f():\n"
                    "    return 1\n")
    assert says_whole(fn, lines)  # a comment block above the decorators
    fn, lines = _fn("# whole:\ndef f():\n    return 1\n")
    assert not says_whole(fn, lines)  # a marker needs its reason
    fn, lines = _fn("# whole: not this one\nx = 1\ndef f():\n    return 1\n")
    assert not says_whole(fn, lines)  # only the block right above counts


@pytest.mark.parametrize("package", [*SERVER_PACKAGES, LIBRARY])
def test_every_package_is_read(package: str) -> None:
    assert python_files(package), f"{package}/ has no Python files: is ROOT right?"
