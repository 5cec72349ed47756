"""The line-up GLB's normals pass with and without the kept workspace (issue 22).

A worker computes a line-up, then its GLB's normals (:func:`lineup.normals.prime_normals`
via :func:`lineup.gltf.plan_lineup_glb`). The pass's two ``n x 3k`` float32 arrays
(the stacked positions, the sums) are large enough that numpy asks for transparent huge
pages for them, and after a line-up the kernel must compact memory to give fresh ones.
:data:`lineup.normals.WORKSPACE` keeps them between passes.

This runs the issue's case -- the built-in family midpoint-subdivided ``--level`` times
(4: 1.56M vertices, 3.1M faces), prepared once, then line-ups of new styles in turn --
and times the normals pass of the five members right after each line-up, each style's
line-up twice over in the same process, the order alternating from style to style:
**fresh** (the workspace released first: the pass allocates its arrays, the behaviour
before) and **kept**. Each cell is the median
over the styles; the ratio is kept / fresh. Both give the same bits (checked).

    python bench/normals.py [--level 4] [--styles rally,gt,luxury,offroad]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lineup import cars  # noqa: E402
from lineup.normals import WORKSPACE, shared_vertex_normals  # noqa: E402
from lineup.spectral import multilevel  # noqa: E402
from lineup.spectral.cache import BasisCache  # noqa: E402
from lineup.spectral.lineup import prepare_prototypes, style_lineup  # noqa: E402
from lineup.store import LocalStore  # noqa: E402


def _fine(mesh: object, name: str, level: int) -> object:
    for _ in range(level):
        mesh = multilevel.subdivide(mesh, name=name)  # type: ignore[arg-type]
    return mesh


def _pass(sets: list[np.ndarray], faces: np.ndarray, fresh: bool) -> tuple[float, list]:
    if fresh:
        WORKSPACE.release()
    t0 = time.perf_counter()
    out = shared_vertex_normals(sets, faces)
    return time.perf_counter() - t0, out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--level", type=int, default=4)
    ap.add_argument("--styles", default="rally,gt,luxury,offroad")
    args = ap.parse_args(argv)
    family = {n: _fine(m, n, args.level) for n, m in cars.prototype_family().items()}
    with tempfile.TemporaryDirectory() as tmp:
        cache = BasisCache(LocalStore(tmp))
        prepare_prototypes(family, cache=cache)  # type: ignore[arg-type]
        times: dict[str, list[float]] = {"fresh": [], "kept": []}
        for i, name in enumerate(args.styles.split(",")):
            style = _fine(cars.car(name), name, args.level)
            outs = {}
            # each pass right after a line-up of its own (as in a worker's job), the
            # order alternating from style to style
            for how in ("fresh", "kept") if i % 2 == 0 else ("kept", "fresh"):
                members = style_lineup(style, family, cache=cache)  # type: ignore[arg-type]
                dt, outs[how] = _pass([m.mesh.vertices for m in members],
                                      members[0].mesh.faces, how == "fresh")
                times[how].append(dt)
                del members
            if not all(np.array_equal(a, b) for a, b in zip(outs["fresh"], outs["kept"],
                                                            strict=True)):
                raise SystemExit("kept and fresh passes differ")
    n = next(iter(family.values())).n_vertices  # type: ignore[attr-defined]
    fresh, kept = statistics.median(times["fresh"]), statistics.median(times["kept"])
    print(f"\n**normals of 5 members after a line-up**, {n} vertices, "
          f"load {os.getloadavg()[0]:.1f} (2 cores)\n")
    print("| pass | median | runs | ratio |")
    print("|---|---:|---|---:|")
    print(f"| fresh arrays (before) | {fresh:.3f} s | "
          f"{', '.join(f'{t:.2f}' for t in times['fresh'])} | 1.00 |")
    print(f"| kept workspace | {kept:.3f} s | "
          f"{', '.join(f'{t:.2f}' for t in times['kept'])} | {kept / fresh:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
