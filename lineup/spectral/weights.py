"""The mixing weight spec: which modes come from the content and which from the style.

The paper's Eq. 12, ``V_mix = E_c W_c C_c + E_s W_s C_s``, with diagonal ``W``. A
:class:`MixWeights` describes the two diagonals compactly:

* bands ``[lo, hi)`` of mode indices (0-based; mode 0 is the constant / the centroid),
  ``hi = None`` meaning "to the top of the spectrum"; the paper's default is content
  ``[0, 100)`` and style ``[100, 3000)``;
* ``ramp``: width in modes of a raised-cosine transition centred on each band edge
  (``0`` = a hard cut). Edges at the same index give *complementary* weights:
  ``w_c + w_s = 1`` everywhere, so mixing a mesh with itself returns it;
* ``content_gain`` / ``style_gain``: multiply the band (``> 1`` over-amplifies, e.g.
  exaggerated style);
* ``content_weights`` / ``style_weights``: explicit per-index arrays (they replace the
  band; the gain still applies; indices past the array get weight 0).

A weight vector is resolved against a spectrum of ``n`` modes into a :class:`Resolved`
``(head, tail)``: explicit weights ``head`` for modes ``0..len(head)-1`` and one constant
``tail`` for every mode above. A band that reaches the top has ``tail = gain``, which is
what lets the mixing code compute it as ``gain * V - (low-pass)`` with only
``len(head)`` eigenvectors ("high-pass = V - low-pass").

Band upper ends beyond ``n`` are clipped to ``n`` (so the paper's 3000 works on a
coarser mesh) unless ``strict=True``, and :meth:`MixWeights.clamped` says which were;
a band that starts at or beyond ``n`` is an error.
Every validation failure raises :class:`lineup.errors.BandError`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from ..errors import BandError

Band = tuple[int, int | None]


@dataclass(frozen=True)
class Resolved:
    """Weights over all ``n`` modes: ``head`` for the first ``len(head)``, then ``tail``."""

    head: np.ndarray
    tail: float
    n: int

    @property
    def k(self) -> int:
        """Number of eigenvectors needed (the length of the head)."""
        return int(self.head.shape[0])

    def full(self) -> np.ndarray:
        """The ``(n,)`` weight vector (for tests and plots)."""
        w = np.full(self.n, self.tail)
        w[: self.k] = self.head
        return w


def _edge(x: np.ndarray, edge: float, ramp: float) -> np.ndarray:
    """Raised-cosine step from 0 (well below ``edge``) to 1 (well above), width ``ramp``.

    Mode ``i`` sits at ``x = i + 0.5`` so a hard cut at integer ``edge`` includes modes
    ``i >= edge``; ``1 - _edge`` is the complementary step, exactly.
    """
    if ramp < 1e-6:  # narrower than any mode spacing: a hard cut (and no 1/ramp overflow)
        return (x >= edge).astype(np.float64)
    t = np.clip((x - edge) / ramp + 0.5, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * t)


#: Largest gain or explicit weight accepted (|w| <= MAX_GAIN).
MAX_GAIN = 100.0
#: Largest band edge, ramp or explicit-weight count (no mesh has more modes).
MAX_MODES = 1_000_000


class MixWeights(BaseModel):
    """Weight spec of the spectral mix (see the module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    content_band: Band = (0, 100)
    style_band: Band = (100, 3000)
    ramp: float = Field(0.0, ge=0.0, le=MAX_MODES, allow_inf_nan=False,
                        description="width in modes")
    # a gain above MAX_GAIN only inflates the mesh past any use (and 1e300 overflows)
    content_gain: float = Field(1.0, ge=0.0, le=MAX_GAIN, allow_inf_nan=False)
    style_gain: float = Field(1.0, ge=0.0, le=MAX_GAIN, allow_inf_nan=False)
    content_weights: list[float] | None = None
    style_weights: list[float] | None = None
    strict: bool = False

    def __init__(self, **data: Any) -> None:
        try:
            super().__init__(**data)
        except ValidationError as exc:
            raise BandError(_explain(exc), code="invalid-band") from None

    @classmethod
    def model_validate(cls, obj: Any, *args: Any, **kwargs: Any) -> MixWeights:  # type: ignore[override]
        """Pydantic validation, with failures as :class:`BandError` (a 4xx for the API)."""
        try:
            return super().model_validate(obj, *args, **kwargs)
        except ValidationError as exc:
            raise BandError(_explain(exc), code="invalid-band") from None

    @classmethod
    def model_validate_json(cls, data: Any, *args: Any, **kwargs: Any) -> MixWeights:  # type: ignore[override]
        """JSON validation, with failures as :class:`BandError`."""
        try:
            return super().model_validate_json(data, *args, **kwargs)
        except ValidationError as exc:
            raise BandError(_explain(exc), code="invalid-band") from None

    @classmethod
    def parse(cls, spec: MixWeights | dict[str, Any] | None) -> MixWeights:
        """Accept a MixWeights, a dict or None (the paper's defaults)."""
        if spec is None:
            return cls()
        if isinstance(spec, MixWeights):
            return spec
        if not isinstance(spec, dict):
            raise BandError(f"weights must be an object, got {type(spec).__name__}")
        return cls(**spec)

    @field_validator("content_band", "style_band")
    @classmethod
    def _band(cls, v: Band) -> Band:
        lo, hi = v
        if lo > MAX_MODES or (hi is not None and hi > MAX_MODES):
            raise ValueError(f"band [{lo}, {hi}) goes past mode {MAX_MODES}")
        if lo < 0:
            raise ValueError(f"band [{lo}, {hi}) starts below mode 0")
        if hi is not None and hi <= lo:
            raise ValueError(f"band [{lo}, {hi}) is empty: the upper end must exceed the lower")
        return v

    @field_validator("content_weights", "style_weights")
    @classmethod
    def _weights(cls, v: list[float] | None) -> list[float] | None:
        if v is not None:
            if len(v) == 0:
                raise ValueError("explicit weights must not be empty")
            if len(v) > MAX_MODES:
                raise ValueError(f"at most {MAX_MODES} explicit weights (one per mode)")
            odd = next((i for i, x in enumerate(v) if not math.isfinite(x)), None)
            if odd is not None:
                # JSON's NaN / Infinity literals parse to floats: named as the user wrote them
                x = v[odd]
                word = "NaN" if math.isnan(x) else "Infinity" if x > 0 else "-Infinity"
                raise ValueError(f"weight {odd} is {word}: explicit weights must be finite "
                                 "numbers (not NaN or Infinity)")
            if any(abs(x) > MAX_GAIN for x in v):
                raise ValueError(f"explicit weights must lie in [-{MAX_GAIN:g}, {MAX_GAIN:g}]")
        return v

    # ------------------------------------------------------------------ resolution

    def _resolve_band(self, band: Band, gain: float, n: int, what: str) -> Resolved:
        lo, hi = band
        if lo >= n:
            raise BandError(
                f"{what} band [{lo}, {hi if hi is not None else 'top'}) lies outside the "
                f"spectrum [0, {n}) of this mesh",
                code="invalid-band",
            )
        if hi is not None and hi > n:
            if self.strict:
                raise BandError(
                    f"{what} band [{lo}, {hi}) reaches beyond the spectrum [0, {n}) of this "
                    f"mesh (use hi=None for 'to the top')",
                    code="invalid-band",
                )
            hi = None
        if hi is not None and hi == n:
            hi = None
        r = self.ramp
        half = r / 2.0
        if hi is None:
            k = min(n, int(math.ceil(lo + half))) if lo > 0 else 0
            x = np.arange(k) + 0.5
            head = _edge(x, lo, r) if lo > 0 else np.ones(k)
            return Resolved(gain * head, float(gain), n)
        k = min(n, int(math.ceil(hi + half)))
        x = np.arange(k) + 0.5
        up = _edge(x, lo, r) if lo > 0 else np.ones(k)
        down = 1.0 - _edge(x, hi, r)
        return Resolved(gain * up * down, 0.0, n)

    def _resolve_explicit(self, w: list[float], gain: float, n: int, what: str) -> Resolved:
        if len(w) > n:
            raise BandError(
                f"{len(w)} explicit {what} weights given but the spectrum has only {n} modes",
                code="invalid-band",
            )
        return Resolved(gain * np.asarray(w, dtype=np.float64), 0.0, n)

    def content(self, n: int) -> Resolved:
        """Resolved content weights for a spectrum of ``n`` modes."""
        if self.content_weights is not None:
            return self._resolve_explicit(self.content_weights, self.content_gain, n, "content")
        return self._resolve_band(self.content_band, self.content_gain, n, "content")

    def style(self, n: int) -> Resolved:
        """Resolved style weights for a spectrum of ``n`` modes."""
        if self.style_weights is not None:
            return self._resolve_explicit(self.style_weights, self.style_gain, n, "style")
        return self._resolve_band(self.style_band, self.style_gain, n, "style")

    def clamped(self, n: int) -> dict[str, list[int]]:
        """The bands whose upper end lies beyond a spectrum of ``n`` modes, as they are
        used: ``{"style_band": [60, n]}`` for ``style_band=(60, 99999)`` (without
        ``strict``; with it, resolving them is a :class:`BandError`). Empty when none."""
        out: dict[str, list[int]] = {}
        for name, band, explicit in (("content_band", self.content_band, self.content_weights),
                                     ("style_band", self.style_band, self.style_weights)):
            lo, hi = band
            if explicit is None and hi is not None and lo < n < hi:
                out[name] = [int(lo), int(n)]
        return out

    def summary(self) -> dict[str, Any]:
        """JSON-friendly description (for glTF extras)."""
        return self.model_dump(mode="json", exclude_none=True)


def _explain(exc: ValidationError) -> str:
    parts = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err.get("loc", ())) or "weights"
        msg = str(err.get("msg", "invalid"))
        msg = msg.removeprefix("Value error, ")
        if msg.startswith(_PREFIX):  # raised by our own __init__ inside model_validate
            parts.append(msg[len(_PREFIX) :])
            continue
        parts.append(f"{loc}: {msg}")
    return _PREFIX + "; ".join(parts)


_PREFIX = "invalid mix weights: "
