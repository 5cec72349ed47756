"""Old spellings of renamed Python parameters, kept for one release (docs/glossary.md).

A renamed keyword stays in the signature with a ``None`` default; :func:`renamed`
turns it into the new one with a :class:`DeprecationWarning` that names the new
spelling, so old code keeps running (and says what to change) while the docs name
only the new spelling.
"""

from __future__ import annotations

import warnings
from typing import Any, TypeVar

T = TypeVar("T")


def warn_renamed(where: str, old: str, new: str, *, stacklevel: int = 3) -> None:
    """Warn that ``old`` of ``where`` is deprecated in favour of ``new``.

    ``stacklevel=3`` points the warning at the caller of the function that calls this
    one (the code that has to change).
    """
    warnings.warn(
        f"{where}: {old} is deprecated (one release); use {new}",
        DeprecationWarning,
        stacklevel=stacklevel,
    )


def renamed(
    where: str, old: str, old_value: Any, new: str, new_value: T, default: T
) -> T:
    """The value of a renamed keyword argument: ``new_value``, or the deprecated ``old_value``.

    Parameters
    ----------
    where
        The function's name, for the message (``"mix"``).
    old, new
        The old and the new keyword.
    old_value
        What the caller passed under the old keyword (``None``: nothing).
    new_value, default
        What the caller passed under the new keyword, and its default.

    Raises
    ------
    TypeError
        Both spellings passed with different values: which one was meant is unknown.
    """
    if old_value is None:
        return new_value
    warn_renamed(f"{where}()", f"{old}=", f"{new}=", stacklevel=4)
    if new_value != default and new_value != old_value:
        raise TypeError(f"{where}() got both {old}= (deprecated) and {new}=; pass {new}= only")
    return old_value  # type: ignore[no-any-return]
