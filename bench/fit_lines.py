"""The line model's limit on the held-out Umetani cars, with and without spectral mixes
in the prior (issue 19, "the worst car matters"; docs/fit.md).

For each held-out car ``a`` the prior is the fit's (the template ``a + 1`` and the other
cars, never ``a``) and the cage is the truth's own (its support points along the cube
diagonals: what the fit reads off the input). Per car, mean (and p95) over the
vertices, in % of the bounding-box diagonal, measured on the truth itself, no fit:

* ``line``: how far the true vertex is from its line (:class:`lineup.fit.cage.VertexLines`,
  the foot of its parameter point on the line, through the cage);
* ``plane``: the same for the plane of the two leading directions;
* ``crossing``: the error of :func:`lineup.fit.cage.along_lines` started at the truth on
  the true surface -- the line step with everything before it perfect;
* ``modes``: the off-line part left after predicting it from the cage modes fitted to
  the true line coordinates (least squares, the ceiling of "the modes refitted to the
  along-line coordinates").

``--mixes K[,K...]`` adds, per cut ``K``, the prior augmented by the 20 ordered-pair mixes
of its 5 members (``lineup.spectral.mixing.mix_from_bases``: content band ``[0, K)`` of
one member, style band ``[K, top)`` of another, each in its own cotangent basis), and
``--gain G`` scales the style band.

Usage::

    python bench/fit_lines.py [--umetani 3,4,5] [--mixes 30,100,300] [--gain 1]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from lineup.fit.cage import (  # noqa: E402
    CageModel,
    VertexLines,
    along_lines,
    cage_jacobian,
    corner_weights,
    invert_cage,
    support_points,
)
from lineup.fit.surface import Surface  # noqa: E402
from lineup.spectral.basis import compute_basis  # noqa: E402
from lineup.spectral.mixing import mix_from_bases  # noqa: E402
from lineup.spectral.weights import MixWeights  # noqa: E402

sys.path.insert(0, str(REPO / "bench"))
from fit import umetani  # noqa: E402


def limits(members: list[np.ndarray], T: np.ndarray, F: np.ndarray) -> dict[str, float]:
    """The four measures of the module docstring for the truth ``T``, in % of its diagonal."""
    cage = CageModel.from_members(members, F)
    assert cage is not None
    C = T[support_points(T)]
    diag = float(np.linalg.norm(np.ptp(T, axis=0)))
    q = invert_cage(C, T)
    dq = q - cage.mean
    cov = np.einsum("k,kni,knj->nij", cage.sigma**2, cage.modes, cage.modes)
    _, v = np.linalg.eigh(cov)  # ascending: the last columns are the leading directions

    def off(P: np.ndarray) -> np.ndarray:  # distance from the truth to the span P at the mean
        foot = cage.mean + np.einsum("nij,nj->ni", P, np.einsum("nij,ni->nj", P, dq))
        return np.linalg.norm(corner_weights(foot) @ C - T, axis=1) / diag

    lines = VertexLines.from_model(cage)
    Z, _ = along_lines(lines, C, T, Surface(T, F))
    cross = np.linalg.norm(Z - T, axis=1) / diag
    d1 = v[:, :, -1]
    s = np.einsum("ni,ni->n", dq, d1)
    G = np.einsum("kni,ni->nk", cage.modes, d1)  # the modes' line coordinates
    b = np.linalg.lstsq(G, s, rcond=None)[0]
    Mb = np.tensordot(b, cage.modes, axes=1)
    left = (dq - s[:, None] * d1) - (Mb - np.einsum("ni,ni->n", Mb, d1)[:, None] * d1)
    modes = np.linalg.norm(np.einsum("nij,nj->ni", cage_jacobian(C, q), left), axis=1) / diag
    out = {"k": float(cage.k)}
    for name, e in (("line", off(v[:, :, -1:])), ("plane", off(v[:, :, -2:])),
                    ("crossing", cross), ("modes", modes)):
        out[name] = 100 * float(e.mean())
        out[name + "_p95"] = 100 * float(np.percentile(e, 95))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--umetani", default=None, help="held-out cars (default all)")
    ap.add_argument("--mixes", default="", help="cuts K of the augmenting mixes")
    ap.add_argument("--gain", type=float, default=1.0, help="the mixes' style gain")
    args = ap.parse_args()
    ms = umetani()
    F = ms[0].faces
    cuts = [int(k) for k in args.mixes.split(",") if k]
    bases = [compute_basis(m, max(cuts) + 1) for m in ms] if cuts else []
    picks = [int(x) for x in args.umetani.split(",")] if args.umetani else range(len(ms))
    print("| car | prior | modes k | off line | off plane | crossing mean / p95 | "
          "off line left by the modes |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for a in picks:
        b = (a + 1) % len(ms)
        idx = [b] + [i for i in range(len(ms)) if i not in (a, b)]
        priors = {"the 5 members": [ms[i].vertices for i in idx]}
        for K in cuts:
            w = MixWeights(content_band=(0, K), style_band=(K, None), style_gain=args.gain)
            mixes = [mix_from_bases(bases[i], ms[i].vertices, bases[j], ms[j].vertices, w)
                     for i in idx for j in idx if i != j]
            priors[f"+ 20 mixes, K = {K}"] = priors["the 5 members"] + mixes
        for label, members in priors.items():
            r = limits(members, ms[a].vertices, F)
            print(f"| {a} | {label} | {r['k']:.0f} | {r['line']:.3f} | {r['plane']:.3f} | "
                  f"{r['crossing']:.3f} / {r['crossing_p95']:.2f} | {r['modes']:.3f} |",
                  flush=True)


if __name__ == "__main__":
    main()
