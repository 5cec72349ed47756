"""``fit_mesh``: put the family's connectivity onto a car of any mesh.

Stages (each its own module; ``progress(fraction, stage)`` moves through them):

0. ``prepare``   the input stage (:mod:`lineup.meshio.repair`) and the outer skin
                 (:mod:`.outer`: interior parts set aside, outer panels turned
                 outwards): every later stage sees the outer skin only;
1. ``frame``     unit and axes of the input (:mod:`.frame`), a similarity into the
                 template frame that keeps the car's own size;
2. ``prior``     the morphable model of the prototype set fitted by ICP
                 (:mod:`.morph`), with automatic and user landmarks
                 (:mod:`.landmarks`); with several axis-sign hypotheses, each is
                 scored by a short prior fit and the best kept; where the family's
                 mean is the centre, the cage model (:mod:`.cage`) refits it;
                 where a member is, its wheelbase is matched to the input's axles
                 (:mod:`.axles`: the tyres' lower arcs, or the arch openings);
3. ``refine``    bi-Laplacian non-rigid ICP from the prior (:mod:`.nonrigid`);
4. ``project``   closest-point projection onto the full-resolution input with the
                 no-flip guard (:mod:`.project`);
   ``lines``     where the cage's corners were read off the input, every vertex
                 moved along its line of the cage onto the input
                 (:func:`.cage.along_lines`), guarded and projected again (a blend
                 back towards the projected fit, ``LINE_BLEND``, is off);
   ``replay``    where the family's members are a subdivided cube cast onto each car
                 (the Umetani cars: :mod:`.replay`), the construction replayed on the
                 input from its read-off corners, level by level; guarded against
                 the line step's fit;
   ``rings``     where every member's rings lie in one cross-section each (the
                 built-in family: :mod:`.rings`), each fitted ring brought to the
                 median of its length coordinate, its vertices onto the input;
   ``tyres``     where every member's rings over a tyre stand on its lower arc (the
                 built-in family: :mod:`.tyres`), each such ring of the fit stood on
                 the input's tyre read off its lower arc;
   ``features``  (off, ``FEATURE_SLIDE``) every vertex slid tangentially on the input
                 until its feature matches the prior members' (:mod:`.features`),
                 untangled and projected again; measured not to help;
   ``extend``    the vertices the input does not support (a car without wheels) moved
                 by a smooth spatial extension of their surroundings' displacement
                 (:mod:`.extend`); nothing moves where every vertex is supported;
5. ``report``    the quality report and the verdict (:mod:`.quality`).

The result has the template's faces and vertex count exactly (the vertex order *is*
the family's correspondence), in the template's frame and unit, and carries
``metadata["fitted_from"]`` (the input's geometry hash) and ``metadata["fit_report"]``.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ..errors import TopologyMismatchError
from ..mesh import Mesh, vertex_normals
from ..meshio.repair import RepairReport, repair_with_maps
from ..progress import Progress
from ..surface import surface_of
from . import frame, landmarks
from .axles import AxleStations, axle_stations, matched_wheelbase
from .cage import (
    CageModel,
    VertexLines,
    along_lines,
    anchored,
    blend_crossings,
    corner_vertices,
    fit_cage,
)
from .extend import at_prior, extend, unsupported
from .features import Target, slide
from .frame import Axis, Similarity, Unit
from .materials import input_materials
from .morph import NEAREST_RATIO, MorphableModel, fit_morph, fit_nearest_member
from .noise import corner_points, denoise, noise_level, smooths, vertex_spacing
from .nonrigid import refine
from .outer import OuterMethod, OuterReport, body_labels, index_ranges, outer_skin
from .project import project, untangle
from .quality import FitReport, face_checks, judge, raise_if_bad, surface_distances
from .replay import SubdivisionModel, replay
from .rings import RingPlanes, planar_rings
from .surface import FIT_MAX_FACES, Surface, decimated, face_normals, used_part
from .tyres import ground_tyre_rings, holds_on_members

#: Weights of landmark pulls relative to the mean per-vertex data weight.
AUTO_LANDMARK_WEIGHT = 5.0
USER_LANDMARK_WEIGHT = 500.0

#: Refit the prior with the cage model (:mod:`.cage`) where no member is clearly
#: nearest. ``bench/fit.py --no-cage`` turns it off to measure both routes in one run.
CAGE_PRIOR = True

#: Pin the cage's corners to the input's support points along the cube diagonals where
#: the family's corners are its members' support points (:func:`.cage.anchored`; the
#: Umetani cars: docs/fit.md). ``bench/fit.py --fitted-corners`` turns it off.
CAGE_CORNERS = True

#: Where the corners are read off the input, move each vertex along its line of the
#: cage's parameter space onto the input after the projection (:func:`.cage.along_lines`;
#: docs/fit.md). ``bench/fit.py --no-lines`` turns it off.
CAGE_LINES = True

#: The share of the projected fit kept in each vertex moved along its line (the rest is
#: the line's crossing): two estimates of the vertex's place whose errors are not the
#: same -- the prior's tangential slide and the line's off-line part. Off: at 0.3 every
#: clean and CAD-like Umetani mean is lower (0.456 -> 0.409 % over the 6 cars) but car
#: 4's p95 is higher (1.763 -> 1.788) and so is the deformed car 3's error (0.871 ->
#: 0.939 %), measured in docs/fit.md. ``bench/fit.py --line-blend`` sets it; turning it
#: on changes the fit's output (bump ``ALGORITHM``).
LINE_BLEND = 0.0

#: Where the family's members are a subdivided cube cast onto each car (checked on the
#: members: :meth:`.replay.SubdivisionModel.from_members`), replay that construction on
#: the input from its support points after the projection and the line step
#: (:func:`.replay.replay`; Umetani mean 0.456 -> 0.019 %, docs/fit.md). ``bench/fit.py
#: --no-replay`` turns it off.
REPLAY = True

#: Where every member's rings lie in one cross-section each (checked on the members:
#: :meth:`.rings.RingPlanes.from_members`; the built-in family), bring each fitted ring
#: to one plane, its vertices onto the input (:func:`.rings.planar_rings`; built-in
#: style fidelity rally 0.561 -> 0.487, docs/fit.md). ``bench/fit.py --no-rings`` turns
#: it off.
RING_PLANES = True

#: Where every member's rings over a tyre stand on its lower arc (checked on the
#: members: :func:`.tyres.holds_on_members`; the built-in family), stand the fit's on
#: the input's tyres (:func:`.tyres.ground_tyre_rings`; built-in offroad with a lower
#: roof, style fidelity 0.587 -> 0.391, docs/fit.md). ``bench/fit.py --no-tyres`` turns
#: it off.
TYRE_RINGS = True

#: Where the prior is centred at a member (no cage), warp it along its length so that
#: its axles land on the input's, read off the tyres' lower arcs
#: (:func:`.axles.matched_wheelbase`; built-in luxury 0.61 -> 0.32 %, docs/fit.md).
#: ``bench/fit.py --no-axles`` turns it off.
WHEELBASE = True

#: A ring family's prior is centred at its nearest member whatever the ratio of the
#: members' scores (:func:`.morph.fit_nearest_member`; a ratio above 1 always picks
#: the nearest): its style cars are each built on one member, and the family's mean
#: with the cage fitted the built-in cars outside the family worse (offroad, roof 10 %
#: lower: 0.83 -> 0.30 %; rally 0.71 -> 0.30 %; docs/fit.md).
NEAREST_ALWAYS = 2.0

#: Above :data:`.noise.DENOISE_ABOVE` the fit works on the input smoothed along its
#: normals and reads its corners off smoothed heights (:mod:`.noise`; Umetani cars at
#: 0.2 % noise 0.20-0.70 -> 0.13-0.45 %, docs/fit.md). ``bench/fit.py --no-denoise`` turns it
#: off.
DENOISE = True
#: The vertices the input does not support stay at the prior's places
#: (:func:`.extend.at_prior`) instead of following the spline of their surroundings'
#: displacement (:func:`.extend.extend`): off -- measured better on a scan's floor pan
#: (correspondence) and as good on the wheels, but worse in style fidelity on a floor
#: pan (car 4 0.46 -> 0.67: the step at the band's edge; docs/fit.md, *A scan without
#: its underside*)
EXTEND_AT_PRIOR = False

#: Where the prior is centred at the family's mean, slide every vertex tangentially on the
#: input until its feature (the scale-free signed bending of :mod:`.features`) matches
#: the prior members' mean at that vertex. Off: the held-out Umetani cars' true vertices
#: match the members' mean feature worse than the fit does, and the slide made every
#: measured Umetani car worse (docs/fit.md, *The feature slide*). ``bench/fit.py
#: --feature-slide`` turns it on; turning it on changes the fit's output (bump ``ALGORITHM``).
FEATURE_SLIDE = False

#: How the outer skin, the fit's target, is found (:mod:`.outer`; docs/fit.md).
#: ``bench/fit.py --outer`` changes it to measure the alternatives in one run.
OUTER_METHOD: OuterMethod = "visibility"

#: A snapped frame is turned about the lateral axis where the input's ground (its four
#: tyre contact patches, :func:`.landmarks.ground_pitch`) is pitched more than this
#: (degrees) from the family's mean: a car tilted about its lateral axis alone (a ramp)
#: keeps a level mirror plane and a frame within the snapping angle, so the snap kept
#: its pitch (Umetani car 4 pitched 8 degrees: fitted backwards, 60 % off; the built-in
#: gt at 3 degrees: 0.81 %). The members' own ground pitch: Umetani 0.0-1.6 degrees,
#: built-in -0.8-0.3, at most 1.0 from their mean (docs/fit.md)
GROUND_PITCH_DEGREES = 2.0

#: Changes whenever the same input gives another fit (part of the cache key).
ALGORITHM = 11


class FitParams(BaseModel):
    """Options of :func:`fit_mesh` (the service's request body uses the same fields)."""

    model_config = ConfigDict(extra="forbid")

    up_axis: Axis = Field("auto", description="the input's up axis, e.g. 'z' or '-y'")
    forward_axis: Axis = Field("auto", description="the input's forward (front) axis")
    unit: Unit = Field("auto", description="the input's length unit")
    landmarks: dict[int, tuple[float, float, float]] | None = Field(
        None, description="template vertex index -> point in the input's coordinates"
    )
    auto_landmarks: bool = Field(True, description="bumper, roof and tyre landmarks")
    samples: int = Field(10_000, ge=1000, le=200_000, description="input surface samples")
    max_fit_faces: int = Field(
        FIT_MAX_FACES,
        ge=2000,
        le=1_000_000,
        description="faces of the decimated copy used for fitting",
    )
    check_quality: bool = Field(True, description="raise fit-quality-too-low on a bad fit")


@dataclass
class FitResult:
    """The fitted mesh, its report, the similarity used and the prior fit."""

    mesh: Mesh
    report: FitReport
    similarity: Similarity
    prior: np.ndarray


def _members(template: Mesh, prototypes: Sequence[Mesh] | None) -> list[np.ndarray]:
    members = [template.vertices]
    for p in prototypes or ():
        if p.topology_id != template.topology_id:
            raise TopologyMismatchError(
                f"prototype {p.name!r} has topology {p.topology_id}, the template "
                f"{template.name!r} has {template.topology_id}: a prior needs one "
                "connectivity",
                code="topology-mismatch",
            )
        if not any(np.array_equal(p.vertices, m) for m in members):
            members.append(p.vertices)
    return members


def _axis_name(R: np.ndarray, row: int) -> str:
    v = R[row]
    i = int(np.argmax(np.abs(v)))
    if abs(v[i]) < 0.999:
        return "[" + ", ".join(f"{x:.3f}" for x in v) + "]"
    return ("-" if v[i] < 0 else "") + "xyz"[i]


def fit_mesh(
    mesh: Mesh,
    template: Mesh,
    prototypes: Sequence[Mesh] | None = None,
    params: FitParams | dict | None = None,
    progress: Progress | None = None,
) -> FitResult:
    """Fit ``template``'s connectivity onto ``mesh``; see the module docstring.

    Parameters
    ----------
    mesh
        The user's car: any triangulation (quads arrive fan-triangulated), any
        vertex order, components, holes; in any axes and unit.
    template
        The family member whose faces the result gets (its frame: +y up, +z forward,
        metres).
    prototypes
        Family members sharing the template's connectivity: the morphable prior.
    params
        :class:`FitParams`.

    Raises
    ------
    FitQualityError
        ``fit-quality-too-low`` with the report, when ``params.check_quality``.
    """
    p = FitParams.model_validate(params or {})
    clock = _Clock()

    def stage(f: float, s: str) -> None:
        if progress:
            progress(f, s)

    stage(0.0, "prepare")
    src = prepare_input(mesh, p, vertex_spacing(template.vertices, template.faces))
    clock.lap("prepare")

    # 1. frame
    stage(0.05, "frame")
    model = MorphableModel.from_members(_members(template, prototypes), template.faces)
    fr = choose_frame(src, template, model, p)
    surf = Surface(fr.similarity.apply(src.fit.vertices), src.fit.faces)
    P, N = surf.sample(p.samples)
    clock.lap("frame")

    # 2. prior (+ landmarks)
    stage(0.2, "prior")
    user = user_landmarks(p, fr.similarity)
    pr = fit_prior(model, surf, P, N, user, p.auto_landmarks)
    prior = pr.morph
    if pr.cage is not None:
        prior, pr = cage_prior(pr, surf, P, N, user, fr.similarity.apply(src.V),
                               template.faces, src.noise if src.denoised else 0.0)
    clock.lap("prior")

    # 3. refine
    stage(0.35, "refine")
    # automatic landmarks steer the prior's global shape only: pulling single vertices
    # in the free stage distorted their neighbourhoods (measured, docs/fit.md)
    X = refine(prior, template.faces, surf, P, N, landmarks=user,
               progress=lambda f: stage(0.35 + 0.45 * f, "refine"))
    X = untangle(X, prior, template.faces)
    clock.lap("refine")

    # 4. project onto the full-resolution input
    stage(0.8, "project")
    full = (surf if src.fit.faces is src.F or len(src.fit.faces) == len(src.F)
            else Surface(fr.similarity.apply(src.V), src.F))
    Y = project(X, template.faces, full, reference=prior)
    clock.lap("project")

    # 4b. along the family's lines: the prior's remaining error is a tangential slide
    # that no surface distance sees; in the read-off cage each vertex's members lie on
    # one line of the parameter space, and where that line crosses the input is a place
    # found without correspondence (Umetani mean 0.67 -> 0.45 %, docs/fit.md)
    moved = None
    if pr.cage is not None and pr.corners is not None and CAGE_LINES:
        stage(0.85, "lines")
        Y, moved = follow_lines(pr.cage, pr.corners, Y, surf, full, user, template.faces,
                                prior)
        clock.lap("lines")
    Y, shares = family_rules(pr, Y, full, user, template.faces, prior, stage, clock,
                             src.noise if src.denoised else 0.0)

    # 4b'. the feature slide (off); 4c. the vertices the input does not support
    Y, placed = slide_and_extend(pr, Y, template.faces, full, prior, user, stage, clock)

    # 5. report
    stage(0.9, "report")
    report = fit_report(mesh, template, src, fr, pr, Y, prior, surf, full, clock, placed,
                        cage_lines=moved, **shares)
    stage(1.0, "done")
    if p.check_quality:
        raise_if_bad(report)
    return FitResult(fitted_mesh(mesh, template, Y, report), report, fr.similarity, prior)


def fitted_mesh(mesh: Mesh, template: Mesh, Y: np.ndarray, report: FitReport) -> Mesh:
    """The template's faces on the fitted vertices ``Y``, with the fit's provenance; it
    wears the template's UVs and materials (:mod:`lineup.surface`), whose faces it has."""
    meta: dict[str, Any] = {
        "fitted_from": mesh.geometry_hash,
        "template": template.name,
        "template_topology": template.topology_id,
        "fit_report": report.to_dict(),
    }
    worn = surface_of(template)
    if worn is not None:
        meta["surface"] = worn
    return Mesh(Y, template.faces, f"{mesh.name}-fitted", meta)


class _Clock:
    """The seconds of each stage of a fit, for the report (``seconds``)."""

    def __init__(self) -> None:
        self.start = self.last = time.perf_counter()
        self.seconds: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.seconds[name] = round(now - self.last, 3)
        self.last = now

    def finish(self) -> dict[str, float]:
        """The laps with ``report`` (the time since the last lap) and ``total``."""
        now = time.perf_counter()
        self.seconds["report"] = round(now - self.last, 3)
        self.seconds["total"] = round(now - self.start, 3)
        return self.seconds


@dataclass(frozen=True)
class FitInput:
    """The input's outer skin as repaired ``(V, F)``, its decimated fitting copy and
    samples, the input stage's report (:func:`lineup.meshio.repair_mesh`) and the outer
    skin's (:func:`.outer.outer_skin`: what was set aside as interior); ``noise`` is the
    outer skin's along its normals (:func:`.noise.noise_level`, a fraction of the
    diagonal); where it is above :data:`.noise.DENOISE_ABOVE` on an input sampled at
    least as finely as the template (:func:`.noise.smooths`), ``V`` and the fitting copy
    are smoothed along the normals (:func:`.noise.denoise`, ``denoised``)."""

    V: np.ndarray
    F: np.ndarray
    fit: Surface
    samples: np.ndarray
    repair: RepairReport
    outer: OuterReport | None = None
    noise: float = 0.0
    denoised: bool = False


def prepare_input(mesh: Mesh, p: FitParams, template_spacing: float = 0.0) -> FitInput:
    """The input stage (:mod:`lineup.meshio.repair`: weld, drop what has no area and
    what no face uses, orient), the outer skin (:mod:`.outer`: interior parts set
    aside, outer panels turned outwards), smoothed where it is noisy and sampled at
    least as finely as the template (``template_spacing``, :func:`.noise.smooths`; 0:
    never), then a decimated copy for fitting.

    Raises
    ------
    MeshError
        ``non-finite-vertices``, or ``degenerate-faces`` (zero extent, no face with area).
    """
    repaired, repair, _, face_map = repair_with_maps(mesh)
    named = body_labels(mesh.metadata, mesh.n_faces)
    bodies, names = (named[0][face_map], named[1]) if named else (None, None)
    skin = outer_skin(repaired.vertices, repaired.faces, OUTER_METHOD, bodies, names)
    # what a viewer dims: the input's own face indices (the repair drops, never reorders)
    ranges, complete = index_ranges(face_map[~skin.outer])
    outer = skin.report.model_copy(update={"interior_ranges": ranges,
                                           "ranges_complete": complete})
    V, F = used_part(repaired.vertices, skin.faces[skin.outer])
    # a scan's noise moves the corners the construction is replayed from, and every
    # vertex lands on the noisy surface: smoothed along the normals, the six Umetani
    # cars at 0.2 % noise 0.20-0.70 -> 0.13-0.45 % (docs/fit.md, *Noisy inputs*)
    noise = noise_level(V, F)
    smoothed = DENOISE and smooths(noise, vertex_spacing(V, F), template_spacing)
    if smoothed:
        V = denoise(V, F)
    fit_src = decimated(V, F, p.max_fit_faces)
    P0, _ = fit_src.sample(p.samples)
    return FitInput(V, F, fit_src, P0, repair, outer, noise, smoothed)


@dataclass(frozen=True)
class FrameChoice:
    """The input's unit and rotation into the template's frame, and how they were found.

    ``scores`` are the short prior fits' residuals of the axis-sign hypotheses (empty
    when only one was left); ``info`` is :func:`.frame.candidate_rotations`' report.
    """

    similarity: Similarity
    rotation: np.ndarray
    unit: str
    scores: list[float]
    info: dict[str, object]


def choose_frame(src: FitInput, template: Mesh, model: MorphableModel, p: FitParams) -> FrameChoice:
    """Unit and axes of the input (:mod:`.frame`) as a similarity into the template frame.

    The unit is read off the car's length against the template's unless given; of
    several axis-sign hypotheses each is scored by a 6-iteration prior fit on 3000
    samples and the smallest residual wins. The similarity keeps the car's own size.
    """
    P0 = src.samples
    axes, _ = frame.principal_axes(P0)
    length = float(np.ptp(P0 @ axes[:, 0]))
    t_bounds = template.bounds
    t_length = float(np.ptp(template.vertices[:, frame.FORWARD]))
    unit = frame.detect_unit(length, t_length) if p.unit == "auto" else p.unit
    scale = frame.UNITS[unit]
    rotations, frame_info = frame.candidate_rotations(P0, p.up_axis, p.forward_axis)
    levelled = [0.0] * len(rotations)
    if len(rotations) == 4 and frame_info["axis_aligned"]:
        family = float(np.mean([landmarks.ground_pitch(m) or 0.0 for m in model.members]))
        rotations, levelled = map(list, zip(*(ground_levelled(R, scale * P0, family)
                                              for R in rotations), strict=True))

    def similarity_for(R: np.ndarray) -> Similarity:
        Q = scale * src.V @ R.T  # the vertices' box: samples fall short of the extremes
        return Similarity(R, scale, frame.placement(Q, t_bounds))

    def score(R: np.ndarray) -> float:
        surf = Surface(similarity_for(R).apply(src.fit.vertices), src.fit.faces)
        Ps, Ns = surf.sample(3000, seed=1)
        return fit_morph(model, surf, Ps, Ns, iterations=6).residual

    scores = [score(R) for R in rotations] if len(rotations) > 1 else []
    best = int(np.argmin(scores)) if scores else 0
    R = rotations[best]
    if levelled[best]:
        # the ground's pitch is the members' to +-1 degree: the short prior fit settles it
        R, finer = level_pitch(R, score, span=2.0)
        frame_info = {**frame_info, "pitch_degrees": levelled[best] + finer}
    if len(rotations) == 4 and not frame_info["axis_aligned"]:
        # a tilted car: its mirror plane fixed the lateral axis, its principal axes leave
        # the pitch 2-6 degrees off (front and rear differ); the family is level
        R, pitch = level_pitch(R, score)
        frame_info = {**frame_info, "pitch_degrees": pitch}
    return FrameChoice(similarity_for(R), R, unit, scores, frame_info)


def ground_levelled(R: np.ndarray, P: np.ndarray, family: float) -> tuple[np.ndarray, float]:
    """``R`` turned about the template's lateral axis so that the ground under the
    points ``P`` (:func:`.landmarks.ground_pitch`, in the frame ``R`` gives) has the
    family's pitch ``family``, where it is more than :data:`GROUND_PITCH_DEGREES` off;
    returns the rotation and the turn (degrees; 0: left as it was)."""
    pitch = landmarks.ground_pitch(P @ R.T)
    if pitch is None or abs(pitch - family) <= GROUND_PITCH_DEGREES:
        return R, 0.0
    lateral = np.array([1.0, 0.0, 0.0])
    # frame.turn is right-handed about +x: a turn by d takes +z (the front) towards -y,
    # lowering the ground's pitch by d
    d = pitch - family
    return np.stack([frame.turn(row, lateral, d) for row in np.eye(3)], axis=1) @ R, float(d)


def level_pitch(R: np.ndarray, score: Callable[[np.ndarray], float],
                span: float = 8.0) -> tuple[np.ndarray, float]:
    """``R`` turned about the template's lateral axis by the pitch (degrees, within
    ``+-span``) whose short prior fit ``score`` is least (:func:`.frame.golden_minimum`;
    on level cars that optimum scatters by 1-2 degrees)."""
    lateral = np.array([1.0, 0.0, 0.0])

    def turned(deg: float) -> np.ndarray:
        return np.stack([frame.turn(row, lateral, deg) for row in np.eye(3)], axis=1) @ R

    # 9 evaluations leave a 0.3-degree bracket, well inside the optimum's own scatter
    best = frame.golden_minimum(lambda d: score(turned(d)), -span, span, evaluations=9)
    return turned(best), float(best)


Landmarks = tuple[np.ndarray, np.ndarray, float]


def user_landmarks(p: FitParams, sim: Similarity) -> Landmarks | None:
    """The user's landmarks ``(template ids, points in the template frame, weight)``."""
    if not p.landmarks:
        return None
    ids = np.array(list(p.landmarks), dtype=np.int64)
    pts = sim.apply(np.array(list(p.landmarks.values()), dtype=np.float64))
    return ids, pts, USER_LANDMARK_WEIGHT


@dataclass(frozen=True)
class PriorFit:
    """The morphable prior fitted to the input, before the cage.

    ``morph`` is the morphable model's fit (the verdict's ``prior_chamfer`` is
    measured on it), ``model`` the model (member-centred where a member is nearest,
    ``nearest >= 0``), ``cage`` the cage model that refits it (``None``: no cage) and
    ``corners`` the input's support points the cage is pinned to (``None``: fitted).
    ``input_axles`` are the input's axles (:func:`.axles.axle_stations` on the fitting
    surface, read once for the wheelbase and the tyre rings; ``None``: no tyres or
    openings shown).
    """

    morph: np.ndarray
    model: MorphableModel
    nearest: int
    member_scores: object
    landmarks: dict[str, object]
    cage: CageModel | None
    corners: np.ndarray | None = None
    input_axles: AxleStations | None = None


def fit_prior(
    model: MorphableModel,
    surf: Surface,
    P: np.ndarray,
    N: np.ndarray,
    user: Landmarks | None,
    auto_landmarks: bool,
) -> PriorFit:
    """The morphable prior (:mod:`.morph`) with user and automatic landmarks.

    The nearest member's fit first; where one member is clearly nearest the model is
    centred at it. Automatic landmarks (bumper, roof, tyres: :mod:`.landmarks`) join
    the user's for a second fit. Where the family's mean is the centre the result
    names the cage model that refits it (:func:`cage_prior`); elsewhere the fit's
    wheelbase is matched to the input's axles (:func:`.axles.matched_wheelbase`;
    ``landmarks["axles"]``, ``None`` where either shows no tyres).
    """
    # a ring family's style cars are each built on one member (the built-in family):
    # centred at the nearest member even where none is clearly nearest -- a car outside
    # the family (the offroad with its roof 10 % lower: no member within the ratio) was
    # fitted from the family's mean through the cage, 0.83 % against 0.30 % (docs/fit.md)
    ratio = NEAREST_ALWAYS if RingPlanes.from_members(model.members) else NEAREST_RATIO
    mf, nearest, member_scores = fit_nearest_member(model, surf, P, N, landmarks=user,
                                                    nearest_ratio=ratio)
    model = model.centred_at(nearest) if nearest >= 0 else model
    lm_info: dict[str, object] = {"user": 0 if user is None else len(user[0])}
    if auto_landmarks:
        ids, pts, names = landmarks.pairs(mf.vertices, P)
        lm_info["automatic"] = names
        lm: Landmarks = (ids, pts, AUTO_LANDMARK_WEIGHT)
        if user is not None:
            lm = (
                np.concatenate([user[0], ids]),
                np.concatenate([user[1], pts]),
                USER_LANDMARK_WEIGHT,
            )
        if len(ids):
            mf = fit_morph(model, surf, P, N, landmarks=lm)
    # the cage's 24 degrees of freedom replace the per-axis scale's 6 where the family's
    # mean is the centre (the Umetani cars: correspondence error 1.25 -> 1.11 % mean,
    # docs/fit.md); a prototype-based style car keeps its member-centred fit, which the
    # cage (centred at the mean) made worse (0.20 -> 0.97 %, measured)
    cage = (
        CageModel.from_members(model.members, model.faces)
        if (CAGE_PRIOR and nearest < 0)
        else None
    )
    X = mf.vertices
    axles = axle_stations(surf.vertices, surf.faces) if WHEELBASE or TYRE_RINGS else None
    if cage is None and WHEELBASE:
        # a member's wheelbase is not the input's: the refinement would keep its rings
        # at the member's stations (the luxury: 0.61 -> 0.32 %, docs/fit.md)
        X, lm_info["axles"] = matched_wheelbase(X, model.faces, axles)
    return PriorFit(X, model, nearest, member_scores, lm_info, cage, input_axles=axles)


def cage_prior(
    pr: PriorFit,
    surf: Surface,
    P: np.ndarray,
    N: np.ndarray,
    user: Landmarks | None,
    V_template_frame: np.ndarray,
    faces: np.ndarray,
    noise: float = 0.0,
) -> tuple[np.ndarray, PriorFit]:
    """The prior refit by the cage model (:mod:`.cage`), untangled against the morph fit,
    then its wheelbase matched to the input's axles as a member-centred prior's is
    (:func:`.axles.matched_wheelbase`; a family without tyres, the Umetani cars, is
    unchanged). ``noise``: the input's (:func:`.noise.corner_points` reads its corners).
    Returns the prior and ``pr`` with the cage (``None``: it failed), its pinned corners
    and ``landmarks["axles"]``.

    Only user landmarks pull in the cage fit (the automatic ones made it worse:
    measured). A non-finite cage fit is dropped: the morphable fit stays the prior.
    """
    assert pr.cage is not None
    corners = None
    if pr.cage.anchored and CAGE_CORNERS:
        # every member's corner vertex is the point of its surface farthest along its
        # cube diagonal: on the input that point is read off without correspondence
        # (from the full-resolution vertices: a support point is a vertex), where the
        # ICP's tangential blindness left the fitted corners 0.6-6 % off (docs/fit.md)
        Vs = V_template_frame
        corners = Vs[corner_points(Vs, noise)]
    cf = fit_cage(pr.cage, surf, P, N, pr.morph, landmarks=user, corners=corners).vertices
    # every triangle the guard of :mod:`.project` later measures against must be a
    # sound one: where the cage fit turns or collapses some of the morphable fit's
    # triangles, those are blended back towards it (``untangle``)
    finite = bool(np.isfinite(cf).all())
    prior = untangle(cf, pr.morph, faces) if finite else pr.morph
    pr = dataclasses.replace(pr, cage=pr.cage if finite else None, corners=corners)
    if WHEELBASE:
        # the cage's trilinear map stretches the car as a whole: a car longer between its
        # axles than at its ends (the built-in rally 15 % longer, lower, narrower, fitted
        # through the cage: rear axle 0.2 m off, 1.97 -> 0.66 %) keeps the family's
        # stations (docs/fit.md, *The built-in family outside itself*)
        prior, pr.landmarks["axles"] = matched_wheelbase(prior, faces, pr.input_axles)
    return prior, pr


def follow_lines(
    cage: CageModel,
    corners: np.ndarray,
    Y: np.ndarray,
    surf: Surface,
    full: Surface,
    user: Landmarks | None,
    faces: np.ndarray,
    prior: np.ndarray,
) -> tuple[np.ndarray, float]:
    """Each vertex moved along its line of the read-off cage onto the input, then
    ``LINE_BLEND`` of the way back to ``Y`` (:func:`.cage.blend_crossings`; 0: off).

    Returns the new vertices and the fraction of vertices that moved. A user's
    landmark is the user's word: it stays put. The moved vertices are untangled back
    to ``Y`` (sound against the prior), then lightly projected onto the full surface
    (the crossings are on the fitting copy) with its own guard.
    """
    Z, ok = along_lines(VertexLines.from_model(cage), corners, Y, surf)
    if user is not None:
        Z[user[0]], ok[user[0]] = Y[user[0]], False
    moved = float(ok.mean())
    # the crossing's error is the line's (the input car off the members' line), the
    # projected fit's the prior's slide; partly independent, so a convex blend of the two
    # is nearer the truth than either (the inverse-variance weight of their mean errors
    # over the Umetani cars, 0.46 and 0.66 %: 0.46^2 / (0.46^2 + 0.66^2) = 0.33; docs/fit.md)
    if LINE_BLEND:
        Z = blend_crossings(Z, Y, LINE_BLEND)
    Z = untangle(Z, Y, faces, reference=prior)
    return project(Z, faces, full, reference=prior), moved


def family_rules(
    pr: PriorFit,
    Y: np.ndarray,
    full: Surface,
    user: Landmarks | None,
    faces: np.ndarray,
    prior: np.ndarray,
    stage: Callable[[float, str], None],
    clock: _Clock,
    noise: float = 0.0,
) -> tuple[np.ndarray, dict[str, float | None]]:
    """The stages that apply a rule read off the family's members: the ``replay`` of
    its construction (:func:`replay_construction`), its ``rings`` kept planar
    (:func:`keep_rings_planar`), then its rings over the ``tyres`` stood on them
    (:func:`stand_on_tyres`); each is a no-op (``None``) on a family without its rule.
    Returns the vertices and the shares moved (``prior.replayed``,
    ``prior.ring_planes``, ``prior.tyre_rings``)."""
    shares: dict[str, float | None] = {"replayed": None, "ring_planes": None,
                                       "tyre_rings": None}
    rule = FamilyRule(pr, full, user, faces, prior)
    if REPLAY:
        stage(0.86, "replay")
        Y, shares["replayed"] = replay_construction(rule, Y, noise)
        clock.lap("replay")
    if RING_PLANES:
        stage(0.865, "rings")
        Y, shares["ring_planes"] = keep_rings_planar(rule, Y)
        clock.lap("rings")
    if TYRE_RINGS:
        stage(0.867, "tyres")
        Y, shares["tyre_rings"] = stand_on_tyres(rule, Y)
        clock.lap("tyres")
    return Y, shares


@dataclass(frozen=True)
class FamilyRule:
    """What a family rule's stage reads: the prior fit (its model's members), the
    input's full-resolution surface, the user's landmarks, the template's faces and the
    prior's vertices (the reference every untangle judges against)."""

    pr: PriorFit
    full: Surface
    user: Landmarks | None
    faces: np.ndarray
    prior: np.ndarray

    @functools.cached_property
    def rings(self) -> RingPlanes | None:
        """The members' rings (:meth:`.rings.RingPlanes.from_members`), read once for the
        stages that use them."""
        return RingPlanes.from_members(self.pr.model.members)

    def held(self, Y: np.ndarray) -> np.ndarray:
        """The vertices a rule leaves where they are (a mask): the user's landmarks and
        those the input does not support (the ``extend`` stage's,
        :func:`.extend.unsupported`: a wheel over an empty arch, which a move onto the
        closest surface point would hide from it)."""
        fixed = unsupported(Y, self.faces, self.full)
        if self.user is not None:
            fixed[self.user[0]] = True
        return fixed

    def untangled(self, Z: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """``Z`` untangled back to ``Y``, sound against the prior and facing the way the
        input does: the report's flipped / degenerate count stays 0."""
        return untangle(Z, Y, self.faces, reference=self.prior, surface=self.full)


def replay_construction(rule: FamilyRule, Y: np.ndarray, noise: float = 0.0
                        ) -> tuple[np.ndarray, float | None]:
    """The family's construction replayed on the input (:func:`.replay.replay`) where
    its members are one (:meth:`.replay.SubdivisionModel.from_members`) whose cube
    corners are each member's support points along the cube diagonals
    (:func:`.cage.anchored`): the input's are read off its full-resolution vertices,
    as the cage's are (smoothed where the input is noisy, ``noise``:
    :func:`.noise.corner_points`). Returns the vertices and the share placed by the replay
    (``None``: the family is not such a subdivision, ``Y`` unchanged). Whatever the
    prior's centre: an input car that is a member of the set is replayed too.

    The crossings are on the full-resolution surface, so no projection follows; the
    replayed vertices are untangled back to ``Y`` (sound against the prior) and the
    report's flipped / degenerate count stays 0 by the same construction as the line
    step's. A user's landmark stays put and its children are cast from it.
    """
    pr, full, user, faces = rule.pr, rule.full, rule.user, rule.faces
    model = SubdivisionModel.from_members(pr.model.members, faces)
    if model is None:
        return Y, None
    members = np.stack(pr.model.members)
    ids = corner_vertices(members.mean(axis=0))  # the family's corner vertex per diagonal
    if set(ids.tolist()) != set(model.corners.tolist()) or not anchored(members, ids):
        return Y, None
    used = full.vertices[np.unique(full.faces)]
    corners = np.empty((len(Y), 3))
    corners[ids] = used[corner_points(used, noise)]  # diagonal order -> vertex order
    Z, placed = replay(model, corners[model.corners], full, Y,
                       None if user is None else user[0])
    # the prior folds where the cube's edges run over the car's creases: the held-out
    # cars' own triangles are turned from it there, facing the way the input does
    return rule.untangled(Z, Y), float(placed.mean())


def keep_rings_planar(rule: FamilyRule, Y: np.ndarray) -> tuple[np.ndarray, float | None]:
    """Each ring of the family (:meth:`.rings.RingPlanes.from_members`) brought to one
    cross-section on the input (:func:`.rings.planar_rings`); returns the vertices and
    the share moved (``None``: the family has no rings, ``Y`` unchanged). A user's
    landmark stays put, and so do the vertices the input does not support (the
    ``extend`` stage's, :func:`.extend.unsupported`: a wheel over an empty arch); the
    result is untangled back to ``Y`` (sound against the prior), so the report's flipped
    / degenerate count stays 0 as after the line step."""
    rings = rule.rings
    if rings is None:
        return Y, None
    Z, share = planar_rings(rings, Y, rule.full, vertex_normals(rule.prior, rule.faces),
                            rule.held(Y))
    return rule.untangled(Z, Y), share


def stand_on_tyres(rule: FamilyRule, Y: np.ndarray) -> tuple[np.ndarray, float | None]:
    """Each ring of the family over a tyre stood on the input's tyre
    (:func:`.tyres.ground_tyre_rings`) where every member stands so on its own
    (:func:`.tyres.holds_on_members`) and the input shows tyres; returns the vertices
    and the share moved (``None``: no such rule or no tyres, ``Y`` unchanged). Landmarks
    and unsupported vertices stay put, and the result is untangled back to ``Y`` as the
    rings' is."""
    rings = rule.rings
    if rings is None or not holds_on_members(rings, rule.pr.model.members, rule.faces):
        return Y, None
    axles = rule.pr.input_axles
    if axles is None or axles.ground == (None, None):
        return Y, None
    Z, share = ground_tyre_rings(rings, Y, rule.full, axles, rule.held(Y))
    return rule.untangled(Z, Y), share


def slide_and_extend(
    pr: PriorFit,
    Y: np.ndarray,
    faces: np.ndarray,
    full: Surface,
    prior: np.ndarray,
    user: Landmarks | None,
    stage: Callable[[float, str], None],
    clock: _Clock,
) -> tuple[np.ndarray, np.ndarray]:
    """The ``features`` stage where ``FEATURE_SLIDE`` is on and the prior is the family's
    mean (:func:`slide_features`), then the ``extend`` stage; returns the vertices and the
    mask of those the extension placed."""
    if FEATURE_SLIDE and pr.cage is not None:  # off: measured to move away from the truth
        stage(0.87, "features")
        Y = slide_features(pr, Y, faces, full, prior)
        clock.lap("features")
    # what the input does not support (no wheels to land on) follows the smooth
    # deformation of its surroundings instead of the pull towards the hole's rim
    # (offroad without wheels: wheel vertices' error 1.39 -> 0.42 %, docs/fit.md)
    stage(0.88, "extend")
    placed = unsupported(Y, faces, full, None if user is None else user[0])
    Y = (at_prior if EXTEND_AT_PRIOR else extend)(Y, prior, faces, placed, full)
    clock.lap("extend")
    return Y, placed


def slide_features(pr: PriorFit, Y: np.ndarray, faces: np.ndarray, full: Surface,
                   prior: np.ndarray) -> np.ndarray:
    """``Y`` slid on the input towards the prior members' features (:func:`.features.slide`),
    untangled back to ``Y`` (sound against the prior) and projected with its guard, as the
    line step's result is: the report's flipped / degenerate count stays 0."""
    Z = slide(Y, faces, full, Target.from_members(pr.model.members, faces))
    Z = untangle(Z, Y, faces, reference=prior)
    return project(Z, faces, full, reference=prior)


def fit_report(
    mesh: Mesh,
    template: Mesh,
    src: FitInput,
    fr: FrameChoice,
    pr: PriorFit,
    Y: np.ndarray,
    prior: np.ndarray,
    surf: Surface,
    full: Surface,
    clock: _Clock,
    placed: np.ndarray | None = None,
    *,
    cage_lines: float | None = None,
    replayed: float | None = None,
    ring_planes: float | None = None,
    tyre_rings: float | None = None,
) -> FitReport:
    """The quality report of the fit ``Y`` (:mod:`.quality`) with its verdict.

    The verdict's ``prior_chamfer`` stays the per-axis model's: its threshold was set
    on it, and the cage's 18 more degrees of freedom would wrap a box or a bunny closer.
    ``placed`` (the vertices the extension placed: no input near them) marks the faces
    left out of the fit-to-input half of every distance (:mod:`.quality`).
    """
    faces = template.faces
    unheld = (np.zeros(len(faces), dtype=bool) if placed is None
              else placed[faces].any(axis=1))
    areas = face_normals(Y, faces)[1]
    share = float(areas[unheld].sum() / areas.sum()) if areas.sum() > 0 else 0.0
    dist = surface_distances(Y, faces, full, count=20_000, supported=~unheld)
    prior_dist = surface_distances(pr.morph, faces, surf, count=5_000, seed=7,
                                   supported=~unheld)
    flipped, degenerate = face_checks(Y, prior, template.faces, full.diagonal, full)
    seconds = clock.finish()
    cage, corners = pr.cage, pr.corners
    return judge(
        FitReport(
            **dist,
            flipped_faces=flipped,
            degenerate_faces=degenerate,
            prior_chamfer=prior_dist["chamfer"],
            transform=fr.similarity.to_dict(),
            unit=fr.unit,
            up_axis=_axis_name(fr.rotation, frame.UP),
            forward_axis=_axis_name(fr.rotation, frame.FORWARD),
            input_vertices=mesh.n_vertices,
            input_faces=mesh.n_faces,
            fit_faces=int(len(src.fit.faces)),
            input_noise=src.noise,
            input_denoised=src.denoised,
            extended_vertices=0 if placed is None else int(placed.sum()),
            unsupported_share=share,
            template_vertices=template.n_vertices,
            seconds=seconds,
            repair=src.repair.model_dump(),
            interior=src.outer.model_dump() if src.outer else {},
            input_materials=input_materials(mesh, template, fr.similarity, Y),
            prior={
                "members": len(pr.model.members),
                "modes": pr.model.k,
                "centre": "mean" if pr.nearest < 0 else f"member {pr.nearest}",
                "cage": cage is not None,
                "cage_corners": None
                if cage is None
                else ("fitted" if corners is None else "support points"),
                "cage_lines": cage_lines,
                "replayed": replayed,
                "ring_planes": ring_planes,
                "tyre_rings": tyre_rings,
                "member_scores": pr.member_scores,
            },
            landmarks={
                **pr.landmarks,
                "axis_scores": [float(s) for s in fr.scores],
                **{k: v for k, v in fr.info.items() if k in ("axis_aligned", "pitch_degrees")},
            },
        )
    )
