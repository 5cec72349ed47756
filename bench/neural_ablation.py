"""Ablation of the neural stylization: contents x styles x style layers x regularizer.

The paper's Figures 3, 6 and 7 as measured tables and pictures: Spot, the bunny
(libigl-tutorial-data/bunny.off) and one built-in car (lineup.cars), styles cube and
icosahedron, style layers L1-L4, each with the paper's shape regularizer
(lambda_r = 30000) and without it (lambda_r = 0). For every run it records the
quality measures of :mod:`lineup.neural.metrics`; it prints a markdown table (also
written to ``--table``) and renders a PNG grid (content, style, results) to ``--png``.

    python bench/neural_ablation.py --iterations 300          # the paper's count
    python bench/neural_ablation.py --iterations 100 --quick  # when time is short
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from lineup.meshio import Mesh, load_mesh  # noqa: E402
from lineup.neural.preprocess import prepare  # noqa: E402
from lineup.neural.styles import builtin_style  # noqa: E402
from lineup.neural.stylize import GramCache, StylizeParams, stylize  # noqa: E402

DATA = REPO.parent / "shared/data"
LAYERS = ("L1", "L2", "L3", "L4")
STYLES = ("cube", "icosahedron")


def contents() -> dict[str, Mesh]:
    out: dict[str, Mesh] = {}
    for name, rel in (("spot", "common-3d-test-models/spot.obj"),
                      ("bunny", "libigl-tutorial-data/bunny.off")):
        if (DATA / rel).is_file():
            out[name] = load_mesh(DATA / rel, name=name)
    try:
        from lineup import cars

        out["sedan"] = cars.prototype_family()["sedan"]
    except Exception as exc:  # noqa: BLE001 - the car module is optional here
        print(f"note: no built-in car ({type(exc).__name__}: {exc})")
    return out


def _png_rows(rows: list[list], path: Path) -> None:
    """Render each row with lineup.render and stack the row images into one PNG."""
    import matplotlib.image as mpimg

    from lineup.render import RenderItem, render_items

    images = []
    for row in rows:
        items = [RenderItem(mesh=m, title=t) for m, t in row]
        # a side-ish view: lineup.render frames panels car-like (height 0.62 x width)
        png = render_items(items, views=((65.0, 12.0),), panel_inches=1.45, dpi=72)
        images.append(mpimg.imread(io.BytesIO(png)))
    width = max(im.shape[1] for im in images)
    padded = [np.pad(im, ((0, 0), (0, width - im.shape[1]), (0, 0)), constant_values=1.0)
              for im in images]
    path.parent.mkdir(parents=True, exist_ok=True)
    mpimg.imsave(path, np.vstack(padded)[:, :, :3])


def run_sweep(content: Mesh, args: argparse.Namespace, cache: GramCache) -> list[dict]:
    """lambda_s under both Gram conventions, with and without the regularizer."""
    out = []
    for gram_norm, sw, reg in (("none", 0.01, True), ("none", 0.01, False),
                               ("faces", 0.01, True), ("faces", 1.0, True),
                               ("faces", 1.0, False), ("faces", 10.0, True)):
        p = StylizeParams(iterations=args.iterations, target_faces=args.faces, device="cpu",
                          gram_norm=gram_norm, style_weight=sw,
                          reg_weight=30000.0 if reg else 0.0)
        m = stylize(content, "cube", p, cache=cache).metrics
        out.append({"gram_norm": gram_norm, "style_weight": sw, "regularizer": reg,
                    **{k: m[k] for k in ("style_loss_reduction", "chamfer", "hausdorff",
                                         "cubeness", "flipped_faces",
                                         "min_triangle_quality")}})
        print(f"sweep {gram_norm} {sw} reg={reg} cube {m['cubeness']:.3f} "
              f"flips {m['flipped_faces']}", flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=300)
    ap.add_argument("--faces", type=int, default=2000)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--quick", action="store_true",
                    help="without-regularizer runs only for L3 (the paper's Fig. 6)")
    ap.add_argument("--table", type=Path, default=REPO / "bench/out/neural_ablation.md")
    ap.add_argument("--json", type=Path, default=REPO / "bench/out/neural_ablation.json")
    ap.add_argument("--png", type=Path, default=REPO / "docs/img/neural_ablation.png")
    ap.add_argument("--no-sweep", action="store_true",
                    help="skip the style-weight / Gram-normalisation sweep on Spot")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    cache = GramCache()
    meshes = contents()
    results = []
    grid_rows = []
    t_all = time.perf_counter()
    for cname, content in meshes.items():
        base = prepare(content, args.faces)
        for style in STYLES:
            # renders share one scale per row: show everything in the unit-sphere frame
            row = [(Mesh(base.vertices, base.faces, cname), cname),
                   (builtin_style(style), style)]
            for layer in LAYERS:
                for reg in (True, False):
                    if not reg and args.quick and layer != "L3":
                        continue
                    p = StylizeParams(iterations=args.iterations, layer=layer,
                                      target_faces=args.faces, device="cpu",
                                      reg_weight=30000.0 if reg else 0.0)
                    res = stylize(content, style, p, cache=cache)
                    m = res.metrics
                    results.append({"content": cname, "style": style, "layer": layer,
                                    "regularizer": reg, **{k: m[k] for k in (
                                        "style_loss_reduction", "chamfer", "hausdorff",
                                        "cubeness", "cubeness_content", "normal_l1",
                                        "flipped_faces", "min_triangle_quality",
                                        "mean_triangle_quality", "seconds")}})
                    print(f"{cname:6s} {style:11s} {layer} reg={reg!s:5s} "
                          f"style-red {m['style_loss_reduction']:.3f} "
                          f"chamfer {m['chamfer']:.4f} cube {m['cubeness']:.3f} "
                          f"flips {m['flipped_faces']} {m['seconds']:.1f}s", flush=True)
                    if reg or layer == "L3":
                        unit = Mesh(base.norm.apply(res.mesh.vertices), res.mesh.faces)
                        row.append((unit, f"{layer}{'' if reg else ' no reg'}"))
            grid_rows.append(row)
    sweep = [] if args.no_sweep or "spot" not in meshes else run_sweep(
        meshes["spot"], args, cache)
    total = time.perf_counter() - t_all
    lines = [
        f"{args.iterations} iterations, {args.faces} faces, "
        f"{len(results)} runs in {total:.0f} s on {torch.get_num_threads()} CPU threads.",
        "",
        "| content | style | layer | reg | style loss reduction | Chamfer | Hausdorff "
        "| cubeness (content) | flipped faces | min tri quality | s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        lines.append(
            f"| {r['content']} | {r['style']} | {r['layer']} | "
            f"{'yes' if r['regularizer'] else 'no'} | {r['style_loss_reduction']:.3f} | "
            f"{r['chamfer']:.4f} | {r['hausdorff']:.4f} | "
            f"{r['cubeness']:.3f} ({r['cubeness_content']:.3f}) | {r['flipped_faces']} | "
            f"{r['min_triangle_quality']:.3f} | {r['seconds']:.1f} |")
    if sweep:
        lines += ["", "Style weight and Gram normalisation (Spot, cube, L3):", "",
                  "| Gram | λs | reg | style loss reduction | Chamfer | Hausdorff | cubeness "
                  "| flipped faces | min tri quality |", "|---|---|---|---|---|---|---|---|---|"]
        for r in sweep:
            lines.append(
                f"| {r['gram_norm']} | {r['style_weight']:g} | "
                f"{'yes' if r['regularizer'] else 'no'} | {r['style_loss_reduction']:.3f} | "
                f"{r['chamfer']:.4f} | {r['hausdorff']:.4f} | {r['cubeness']:.3f} | "
                f"{r['flipped_faces']} | {r['min_triangle_quality']:.3f} |")
    table = "\n".join(lines)
    print(table)
    args.table.parent.mkdir(parents=True, exist_ok=True)
    args.table.write_text(table + "\n")
    args.json.write_text(json.dumps({"runs": results, "sweep": sweep}, indent=1))
    _png_rows(grid_rows, args.png)
    print(f"wrote {args.table}, {args.json}, {args.png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
