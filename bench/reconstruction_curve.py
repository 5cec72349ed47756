"""Reconstruction error against the number of modes k (the paper's Fig. 3 as a curve).

For the bunny (libigl ``bunny.off``, n = 3485) and an Umetani car (n = 6146): one full
dense basis each (cotangent + Voronoi, and the combinatorial ``1 - D^-1 A`` for
comparison with the paper's Fig. 2), then for every k

* area-weighted RMS error ``||V - E_k C_k||_M / sqrt(area)``, from Parseval in the
  M-inner product: ``||V - E_k C_k||_M^2 = sum_{i >= k} |c_i|^2`` (no reconstruction
  needed);
* the largest vertex error ``max_i |v_i - (E_k C_k)_i|`` at ~40 values of k,

both in units of the bounding-box diagonal. Writes ``docs/spectral-reconstruction.png``
and ``docs/spectral-reconstruction.json``.

Usage::

    python bench/reconstruction_curve.py [--out docs/spectral-reconstruction.png]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from lineup.meshio import load_mesh  # noqa: E402
from lineup.spectral import compute_basis, project  # noqa: E402

SHARED = Path(os.environ.get("LINEUP_SHARED_DIR", REPO.parent / "shared")) / "data"
MESHES = {
    "bunny (n=3485)": SHARED / "libigl-tutorial-data" / "bunny.off",
    "Umetani car (n=6146)": SHARED
    / "umetani_cars_xuyanwen2012"
    / "1abeca7159db7ed9f200a72c9245aee7.obj",
}


def curves(path: Path, laplacian: str) -> dict[str, list[float]]:
    mesh = load_mesh(path)
    t = time.perf_counter()
    b = compute_basis(mesh, None, laplacian=laplacian)
    dt = time.perf_counter() - t
    V = mesh.vertices
    C = project(b, V)
    E = b.eigenvectors
    diag = mesh.diagonal
    # a *geometric* error measure for both operators: the area of the cotangent mass
    from lineup.spectral.laplacian import mass_matrix

    area_mass = mass_matrix(V, mesh.faces)
    energy = (C**2).sum(axis=1)
    tail = np.cumsum(energy[::-1])[::-1]  # tail[k] = sum_{i >= k} |c_i|^2
    ks = np.arange(1, b.k + 1)
    rms = np.sqrt(np.r_[tail[1:], 0.0] / b.mass.sum()) / diag  # after k modes
    sel = np.unique(np.geomspace(1, b.k, 40).astype(int))
    maxerr, rms_geo = [], []
    R = np.zeros_like(V)
    done = 0
    for k in sel:
        R += E[:, done:k] @ C[done:k]
        done = k
        err = V - R
        maxerr.append(float(np.linalg.norm(err, axis=1).max() / diag))
        rms_geo.append(float(np.sqrt((area_mass[:, None] * err**2).sum() / area_mass.sum()) / diag))
    print(f"{path.name:40s} {laplacian:14s} n={mesh.n_vertices} full basis {dt:.1f} s; "
          f"rms(k=100)={rms[99]:.2e}")  # fmt: skip
    return {
        "k": ks.tolist(),
        "rms_m": rms.tolist(),
        "k_sel": sel.tolist(),
        "max": maxerr,
        "rms_area": rms_geo,
        "seconds": dt,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(REPO / "docs" / "spectral-reconstruction.png"))
    ap.add_argument("--no-combinatorial", action="store_true")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    laps = ["cotangent"] + ([] if args.no_combinatorial else ["combinatorial"])
    data: dict[str, dict[str, dict]] = {}
    for label, path in MESHES.items():
        if not path.is_file():
            print(f"missing {path}, skipped", file=sys.stderr)
            continue
        data[label] = {lap: curves(path, lap) for lap in laps}
    fig, axes = plt.subplots(1, len(data), figsize=(6.2 * len(data), 4.6), squeeze=False)
    for ax, (label, per) in zip(axes[0], data.items(), strict=True):
        for lap, style in zip(laps, ("-", "--"), strict=False):
            d = per[lap]
            ax.loglog(d["k_sel"], d["max"], style, color="C3", label=f"max vertex error ({lap})")
            ax.loglog(d["k_sel"], d["rms_area"], style, color="C0", label=f"area RMS error ({lap})")
        for k, txt in ((4, "4"), (25, "25"), (100, "100"), (3000, "3000")):
            if k <= per["cotangent"]["k"][-1]:
                ax.axvline(k, color="0.8", lw=0.8, zorder=0)
                ax.text(k, 1.2e-1, txt, color="0.5", fontsize=8, ha="center")
        ax.set_title(f"{label}: reconstruction from the first k modes")
        ax.set_xlabel("k (number of eigenvectors, Eq. 11)")
        ax.set_ylabel("error / bounding-box diagonal")
        ax.set_ylim(1e-6, 0.3)
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    summary = {
        label: {
            lap: {
                "seconds": d["seconds"],
                "k": d["k_sel"],
                "max": d["max"],
                "rms_area": d["rms_area"],
            }
            for lap, d in per.items()
        }
        for label, per in data.items()
    }
    out.with_suffix(".json").write_text(json.dumps(summary, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
