"""Many scalar roots at once: regula falsi with the Illinois modification.

The line step (:func:`.cage.along_lines`) brackets, for every vertex, a sign change of
the signed distance along a curve of the cage and then refines it. The batched solver
evaluates the function only on the brackets still open (one signed-distance query per
open bracket), so the cost is one AABB query per vertex and step. (The subdivision
replay, :mod:`.replay`, finds its crossings exactly by ray tests instead.)
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["illinois"]


def illinois(
    f: Callable[[np.ndarray, np.ndarray], np.ndarray],
    s: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    flo: np.ndarray,
    fhi: np.ndarray,
    active: np.ndarray,
    steps: int,
) -> np.ndarray:
    """Refine the roots of ``f`` bracketed by ``[lo, hi]`` (``f`` of opposite signs
    ``flo``, ``fhi`` at the ends) where ``active``; returns the estimates.

    Args:
        f: ``f(idx, s)``, the function of brackets ``idx`` at the points ``s``.
        s: the starting estimates ``(n,)`` (returned unchanged where not ``active``).
        lo, hi, flo, fhi: the brackets and the function at their ends ``(n,)``;
            updated in place.
        active: ``(n,)`` which brackets to refine.
        steps: the number of regula falsi steps.

    Returns:
        ``s`` after ``steps`` steps of regula falsi, ``s_m = (lo fhi - hi flo) /
        (fhi - flo)``, with the Illinois modification (Dowell & Jarratt 1971): an end
        kept twice in a row has its function value halved, so the bracket shrinks from
        both sides -- superlinear where plain regula falsi stalls at one end. Exact on
        a function linear in ``s``. An end where ``f`` is exactly 0 is the root.
    """
    s = np.array(s, dtype=np.float64)
    last = np.zeros(len(s), dtype=np.int8)  # which end the previous step replaced: -1 lo, 1 hi
    for _ in range(steps):
        idx = np.flatnonzero(active & (flo != 0) & (fhi != 0))
        if len(idx) == 0:
            break
        sl, sh, fl, fh = lo[idx], hi[idx], flo[idx], fhi[idx]
        sm = (sl * fh - sh * fl) / (fh - fl)
        fm = f(idx, sm)
        right = np.sign(fm) == np.sign(fl)  # the root is in [sm, sh]: sm replaces lo
        lo[idx], flo[idx] = np.where(right, sm, sl), np.where(
            ~right & (last[idx] == 1), 0.5 * fl, np.where(right, fm, fl)
        )
        hi[idx], fhi[idx] = np.where(right, sh, sm), np.where(
            right & (last[idx] == -1), 0.5 * fh, np.where(right, fh, fm)
        )
        last[idx] = np.where(right, -1, 1)
        s[idx] = sm
    # a sample or a regula falsi step exactly on the surface is the crossing
    return np.where(active & (flo == 0), lo, np.where(active & (fhi == 0), hi, s))
