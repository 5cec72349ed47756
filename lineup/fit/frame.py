"""The template's frame: up and forward axes, unit, and the similarity into it.

The family's frame is the Umetani cars' and the built-in cars': ``+y`` up, the length
along ``z`` (``+z`` forward), ``x`` lateral, metres. A user's car may come Z-up in
millimetres from a CAD tool, or tilted from a scanner. We map it by a similarity
``p' = s R p + t`` whose scale ``s`` is *only the unit conversion*: the car keeps its
own size (a 3.9 m compact stays 3.9 m long; the non-rigid fit bends the template onto
it, never the other way round).

Detection (each step overridable):

unit
    Of m, dm, cm, mm and inch we take the unit that puts the longest extent closest
    (in log scale) to the template's own length ``T``. Neighbouring candidates differ
    by 10 (m/dm/cm), 2.54 (cm/inch) and 25.4 (inch/mm), so the decision boundaries lie
    at ``T / sqrt(ratio)`` and ``T * sqrt(ratio)``: with a 4.6 m template a car in cm
    is recognised from 4.6/sqrt(2.54) = 2.89 m up, one in inches up to 7.33 m, and m,
    dm and mm over 1.45-14.5 m. Only a car shorter than 2.89 m drawn in cm is
    misread (as inches): give ``unit`` then.
axes
    Principal axes of the area-weighted surface (snapped to the coordinate axes when
    within 10 degrees: CAD exports are axis-aligned, and snapping keeps them exact).
    The longest is the length axis. Of the other two, the lateral axis is the one of
    *mirror symmetry* (cars are left/right symmetric; height is not), measured as the
    mean distance of the reflected samples to the surface. That leaves the signs:
    4 proper rotations (up +-, forward +-), which :mod:`lineup.fit.pipeline` scores by
    how well the family's morphable model fits each (a car upside down or backwards
    fits the family much worse than the right way up).
tilt
    A car's principal axes are 2-6 degrees off its own (front and rear differ), so
    snapping alone cannot tell a level car from one tilted by up to 10 degrees, and a
    kept tilt of 8-12 degrees made the sign scores pick a backwards car. The mirror
    plane can: it is found to 0.02-0.12 degrees on the bench's level cars
    (:func:`symmetry_normal`), and where it is more than ``SYMMETRY_SNAP_DEGREES``
    (0.4) off the snapped lateral axis -- or nothing was snapped -- the lateral axis is
    its normal and the length the plane's principal direction (:func:`level_axes`);
    the pitch about the lateral axis is then the prior fit's
    (:func:`lineup.fit.pipeline.level_pitch`). A car tilted about its lateral axis
    alone keeps a snapped frame (its mirror plane is level): give ``up_axis`` and
    ``forward_axis`` then, or level it.
translation
    The bounding box's lateral and longitudinal centre to the template's, its floor to
    the template's floor.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from scipy.spatial import cKDTree

from ..errors import LineupInputError

#: Metres per unit.
UNITS: dict[str, float] = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001, "inch": 0.0254}
Unit = Literal["auto", "m", "dm", "cm", "mm", "inch"]
Axis = Literal["auto", "x", "y", "z", "-x", "-y", "-z"]
AXIS_NAMES = ("x", "y", "z")
#: The template frame: x lateral, y up, z forward.
LATERAL, UP, FORWARD = 0, 1, 2
#: Principal axes closer than this to a coordinate axis are snapped onto it.
SNAP_DEGREES = 10.0
#: ... unless the car's mirror plane is farther than this from the snapped lateral
#: axis's: then the car is tilted, not a CAD export, and snapping would leave the tilt
#: in the frame (8-12 degrees of it made the sign scores pick a backwards car); level
#: cars' planes are 0.11 degrees off on the bench (the check's last step), a 1-degree
#: tilt's 0.6
SYMMETRY_SNAP_DEGREES = 0.4


@dataclass(frozen=True)
class Similarity:
    """``p' = scale * rotation @ p + translation`` (input frame -> template frame)."""

    rotation: np.ndarray
    scale: float
    translation: np.ndarray

    def apply(self, P: np.ndarray) -> np.ndarray:
        return self.scale * np.asarray(P) @ self.rotation.T + self.translation

    def invert(self, Q: np.ndarray) -> np.ndarray:
        return ((np.asarray(Q) - self.translation) / self.scale) @ self.rotation

    def to_dict(self) -> dict[str, Any]:
        return {
            "rotation": np.round(self.rotation, 12).tolist(),
            "scale": float(self.scale),
            "translation": [float(x) for x in self.translation],
        }


def parse_axis(text: str) -> tuple[int, float] | None:
    """``"z"`` -> ``(2, +1)``, ``"-y"`` -> ``(1, -1)``, ``"auto"`` -> None."""
    t = text.strip().lower()
    if t == "auto":
        return None
    sign = -1.0 if t.startswith("-") else 1.0
    t = t.lstrip("+-")
    if t not in AXIS_NAMES:
        raise LineupInputError(
            f"an axis is x, y, z, -x, -y, -z or auto, got {text!r}", code="invalid-axis"
        )
    return AXIS_NAMES.index(t), sign


def detect_unit(length: float, template_length_m: float) -> str:
    """The unit that makes ``length`` closest to ``template_length_m`` metres (log scale)."""
    if not np.isfinite(length) or length <= 0:
        raise LineupInputError("the mesh has zero extent", code="degenerate-faces")
    return min(UNITS, key=lambda u: abs(np.log(length * UNITS[u] / template_length_m)))


def principal_axes(P: np.ndarray) -> tuple[np.ndarray, bool]:
    """Columns = principal directions of the samples ``P``, largest variance first.

    Returns the axes and whether they were snapped to the coordinate axes.
    """
    X = P - P.mean(axis=0)
    _, _, Vt = np.linalg.svd(X, full_matrices=False)
    axes = Vt.T
    cos_snap = np.cos(np.radians(SNAP_DEGREES))
    idx = np.argmax(np.abs(axes), axis=0)
    if len(set(idx.tolist())) == 3 and np.all(np.abs(axes[idx, range(3)]) >= cos_snap):
        snapped = np.zeros((3, 3))
        snapped[idx, range(3)] = 1.0
        return snapped, True
    return axes, False


def mirror_asymmetry(P: np.ndarray, axis: np.ndarray, tree: cKDTree) -> float:
    """Mean distance of the samples reflected across the mid-plane normal to ``axis``."""
    c = 0.5 * (P @ axis).max() + 0.5 * (P @ axis).min()
    R = P - 2.0 * ((P @ axis) - c)[:, None] * axis[None, :]
    d, _ = tree.query(R)
    return float(d.mean())


def golden_minimum(f: Callable[[float], float], lo: float, hi: float,
                   evaluations: int = 12) -> float:
    """The minimiser of a unimodal ``f`` on ``[lo, hi]`` by golden-section search: the
    bracket shrinks by 0.618 per evaluation (12 of them: to 0.3 % of its width)."""
    g = (np.sqrt(5.0) - 1.0) / 2.0
    a, b = hi - g * (hi - lo), lo + g * (hi - lo)
    fa, fb = f(a), f(b)
    for _ in range(evaluations - 2):
        if fa <= fb:
            hi, b, fb = b, a, fa
            a = hi - g * (hi - lo)
            fa = f(a)
        else:
            lo, a, fa = a, b, fb
            b = lo + g * (hi - lo)
            fb = f(b)
    return a if fa <= fb else b


def turn(v: np.ndarray, axis: np.ndarray, degrees: float) -> np.ndarray:
    """``v`` turned about the unit ``axis`` (Rodrigues' formula)."""
    a = np.radians(degrees)
    return (v * np.cos(a) + np.cross(axis, v) * np.sin(a)
            + axis * (axis @ v) * (1.0 - np.cos(a)))


def symmetry_normal(P: np.ndarray, start: np.ndarray, tree: cKDTree,
                    span: float = 6.0, rounds: int = 2, evaluations: int = 12) -> np.ndarray:
    """The unit normal of the samples' mirror plane near ``start``: the normal turned
    about the two directions across it, each by the angle (within ``+-span`` degrees)
    of least :func:`mirror_asymmetry`, ``rounds`` times in turn.

    A mirror-symmetric shape's plane normal is a principal axis, so ``start`` (the
    principal axis of least asymmetry) is already near it -- except where two principal
    variances are close (a car as wide as it is tall: the van's axis is 4 degrees off),
    and the turns settle that.
    """
    n = start / np.linalg.norm(start)
    for _ in range(rounds):
        for k in range(2):
            e = np.linalg.svd(n[None, :])[2][1 + k]  # the two directions across n
            best = golden_minimum(
                lambda d, n=n, e=e: mirror_asymmetry(P, turn(n, e, d), tree),
                -span, span, evaluations)
            n = turn(n, e, best)
        span /= 4.0
    return n / np.linalg.norm(n)


def level_axes(P: np.ndarray, lateral: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(length, up)`` in the mirror plane of normal ``lateral``: the plane's principal
    direction of the samples (the length) and the direction across it (a pitch of a
    few degrees is left for the caller's prior fit to settle)."""
    X = P - P.mean(axis=0)
    X = X - np.outer(X @ lateral, lateral)
    _, _, Vt = np.linalg.svd(X, full_matrices=False)
    length = Vt[0] - (Vt[0] @ lateral) * lateral
    length /= np.linalg.norm(length)
    return length, np.cross(lateral, length)


def rotation_from(up: np.ndarray, forward: np.ndarray) -> np.ndarray:
    """The proper rotation taking ``up`` to +y and ``forward`` to +z (rows: x, y, z)."""
    up = up / np.linalg.norm(up)
    forward = forward - (forward @ up) * up
    forward = forward / np.linalg.norm(forward)
    lateral = np.cross(up, forward)
    return np.stack([lateral, up, forward])


def candidate_rotations(
    P: np.ndarray, up_axis: str = "auto", forward_axis: str = "auto"
) -> tuple[list[np.ndarray], dict[str, Any]]:
    """Proper rotations into the template frame consistent with the overrides.

    With both axes given there is one; otherwise the sign ambiguities are returned
    (up to 4) for the caller to score. ``info`` says what was detected.
    """
    up_o, fw_o = parse_axis(up_axis), parse_axis(forward_axis)
    eye = np.eye(3)
    axes, snapped = principal_axes(P)
    info: dict[str, Any] = {"axis_aligned": snapped}
    if up_o is not None and fw_o is not None:
        if up_o[0] == fw_o[0]:
            raise LineupInputError("up and forward must be different axes", code="invalid-axis")
        return [rotation_from(up_o[1] * eye[up_o[0]], fw_o[1] * eye[fw_o[0]])], info
    tree = cKDTree(P)
    if up_o is not None:
        ups = [up_o[1] * eye[up_o[0]]]
        rest = [axes[:, i] for i in range(3) if abs(axes[:, i] @ ups[0]) < 0.5]
        forwards_axis = max(rest, key=lambda a: np.ptp(P @ a))
        fws = [forwards_axis, -forwards_axis]
    elif fw_o is not None:
        fws = [fw_o[1] * eye[fw_o[0]]]
        rest = [axes[:, i] for i in range(3) if abs(axes[:, i] @ fws[0]) < 0.5]
        asym = [mirror_asymmetry(P, a, tree) for a in rest]
        up_axis_v = rest[int(np.argmax(asym))]
        ups = [up_axis_v, -up_axis_v]
    else:
        axes, info = _unsnapped_if_tilted(P, axes, snapped, tree, info)
        length = axes[:, 0]
        others = [axes[:, 1], axes[:, 2]]
        asym = [mirror_asymmetry(P, a, tree) for a in others]
        info["mirror_asymmetry"] = [float(a) for a in asym]
        up_axis_v = others[int(np.argmax(asym))]  # the lateral axis is the symmetric one
        ups, fws = [up_axis_v, -up_axis_v], [length, -length]
    rotations = [rotation_from(u, f) for u in ups for f in fws]
    return rotations, info


def _unsnapped_if_tilted(P: np.ndarray, axes: np.ndarray, snapped: bool, tree: cKDTree,
                         info: dict[str, Any]) -> tuple[np.ndarray, dict[str, Any]]:
    """The axes with the lateral one the car's mirror plane's normal, where the car is
    tilted: not snapped, or snapped while its mirror plane is more than
    ``SYMMETRY_SNAP_DEGREES`` off the snapped lateral axis. ``info["axis_aligned"]``
    says which: only a snapped frame is taken as level."""
    others = [axes[:, 1], axes[:, 2]]
    lateral = others[int(np.argmin([mirror_asymmetry(P, a, tree) for a in others]))]
    # one round settles a level car's plane to ~0.1 degree (the check); a tilted car's
    # gets a second, finer one
    n = symmetry_normal(P, lateral, tree, rounds=1, evaluations=9)
    if snapped and float(abs(n @ lateral)) >= np.cos(np.radians(SYMMETRY_SNAP_DEGREES)):
        return axes, info
    n = symmetry_normal(P, n, tree, span=1.5, rounds=1, evaluations=10)
    length, up = level_axes(P, n)
    return np.stack([length, up, n], axis=1), {**info, "axis_aligned": False}


def placement(P: np.ndarray, template_bounds: np.ndarray) -> np.ndarray:
    """Translation putting the (rotated, scaled) points' box on the template's floor
    and centring it laterally and longitudinally on the template's box."""
    lo, hi = P.min(axis=0), P.max(axis=0)
    tlo, thi = template_bounds
    t = 0.5 * (tlo + thi) - 0.5 * (lo + hi)
    t[UP] = tlo[UP] - lo[UP]
    return t
