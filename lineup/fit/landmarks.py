"""Landmarks: automatic car features, and user-given template-vertex -> point pairs.

Automatic landmarks are found the same way on the input and on the template (both in
the template frame: x lateral, y up, z forward), so that the feature *vertex* of the
template can be pulled onto the feature *point* of the input:

``front``, ``rear``   the bumper extremes: farthest points along +-z near the centre plane
``roof``              the highest point near the centre plane
``wheel_fl`` ...      the tyre contact patches: the mean of the lowest 2 % of the outer
                      points (|x| > 30 % of the half width) in each quadrant -- a car
                      stands on its tyres, so they are the lowest parts of each corner;
                      the patch's z is the axle's station, which fixes the wheelbase

User landmarks are ``{template vertex index: point in the input's own coordinates}``,
read from JSON (:func:`load_landmarks`) and pulled much harder than automatic ones.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import LineupInputError

NAMES = ("front", "rear", "roof", "wheel_fl", "wheel_fr", "wheel_rl", "wheel_rr")


def detect(P: np.ndarray) -> dict[str, np.ndarray]:
    """Automatic landmarks of a point set in the template frame (see the docstring)."""
    lo, hi = P.min(axis=0), P.max(axis=0)
    c = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo)
    x, y, z = (P - c).T
    centre = np.abs(x) < 0.15 * half[0]
    if centre.sum() < 3:
        centre = np.ones(len(P), dtype=bool)
    out: dict[str, np.ndarray] = {}
    for name, key in (("front", z), ("rear", -z), ("roof", y)):
        sel = np.flatnonzero(centre)
        out[name] = P[sel[np.argmax(key[sel])]]
    outer = np.abs(x) > 0.3 * half[0]
    for name, sx, sz in (("wheel_fl", -1, 1), ("wheel_fr", 1, 1),
                         ("wheel_rl", -1, -1), ("wheel_rr", 1, -1)):
        sel = np.flatnonzero(outer & (sx * x > 0) & (sz * z > 0.1 * half[2]))
        if len(sel) < 10:
            continue
        low = sel[np.argsort(y[sel])[: max(5, len(sel) // 50)]]
        out[name] = P[low].mean(axis=0)
    return out


def ground_pitch(P: np.ndarray) -> float | None:
    """The pitch (degrees, front up positive) of the ground a point set in the template
    frame stands on: the line from the rear tyre contact patches' midpoint to the front
    ones' (:func:`detect`), in the vertical plane along the length; ``None`` where a
    patch is missing."""
    d = detect(P)
    if not all(k in d for k in ("wheel_fl", "wheel_fr", "wheel_rl", "wheel_rr")):
        return None
    front = 0.5 * (d["wheel_fl"] + d["wheel_fr"])
    rear = 0.5 * (d["wheel_rl"] + d["wheel_rr"])
    return float(np.degrees(np.arctan2(front[1] - rear[1], front[2] - rear[2])))


def pairs(
    model_vertices: np.ndarray, input_points: np.ndarray
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Template vertex ids (nearest to the model's own landmarks) and input targets."""
    lm_model, lm_input = detect(model_vertices), detect(input_points)
    names = [n for n in NAMES if n in lm_model and n in lm_input]
    ids = np.array([int(np.argmin(np.linalg.norm(model_vertices - lm_model[n], axis=1)))
                    for n in names], dtype=np.int64)
    pts = np.array([lm_input[n] for n in names]).reshape(-1, 3)
    return ids, pts, names


def parse_landmarks(data: object, n_vertices: int) -> dict[int, tuple[float, float, float]]:
    """``{"12": [x, y, z], ...}`` or ``[{"vertex": 12, "point": [x, y, z]}, ...]``."""
    items: list[tuple[object, object]]
    if isinstance(data, dict):
        data = data.get("landmarks", data)
    if isinstance(data, dict):
        items = list(data.items())
    elif isinstance(data, list):
        try:
            items = [(d["vertex"], d["point"]) for d in data]
        except (TypeError, KeyError):
            raise LineupInputError("each landmark is {\"vertex\": i, \"point\": [x, y, z]}",
                                   code="invalid-landmarks") from None
    else:
        raise LineupInputError("landmarks must be a JSON object or list",
                               code="invalid-landmarks")
    out: dict[int, tuple[float, float, float]] = {}
    for key, point in items:
        try:
            i = int(key)  # type: ignore[call-overload]
            p = tuple(float(v) for v in point)  # type: ignore[union-attr]
        except (TypeError, ValueError):
            raise LineupInputError(f"bad landmark {key!r}: {point!r}",
                                   code="invalid-landmarks") from None
        if len(p) != 3 or not np.all(np.isfinite(p)):
            raise LineupInputError(f"landmark {i}: a point is three finite numbers",
                                   code="invalid-landmarks")
        if not 0 <= i < n_vertices:
            raise LineupInputError(
                f"landmark vertex {i} is not a template vertex (0..{n_vertices - 1})",
                code="invalid-landmarks")
        out[i] = (p[0], p[1], p[2])
    return out


def load_landmarks(path: str | Path, n_vertices: int) -> dict[int, tuple[float, float, float]]:
    """Read a landmarks JSON file (see :func:`parse_landmarks`)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise LineupInputError(f"cannot read landmarks {path}: {exc}",
                               code="invalid-landmarks") from None
    return parse_landmarks(data, n_vertices)
