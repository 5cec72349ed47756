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
