"""The no-flip guard and the landmark parser."""

from __future__ import annotations

import numpy as np
import pytest

from lineup.errors import LineupInputError
from lineup.fit.landmarks import detect, ground_pitch, parse_landmarks
from lineup.fit.project import bad_faces, untangle
from lineup.fit.surface import face_normals


def _grid(n: int = 6) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float), indexing="ij")
    V = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    F = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1, i * n + j + 1
            F += [(a, b, c), (a, c, d)]
    return V, np.array(F)


def test_untangle_removes_a_fold_and_keeps_the_rest() -> None:
    R, F = _grid()
    P = R + np.array([0.0, 0.0, 0.3])  # a valid projection: lifted plane
    P[14] = R[14] + [2.5, 0.0, 0.3]  # vertex 14 pushed across its neighbours: a fold
    assert bad_faces(P, R, F).any()
    X = untangle(P, R, F)
    assert not bad_faces(X, R, F).any()
    n, a = face_normals(X, F)
    assert (n[:, 2] > 0).all() and (a > 0).all()
    # vertices of faces that never touched the fold keep the projection exactly
    far = np.setdiff1d(np.arange(len(R)), np.unique(F[np.any(np.isin(F, [14]), axis=1)]))
    far = far[np.linalg.norm(R[far] - R[14], axis=1) > 2.5]
    np.testing.assert_array_equal(X[far], P[far])


def test_untangle_of_a_valid_projection_is_the_projection() -> None:
    R, F = _grid()
    P = R * [1.1, 0.9, 1.0] + [0.0, 0.0, 0.2]
    np.testing.assert_array_equal(untangle(P, R, F), P)


def test_parse_landmarks_forms_and_errors() -> None:
    assert parse_landmarks({"3": [1, 2, 3]}, 10) == {3: (1.0, 2.0, 3.0)}
    assert parse_landmarks({"landmarks": [{"vertex": 4, "point": [0, 0, 1]}]}, 10) == {
        4: (0.0, 0.0, 1.0)}
    for bad in ({"12": [0, 0, 0]}, {"1": [0, 0]}, {"1": [0, 0, float("nan")]}, [{"v": 1}], 7):
        with pytest.raises(LineupInputError) as exc:
            parse_landmarks(bad, 10)
        assert exc.value.code == "invalid-landmarks"


def test_detect_landmarks_on_a_box_with_feet() -> None:
    # a box 4 x 1 x 2 (z length) with four lower "tyre" points at known places
    rng = np.random.default_rng(0)
    P = rng.uniform([-0.5, 0.2, -2.0], [0.5, 1.2, 2.0], size=(4000, 3))
    feet = np.array([[-0.4, 0.0, 1.3], [0.4, 0.0, 1.3], [-0.4, 0.0, -1.2], [0.4, 0.0, -1.2]])
    P = np.concatenate([P, np.repeat(feet, 30, axis=0)])
    lm = detect(P)
    np.testing.assert_allclose(lm["wheel_fl"], feet[0], atol=1e-12)
    np.testing.assert_allclose(lm["wheel_rr"], feet[3], atol=1e-12)
    assert lm["front"][2] == P[:, 2].max() or lm["front"][2] > 1.9
    assert lm["roof"][1] > 1.15


def test_ground_pitch_is_the_slope_of_the_line_through_the_feet() -> None:
    # the box with feet of the test above, the front feet raised by dy: the patches are
    # the feet themselves, so the pitch is atan(dy / wheelbase) exactly
    rng = np.random.default_rng(0)
    P = rng.uniform([-0.5, 0.2, -2.0], [0.5, 1.2, 2.0], size=(4000, 3))
    dy = 0.1
    feet = np.array([[-0.4, dy, 1.3], [0.4, dy, 1.3], [-0.4, 0.0, -1.2], [0.4, 0.0, -1.2]])
    P = np.concatenate([P, np.repeat(feet, 30, axis=0)])
    assert ground_pitch(P) == pytest.approx(np.degrees(np.arctan2(dy, 2.5)), abs=1e-9)
    # points on the centre plane only: no outer points, no patches, no ground
    line = np.c_[np.zeros(200), rng.uniform(0, 1, 200), rng.uniform(-2, 2, 200)]
    line[0, 0], line[1, 0] = -0.5, 0.5  # the width, so that the centre is not all
    assert ground_pitch(line) is None
