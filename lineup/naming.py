"""Names of line-up members: unique, and safe where they end up (URLs, file names).

A line-up's members are named after their meshes, and two prototypes may well share
a name (two uploads called ``car``). One rule everywhere -- the first keeps its name,
the next ones get ``-2``, ``-3`` ... -- after the name was cleaned for where it goes.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable

_NOT_URL_SAFE = re.compile(r"[^A-Za-z0-9_\-]")
_NOT_FILE_SAFE = re.compile(r"[^A-Za-z0-9._\-]")


def unique_names(names: Iterable[str], clean: Callable[[str], str] = str) -> list[str]:
    """``clean`` each name, then suffix repeats: ``[car, car, van] -> [car, car-2, van]``.

    A suffixed name never collides with a later or earlier original either: the
    counter goes on until the name is free.
    """
    used: set[str] = set()
    out: list[str] = []
    for name in names:
        base = clean(name)
        candidate, i = base, 2
        while candidate in used:
            candidate, i = f"{base}-{i}", i + 1
        used.add(candidate)
        out.append(candidate)
    return out


def url_safe_name(name: str, max_len: int = 48, default: str = "mesh") -> str:
    """Letters, digits, ``-`` and ``_`` only (others become ``-``), at most ``max_len``."""
    return _NOT_URL_SAFE.sub("-", name)[:max_len] or default


def file_safe_name(name: str, max_len: int = 64, default: str = "member") -> str:
    """A store/file name: letters, digits, ``.``, ``_``, ``-`` (others ``_``), no leading dot."""
    return _NOT_FILE_SAFE.sub("_", name).lstrip("._-")[:max_len] or default
