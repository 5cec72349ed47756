"""Exceptions the library raises for bad *user data*.

Everything derived from :class:`LineupInputError` is the caller's fault (a broken
file, incompatible meshes, a band outside the spectrum) and is mapped by the service
to a 4xx ``application/problem+json`` response; anything else is an internal fault.
Each error carries a stable machine-readable ``code`` (used as the problem ``type``
suffix) and a human sentence that says what is wrong.
"""

from __future__ import annotations

from typing import Any


class LineupInputError(ValueError):
    """Bad input data; ``code`` is stable and machine-readable."""

    code: str = "invalid-input"
    status: int = 422

    def __init__(self, detail: str, *, code: str | None = None, **extra: Any) -> None:
        super().__init__(detail)
        self.detail = detail
        if code is not None:
            self.code = code
        self.extra = extra

    def to_problem(self) -> dict[str, Any]:
        """Return the RFC 9457 problem-details fields for this error."""
        return {"code": self.code, "detail": self.detail, **self.extra}


class MeshError(LineupInputError):
    """The mesh file or its geometry cannot be used."""

    code = "invalid-mesh"


class MeshTooLargeError(MeshError):
    """The mesh has more vertices or faces than the configured cap."""

    code = "mesh-too-large"
    status = 413


class DecoderMissingError(MeshError):
    """The file is compressed (Draco, meshopt) and its optional decoder is not installed:
    the detail names the extra to install."""

    code = "unsupported-gltf-feature"
    status = 415


class TopologyMismatchError(LineupInputError):
    """Two meshes that must share connectivity do not."""

    code = "topology-mismatch"


class BandError(LineupInputError):
    """A frequency band or weight spec does not fit the spectrum."""

    code = "invalid-band"


class FitQualityError(LineupInputError):
    """The template could not be fitted onto the mesh well enough to be a family car.

    ``extra["report"]`` is the fit's quality report (why it was refused, with numbers).
    """

    code = "fit-quality-too-low"


#: ``json`` module messages -> what they mean, in words a user of any language knows
_JSON_MESSAGES = {
    "Expecting value": "a value is missing or is not JSON (strings need double quotes)",
    "Expecting property name enclosed in double quotes": "a key is not a double-quoted "
    "string (or there is a comma too many)",
    "Expecting ',' delimiter": "a comma is missing between two items",
    "Expecting ':' delimiter": "a colon is missing after a key",
    "Unterminated string starting at": "a string is not closed",
    "Invalid control character at": "a string holds a raw control character (escape it)",
    "Invalid \\escape": "a string holds an invalid backslash escape",
    "Invalid \\uXXXX escape": "a string holds an invalid \\u escape",
    "Extra data": "there is more after the end of the JSON value",
}


def describe_unreadable_text(exc: BaseException, what: str = "the JSON") -> str:
    """A sentence for why ``what`` could not be read, without Python's wording.

    Covers :class:`json.JSONDecodeError` (where and what), the integer-size guard
    (``ValueError`` of a number with more than 4300 digits) and
    :class:`UnicodeDecodeError` (binary data where text is expected).
    """
    if isinstance(exc, UnicodeDecodeError):
        return (f"{what} is not UTF-8 text (byte {exc.start} cannot be read as text); "
                "send text, not binary data")
    msg = getattr(exc, "msg", None)
    if isinstance(exc, ValueError) and msg is not None and hasattr(exc, "lineno"):
        meaning = _JSON_MESSAGES.get(str(msg), "it is malformed")
        return (f"{what} cannot be read at line {exc.lineno}, column "  # type: ignore[attr-defined]
                f"{exc.colno}: {meaning}")  # type: ignore[attr-defined]
    if isinstance(exc, ValueError) and "integer string conversion" in str(exc):
        return f"{what} holds a number with more than 4300 digits, larger than any this " \
               "service takes"
    if isinstance(exc, RecursionError):
        return f"{what} is nested too deeply"
    return f"{what} cannot be read: it is malformed"
