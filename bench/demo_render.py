"""Render the demo line-up and the built-in car family to PNG (issue 2: "a PNG render of
the demo line-up, so a reader can look instead of read").

Writes, under ``docs/img/`` (or ``--out``):

* ``builtin-cars.png``        -- the five smooth prototypes and the style cars;
* ``demo-lineup.png``         -- a style car (default ``gt``) on the five prototypes;
* ``demo-lineup-displacement.png`` -- the same, coloured by the displacement from each
  prototype (where the style landed);
and the line-up itself to ``bench/out/demo-lineup.glb`` (``--glb``; not committed),

and prints a small timing table: family generation (cold, in-process cache cleared),
the line-up by the fast route and -- with ``--exact`` -- by the exact route (one dense
k = 3000 solve of the style car) with the deviation between the two in units of the
bounding-box diagonal. The machine is shared: read ratios, not absolute seconds.

Usage::

    python bench/demo_render.py [--style gt] [--exact] [--out docs/img]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from lineup import cars  # noqa: E402
from lineup.gltf import lineup_to_glb  # noqa: E402
from lineup.render import STYLE_PAINT, VIEW_3Q, VIEW_SIDE, RenderItem, render_items  # noqa: E402
from lineup.spectral import BasisCache, MixWeights, style_lineup  # noqa: E402
from lineup.store import LocalStore  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--style", default="gt", choices=cars.STYLE_NAMES)
    ap.add_argument("--exact", action="store_true", help="also run the exact route")
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "img")
    ap.add_argument("--glb", type=Path, default=REPO / "bench" / "out" / "demo-lineup.glb")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows: list[tuple[str, float, str]] = []

    cars._car_vertices.cache_clear()
    t0 = time.perf_counter()
    family = cars.builtin_cars()
    rows.append(("generate 9 built-in cars (cold)", time.perf_counter() - t0,
                 f"{cars.N_VERTICES} vertices each"))
    t0 = time.perf_counter()
    cars.builtin_cars()
    rows.append(("  again (in-process cache)", time.perf_counter() - t0, ""))

    names = list(cars.PROTOTYPE_NAMES) + list(cars.STYLE_NAMES)
    t0 = time.perf_counter()
    render_items(
        [RenderItem(family[n], n, paint=STYLE_PAINT if n in cars.STYLE_NAMES else None)
         for n in names],
        args.out / "builtin-cars.png",
        title="the built-in family: prototypes (red), style cars (blue)",
    )
    rows.append(("render builtin-cars.png", time.perf_counter() - t0, "9 cars x 2 views"))

    style = family[args.style]
    protos = cars.prototype_family()
    weights = MixWeights()  # the paper's bands: content [0, 100), style [100, 3000)
    with tempfile.TemporaryDirectory() as tmp:
        cache = BasisCache(LocalStore(tmp))
        t0 = time.perf_counter()
        for p in protos.values():  # the prototypes' bases are precomputed in the paper
            cache.get_or_compute(p, 100)
        rows.append(("prototype bases k=100 (once, cached)", time.perf_counter() - t0, ""))
        t0 = time.perf_counter()
        fast = style_lineup(style, protos, weights, route="fast", cache=cache)
        t_fast = time.perf_counter() - t0
        rows.append(("line-up, fast route (eigsh + Chebyshev)", t_fast, "unseen style"))
        if args.exact:
            t0 = time.perf_counter()
            exact = style_lineup(style, protos, weights, route="exact", cache=cache)
            t_exact = time.perf_counter() - t0
            dev = max(
                float(np.linalg.norm(a.mesh.vertices - b.mesh.vertices, axis=1).max())
                / b.mesh.diagonal
                for a, b in zip(fast, exact, strict=True)
            )
            rows.append(("line-up, exact route (dense k=3000)", t_exact,
                         f"fast/exact = {t_fast / t_exact:.3f}; max dev {dev:.2e} diag"))
    members = fast
    args.glb.parent.mkdir(parents=True, exist_ok=True)
    args.glb.write_bytes(
        lineup_to_glb(members, extras={"style": args.style, "solver": "fast"})
    )
    items = [RenderItem(style, f"style: {style.name}", paint=STYLE_PAINT)] + [
        RenderItem(m.mesh, m.name, m.source_mesh) for m in members
    ]
    t0 = time.perf_counter()
    render_items(items, args.out / "demo-lineup.png", views=(VIEW_3Q, VIEW_SIDE),
                 title=f"style '{style.name}' on the five prototypes (spectral, bands 0:100 / "
                 "100:3000)")
    render_items(items[1:], args.out / "demo-lineup-displacement.png",
                 views=(VIEW_3Q, VIEW_SIDE), displacement_colors=True,
                 title=f"where the style of '{style.name}' landed")
    rows.append(("render the two line-up PNGs", time.perf_counter() - t0, ""))

    width = max(len(r[0]) for r in rows)
    print(f"{'step':<{width}}  {'seconds':>8}  note")
    for name, sec, note in rows:
        print(f"{name:<{width}}  {sec:8.3f}  {note}")
    print(f"wrote demo-lineup.png, demo-lineup-displacement.png and builtin-cars.png to "
          f"{args.out}; {args.glb}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
