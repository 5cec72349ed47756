"""The fit's quality report: correspondence-free measures, and the verdict.

Everything is measured against the *input* surface (no ground truth needed), in
fractions of the input's bounding-box diagonal ``D`` (in the template frame):

chamfer
    ``(mean_a d(a, input) + mean_b d(b, fitted)) / 2 / D`` over area-uniform samples
    ``a`` of the fitted surface and ``b`` of the input (point-to-triangle distances,
    libigl AABB), the symmetric Chamfer distance. The samples ``a`` are drawn from the
    fitted faces the input *supports* only (no vertex of theirs placed by the
    extension, :mod:`lineup.fit.extend`): a scan without its underside or a car without
    its wheels leaves template surface with nothing under it by design, which the
    input-to-fit direction ``b`` and ``unsupported_share`` account for.
hausdorff
    ``max(max_a d(a, input), max_b d(b, fitted)) / D`` over the same samples.
unsupported_share
    the share of the fitted surface's area the input does not support (faces with a
    vertex placed by the extension); above :data:`MAX_UNSUPPORTED_SHARE` the input is
    too little of a car to fit.
normal_deviation_deg
    mean (and p95) angle between the fitted surface's normal at ``a`` and the input's
    normal at the closest point.
flipped_faces, degenerate_faces
    faces turned more than 90 degrees against the morphable-model fit (the family's
    plausible car nearest to the input), and faces with area
    ``<= lineup.meshio.ZERO_AREA_RELATIVE * D^2`` or below ``MIN_AREA_RATIO`` of that
    reference.
prior_chamfer
    the Chamfer distance of the morphable-model fit alone: how far the input is from
    *any* scaled member of the family. This is what tells a car from a bunny: the free
    non-rigid stage can wrap a car template round almost anything, the family cannot.

The thresholds (:data:`THRESHOLDS`) come from measurements of both sides, written in
docs/fit.md: re-meshed cars gave ``prior_chamfer`` 0.36-0.63 %, a box 1.8 %, a sphere
2.5 %, Spot and the bunny 2.8-3.0 %; 1.2 % sits between with a margin on both sides.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ..errors import FitQualityError
from ..meshio import ZERO_AREA_RELATIVE
from .project import MIN_AREA_RATIO, facing_against
from .surface import Surface, face_normals, sample_surface

#: Fits above any of these are refused with ``fit-quality-too-low``.
THRESHOLDS: dict[str, float] = {
    "prior_chamfer": 0.012,
    "chamfer": 0.005,
    "hausdorff": 0.08,
}
#: A fit whose input supports less than this share of its surface's area is refused:
#: the Umetani cars scanned without their underside leave 33-38 % unsupported, the
#: built-in cars without wheels 12 % (docs/fit.md, *A scan without its underside*);
#: half a car is not fitted as a car
MAX_UNSUPPORTED_SHARE = 0.5


@dataclass
class FitReport:
    """What a fit achieved; see the module docstring for each measure."""

    chamfer: float
    hausdorff: float
    normal_deviation_deg: float
    normal_deviation_p95_deg: float
    flipped_faces: int
    degenerate_faces: int
    prior_chamfer: float
    transform: dict[str, Any]
    unit: str
    up_axis: str
    forward_axis: str
    input_vertices: int
    input_faces: int
    fit_faces: int
    template_vertices: int
    seconds: dict[str, float] = field(default_factory=dict)
    landmarks: dict[str, Any] = field(default_factory=dict)
    prior: dict[str, Any] = field(default_factory=dict)
    #: the input stage's :class:`lineup.meshio.RepairReport` (what was welded, dropped,
    #: flipped before fitting)
    repair: dict[str, Any] = field(default_factory=dict)
    #: the outer skin's :class:`lineup.fit.outer.OuterReport`: the faces (and their
    #: share of the area) set aside as interior, per body where the input names them;
    #: every distance above is measured against the outer skin
    interior: dict[str, Any] = field(default_factory=dict)
    #: which input material each region came from (:mod:`lineup.fit.materials`): per
    #: material the fitted faces and area share, per template part its dominant one
    input_materials: dict[str, Any] = field(default_factory=dict)
    #: template vertices with no input near them (a car without its wheels), placed
    #: by the smooth extension of their surroundings' displacement (:mod:`lineup.fit.extend`)
    extended_vertices: int = 0
    #: the share of the fitted surface's area with no input under it (faces with a
    #: vertex the extension placed); the Chamfer's fitted-to-input half leaves it out
    unsupported_share: float = 0.0
    #: the input's noise along its normals, a fraction of the diagonal
    #: (:func:`lineup.fit.noise.noise_level`); above :data:`lineup.fit.noise.NOISE_WARN`
    #: the correspondence degrades (a scan: docs/fit.md)
    input_noise: float = 0.0
    #: whether the fit worked on a copy of the input smoothed along its normals
    #: (:func:`lineup.fit.noise.denoise`: above ``DENOISE_ABOVE`` on an input sampled at
    #: least as finely as the template, :func:`lineup.fit.noise.smooths`); its distances are then
    #: to that copy
    input_denoised: bool = False
    passed: bool = True
    reasons: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def surface_distances(
    X: np.ndarray, F: np.ndarray, surface: Surface, count: int, seed: int = 0,
    supported: np.ndarray | None = None,
) -> dict[str, float]:
    """Chamfer, Hausdorff and normal deviation between ``(X, F)`` and ``surface``;
    ``supported`` (a mask of ``F``): the faces of ``(X, F)`` its own samples are drawn
    from (default all), the input's samples are measured to all of ``(X, F)``."""
    fitted = Surface(X, F)
    own = F if supported is None or not supported.any() else F[supported]
    A, NA, _ = sample_surface(X, own, count, seed)
    B, _, _ = sample_surface(surface.vertices, surface.faces, count, seed + 1)
    da, _, NC = surface.closest(A)
    db, _, _ = fitted.closest(B)
    diag = surface.diagonal
    ang = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", NA, NC), -1.0, 1.0)))
    return {
        "chamfer": float(0.5 * (da.mean() + db.mean()) / diag),
        "hausdorff": float(max(da.max(), db.max()) / diag),
        "normal_deviation_deg": float(ang.mean()),
        "normal_deviation_p95_deg": float(np.percentile(ang, 95)),
    }


def face_checks(
    X: np.ndarray, R: np.ndarray, F: np.ndarray, diag: float, surface: Surface | None = None
) -> tuple[int, int]:
    """``(flipped, degenerate)`` face counts of ``X`` against the reference ``R``.

    A face is flipped when it faces against its reference face (more than 90 degrees)
    and, given the input ``surface``, against the input at its centre too: the rule of
    the fit's guard (:func:`.project.bad_faces`), where the prior is a guess and the
    input the evidence."""
    n, a = face_normals(X, F)
    nr, ar = face_normals(R, F)
    over = np.einsum("ij,ij->i", n, nr) < 0
    if surface is not None:
        over = facing_against(surface, X, F, n, over)
    flipped = int(over.sum())
    degenerate = int(((a <= ZERO_AREA_RELATIVE * diag * diag) | (a < MIN_AREA_RATIO * ar)).sum())
    return flipped, degenerate


def judge(report: FitReport, thresholds: dict[str, float] | None = None) -> FitReport:
    """Fill ``passed`` / ``reasons`` from the thresholds."""
    th = THRESHOLDS if thresholds is None else thresholds
    reasons = [
        f"{key} {getattr(report, key):.4f} of the diagonal exceeds {limit:.4f}"
        for key, limit in th.items() if getattr(report, key) > limit
    ]
    if report.flipped_faces or report.degenerate_faces:
        reasons.append(f"{report.flipped_faces} flipped and {report.degenerate_faces} "
                       "degenerate faces")
    if report.unsupported_share > MAX_UNSUPPORTED_SHARE:
        reasons.append(f"the input covers only {100 * (1 - report.unsupported_share):.0f} % "
                       "of the fitted car's surface")
    report.reasons = reasons
    report.passed = not reasons
    return report


def raise_if_bad(report: FitReport) -> None:
    """Raise :class:`~lineup.errors.FitQualityError` carrying the report if it failed."""
    if report.passed:
        return
    hint = ("the mesh does not look like a member of this family (is it a car? are the "
            "axes right? try --up / --unit)" if report.prior_chamfer > THRESHOLDS[
                "prior_chamfer"] else "the fitted surface stays too far from the input")
    raise FitQualityError(
        "the fit is too poor to use: " + "; ".join(report.reasons) + f" -- {hint}",
        report=report.to_dict(),
    )
