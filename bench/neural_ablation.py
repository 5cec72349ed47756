"""Ablation of the neural stylization, and the issue-11 target table with cubic stylization.

Default run (``--targets``, the table of docs/neural.md "Targets"): Spot, the bunny,
the cow, a built-in car and the 69k-face Stanford bunny (the "50k-face mesh"), each
with the cube style by the default preset (``balanced``), the paper's preset and cubic
stylization (Liu & Jacobson 2019, ``lineup.cubic``, the geometric reference column).
Every result is on the content's own vertices and faces; cubeness is the area-weighted
mean ``|n|_1`` of the unit face normals (1 for an axis-aligned cube, 1.5 for a sphere).
``--sweep`` adds the preset sweep on Spot (how ``balanced`` was chosen),
``--working-sweep`` how far single loss overrides move the working mesh itself;
``--layers``
runs the older layer / regularizer ablation below.

Layer ablation (``--layers``): contents x styles x style layers x regularizer.

The paper's Figures 3, 6 and 7 as measured tables and pictures: Spot, the bunny
(libigl-tutorial-data/bunny.off) and one built-in car (lineup.cars), styles cube and
icosahedron, style layers L1-L4, each with the paper's shape regularizer
(lambda_r = 30000) and without it (lambda_r = 0). For every run it records the
quality measures of :mod:`lineup.neural.metrics`; it prints a markdown table (also
written to ``--table``) and renders a PNG grid (content, style, results) to ``--png``.

    python bench/neural_ablation.py --iterations 300 --sweep          # targets + sweep
    python bench/neural_ablation.py --layers --iterations 100 --quick  # layer ablation
"""

from __future__ import annotations

import argparse
import io
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from lineup.cubic import CubicParams, cubic_stylize  # noqa: E402
from lineup.mesh import Mesh  # noqa: E402
from lineup.meshio import load_mesh  # noqa: E402
from lineup.neural.meshnet import load_pretrained  # noqa: E402
from lineup.neural.preprocess import normalization, prepare  # noqa: E402
from lineup.neural.styles import builtin_style  # noqa: E402
from lineup.neural.stylize import GramCache, StylizeParams, stylize  # noqa: E402

#: ../shared next to the repo, or LINEUP_SHARED_DIR (a worktree elsewhere)
DATA = Path(os.environ.get("LINEUP_SHARED_DIR", REPO.parent / "shared")) / "data"
LAYERS = ("L1", "L2", "L3", "L4")
STYLES = ("cube", "icosahedron")


#: the target table's meshes: name -> path under ../shared/data, or a built-in car name
TARGET_MESHES: dict[str, str] = {
    "spot": "common-3d-test-models/spot.obj",
    "bunny": "libigl-tutorial-data/bunny.off",
    "cow": "common-3d-test-models/cow.obj",
    "sedan": "sedan",
    "stanford-bunny": "common-3d-test-models/stanford-bunny.obj",
}


def target_spec(name: str) -> str | None:
    """What ``lineup stylize`` takes for a target mesh: a path, a car name, or None."""
    rel = TARGET_MESHES[name]
    if "/" not in rel:
        return rel
    path = DATA / rel
    return str(path) if path.is_file() else None


def target_mesh(name: str) -> Mesh | None:
    spec = target_spec(name)
    if spec is None:
        return None
    if "/" not in spec:
        from lineup import cars

        return cars.car(spec)
    return load_mesh(spec, name=name)


TARGET_COLUMNS = ("output_vertices", "output_faces", "normal_l1", "normal_l1_content",
                  "chamfer", "hausdorff", "flipped_faces", "min_triangle_quality", "seconds")


def run_targets(args: argparse.Namespace) -> list[dict]:
    """Every target mesh x (neural balanced, neural paper, cubic): measured rows.

    With ``--targets-png`` also a picture: one row per mesh (content, then each result),
    all in the content's unit-sphere frame.
    """
    rows = []
    cache = GramCache()
    grid: list[list] = []
    names = args.only.split(",") if args.only else list(TARGET_MESHES)
    nets = weight_sets(args)
    presets = args.presets.split(",")
    for name in names:
        mesh = target_mesh(name)
        if mesh is None:
            print(f"note: {name} not found under {DATA}")
            continue
        runs = [("neural", f"{preset}{tag}") for tag in nets for preset in presets]
        runs.append(("cubic", "λ 0.2"))
        norm = normalization(mesh.vertices)
        row_items = [(Mesh(norm.apply(mesh.vertices), mesh.faces, name), name)]
        for method, label in runs:
            if method == "cubic":
                res = cubic_stylize(mesh, CubicParams())
                m, out = res.metrics, res.mesh
            else:
                preset, _, tag = label.partition(" ")
                p = StylizeParams(preset=preset, iterations=args.iterations,
                                  target_faces=args.faces, device="cpu")
                r = stylize(mesh, "cube", p, cache=cache, model=nets[f" {tag}" if tag else ""])
                m, out = r.metrics, r.mesh
            row = {"mesh": name, "vertices": mesh.n_vertices, "faces": mesh.n_faces,
                   "method": method, "setting": label, **{k: m[k] for k in TARGET_COLUMNS}}
            row["same_connectivity"] = bool(out.n_vertices == mesh.n_vertices
                                            and np.array_equal(out.faces, mesh.faces))
            rows.append(row)
            short = "cubic" if method == "cubic" else label
            row_items.append((Mesh(norm.apply(out.vertices), out.faces),
                              f"{short} {m['normal_l1']:.3f}"))
            print(f"{name:15s} {method:6s} {label:8s} |n|1 {m['normal_l1']:.3f} "
                  f"({m['normal_l1_content']:.3f}) chamfer {m['chamfer']:.4f} "
                  f"flips {m['flipped_faces']} {m['seconds']:.1f}s", flush=True)
        if mesh.n_faces <= 20000:  # matplotlib draws the 69k-face bunny too slowly
            grid.append(row_items)
    if args.targets_png and grid:
        _png_rows(grid, args.targets_png, panel_inches=2.4, dpi=80)
        print(f"wrote {args.targets_png}")
    return rows


def weight_sets(args: argparse.Namespace) -> dict:
    """``{label suffix: model}``: the shipped weights (``""``, model None = default) or
    each ``--weights DIR`` (suffix `` <dir name>``), to compare weights in one run."""
    if not args.weights:
        return {"": None}
    return {f" {Path(d).name}": load_pretrained("cpu", weights_dir=Path(d))
            for d in args.weights}


def run_balanced_sweep(args: argparse.Namespace) -> str:
    """Spot, cube: the balanced preset with its style layer / lambda_s varied, per weights."""
    spot = target_mesh("spot")
    if spot is None:
        return ""
    lines = ["| weights | layer | λs | cubeness | Chamfer | Hausdorff | flipped faces |",
             "|---|---|---|---|---|---|---|"]
    cache = GramCache()
    for tag, net in weight_sets(args).items():
        for layer in ("L2", "L3"):
            for sw in (10.0, 30.0, 100.0):
                p = StylizeParams(layer=layer, style_weight=sw, iterations=args.iterations,
                                  target_faces=args.faces, device="cpu")
                m = stylize(spot, "cube", p, cache=cache, model=net).metrics
                lines.append(f"| {tag.strip() or 'shipped'} | {layer} | {sw:g} | "
                             f"{m['normal_l1']:.3f} | {m['chamfer']:.4f} | "
                             f"{m['hausdorff']:.4f} | {m['flipped_faces']} |")
                print(lines[-1], flush=True)
    return "\n".join(lines)


def target_table(rows: list[dict], args: argparse.Namespace) -> str:
    lines = [
        f"Cube style, {args.iterations} iterations (neural), {args.faces}-face working mesh, "
        f"{torch.get_num_threads()} CPU threads. Cubeness = area-weighted mean |n|_1 "
        "(cube 1.000; target <= 1.25 for Spot); Chamfer / Hausdorff / the content's "
        "bbox diagonal.",
        "",
        "| mesh | vertices / faces | method | setting | output on the mesh's own vertices "
        "and faces | cubeness (content) | Chamfer | Hausdorff | flipped faces "
        "| min tri quality | s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['mesh']} | {r['vertices']} / {r['faces']} | {r['method']} | {r['setting']} "
            f"| {'yes' if r['same_connectivity'] else 'NO'} | {r['normal_l1']:.3f} "
            f"({r['normal_l1_content']:.3f}) | {r['chamfer']:.4f} | {r['hausdorff']:.4f} "
            f"| {r['flipped_faces']} | {r['min_triangle_quality']:.3f} | {r['seconds']:.1f} |")
    return "\n".join(lines)


#: the preset sweep on Spot: (gram_norm, layer, lambda_s, lr, lambda_l, transfer)
SWEEP = (("none", "L3", 0.01, 0.002, 0.1, "thin-plate"),
         ("faces", "L3", 1.0, 0.002, 0.1, "thin-plate"),
         ("faces", "L2", 3.0, 0.002, 0.1, "thin-plate"),
         ("faces", "L2", 10.0, 0.005, 0.1, "thin-plate"),
         ("none", "L3", 0.01, 0.002, 0.1, "facets"),
         ("faces", "L2", 3.0, 0.002, 0.1, "facets"),
         ("faces", "L2", 3.0, 0.002, 3.0, "facets"),
         ("faces", "L2", 3.0, 0.002, 10.0, "facets"),
         ("faces", "L2", 10.0, 0.002, 3.0, "facets"),
         ("faces", "L2", 30.0, 0.002, 10.0, "facets"),
         ("faces", "L2", 30.0, 0.002, 30.0, "facets"),
         ("faces", "L2", 30.0, 0.004, 30.0, "facets"),
         ("faces", "L2", 30.0, 0.008, 30.0, "facets"),
         ("faces", "L2", 30.0, 0.015, 30.0, "facets"),
         ("faces", "L2", 30.0, 0.03, 30.0, "facets"),
         ("faces", "L2", 30.0, 0.006, 20.0, "facets"),
         ("faces", "L2", 100.0, 0.008, 30.0, "facets"),
         ("faces", "L2", 10.0, 0.008, 30.0, "facets"))


def run_preset_sweep(args: argparse.Namespace) -> str:
    """Spot, cube: the candidate settings for the default preset, on Spot's own mesh."""
    spot = target_mesh("spot")
    if spot is None:
        return ""
    lines = ["| Gram | layer | λs | lr | λl | transfer | cubeness | working-mesh cubeness "
             "| Chamfer | Hausdorff | flipped faces | min tri quality | blended vertices |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    cache = GramCache()
    for gram_norm, layer, sw, lr, lap, transfer in SWEEP:
        p = StylizeParams(gram_norm=gram_norm, layer=layer, style_weight=sw, lr=lr,
                          laplacian_weight=lap, transfer=transfer,
                          iterations=args.iterations, target_faces=args.faces, device="cpu")
        m = stylize(spot, "cube", p, cache=cache).metrics
        lines.append(f"| {gram_norm} | {layer} | {sw:g} | {lr:g} | {lap:g} | {transfer} | "
                     f"{m['normal_l1']:.3f} | "
                     f"{m['working_normal_l1']:.3f} | {m['chamfer']:.4f} | "
                     f"{m['hausdorff']:.4f} | {m['flipped_faces']} | "
                     f"{m['min_triangle_quality']:.3f} | {m.get('transfer_blended_vertices', 0)} |")
        print(lines[-1], flush=True)
    return "\n".join(lines)


#: the working-mesh sweep on Spot: overrides of the pre-issue-11b balanced preset
#: (per-face Gram, L2, lambda_s 3, lambda_l 0.1, lr 0.002); how far any loss setting gets the
#: 2000-face working mesh itself (before the transfer)
WORKING_BASE: dict = {"gram_norm": "faces", "layer": "L2", "style_weight": 3.0, "lr": 0.002,
                      "laplacian_weight": 0.1}
WORKING_SWEEP: tuple[dict, ...] = (
    {}, {"reg_weight": 3000.0}, {"reg_weight": 0.0}, {"reg_weight": 100000.0},
    {"style_weight": 100.0}, {"style_weight": 30.0, "lr": 0.005},
    {"flip_guard": False}, {"style_weight": 10.0, "reg_weight": 0.0, "flip_guard": False},
    {"normal_weight": 0.0, "laplacian_weight": 0.0}, {"edge_weight": 0.0},
    {"normal_weight": 0.1}, {"normal_weight": 1.0},
    {"laplacian_weight": 1.0}, {"laplacian_weight": 3.0}, {"laplacian_weight": 10.0},
    {"laplacian_weight": 30.0},
    {"layer": "L1", "style_weight": 1000.0}, {"layer": "L3", "style_weight": 30.0, "lr": 0.005},
    {"layer": "L4", "style_weight": 10.0}, {"style_faces": 200}, {"target_faces": 1000},
    {"target_faces": 5856},
)


def run_working_sweep(args: argparse.Namespace) -> str:
    """Spot, cube: the working mesh's own cubeness under one override at a time."""
    spot = target_mesh("spot")
    if spot is None:
        return ""
    lines = ["| override (of per-face Gram, L2, λs 3, λl 0.1, lr 0.002) "
             "| working-mesh cubeness | Chamfer | Hausdorff | flipped faces "
             "| style loss reduction |", "|---|---|---|---|---|---|"]
    cache = GramCache()
    for over in WORKING_SWEEP:
        p = StylizeParams(**{**WORKING_BASE, "iterations": args.iterations,
                             "target_faces": args.faces, "device": "cpu",
                             "output": "working", **over})
        m = stylize(spot, "cube", p, cache=cache).metrics
        label = ", ".join(f"{k} {v}" for k, v in over.items()) or "(none)"
        lines.append(f"| {label} | {m['normal_l1']:.3f} | {m['chamfer']:.4f} | "
                     f"{m['hausdorff']:.4f} | {m['flipped_faces']} | "
                     f"{m['style_loss_reduction']:.3f} |")
        print(lines[-1], flush=True)
    return "\n".join(lines)


def run_transfer_comparison(args: argparse.Namespace) -> str:
    """How the working result reaches the user's vertices: barycentric vs thin-plate.

    One default-preset run per mesh; its working displacements are carried to the
    user's mesh by (a) plain barycentric interpolation at each user vertex's closest
    point on the working content (the facet fit, without the blend), (b) the thin-plate
    solve at several stiffnesses, (c) the stiff thin-plate fit with the smooth blend
    near flips (the default before the facet fit) and (d) the default.
    """
    from lineup.neural import metrics as qm
    from lineup.neural.stylize import to_user_mesh
    from lineup.neural.transfer import displacement_transfer, facet_transfer

    lines = ["| mesh | transfer | cubeness | Chamfer | Hausdorff | flipped faces "
             "| min tri quality |", "|---|---|---|---|---|---|---|"]
    cache = GramCache()
    for name in ("spot", "bunny", "cow"):
        mesh = target_mesh(name)
        if mesh is None:
            continue
        p = StylizeParams(iterations=args.iterations, target_faces=args.faces, device="cpu")
        res = stylize(mesh, "cube", p, cache=cache)
        W0, W1 = res.extras["working_content"], res.extras["working_mesh"]
        norm = normalization(W0.vertices)  # any common frame: the measures are relative
        V, Wn0, Wn1 = (norm.apply(x) for x in (mesh.vertices, W0.vertices, W1.vertices))
        D = Wn1 - Wn0
        cands = {"barycentric (facets, no blend)": V + facet_transfer(V, Wn0, W0.faces, D)}
        for stiff in (100.0, 10.0, 1.0):
            T = displacement_transfer(V, mesh.faces, Wn0, W0.faces, stiffness=stiff)
            cands[f"thin-plate {stiff:g}"] = V + T.apply(D)
        blended = res.metrics.get("transfer_blended_vertices", 0)
        prep = prepare(mesh, args.faces)  # the same working mesh as the run's
        old, _ = to_user_mesh(mesh, prep, prep.norm.apply(W1.vertices), name,
                              mode="thin-plate")
        cands["stiff thin-plate fit, smooth blend near flips (before)"] = norm.apply(
            old.vertices)
        cands[f"facets, thin-plate blend near flips (default; {blended} vertices blended)"] = (
            norm.apply(res.mesh.vertices))
        for label, Vout in cands.items():
            m = qm.quality_metrics(Vout, V, mesh.faces)
            lines.append(f"| {name} | {label} | {m['normal_l1']:.3f} | "
                         f"{m['chamfer']:.4f} | {m['hausdorff']:.4f} | {m['flipped_faces']} "
                         f"| {m['min_triangle_quality']:.3f} |")
        wm = res.metrics
        lines.append(f"| {name} | (working mesh itself, {wm['faces']} faces) | "
                     f"{wm['working_normal_l1']:.3f} | {wm['working_chamfer']:.4f} | "
                     f"{wm['working_hausdorff']:.4f} | {wm['working_flipped_faces']} | "
                     f"{wm['working_min_triangle_quality']:.3f} |")
        print("\n".join(lines[-(len(cands) + 1):]), flush=True)
    return "\n".join(lines)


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


def _png_rows(rows: list[list], path: Path, *, panel_inches: float = 1.45,
              dpi: int = 72) -> None:
    """Render each row with lineup.render and stack the row images into one PNG."""
    import matplotlib.image as mpimg

    from lineup.render import RenderItem, render_items

    images = []
    for row in rows:
        items = [RenderItem(mesh=m, title=t) for m, t in row]
        # a side-ish view: lineup.render frames panels car-like (height 0.62 x width)
        png = render_items(items, views=((65.0, 12.0),), panel_inches=panel_inches, dpi=dpi)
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
        p = StylizeParams(preset="paper", iterations=args.iterations,
                          target_faces=args.faces, device="cpu", output="working",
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
                    help="--layers: skip the style-weight / Gram-normalisation sweep on Spot")
    ap.add_argument("--layers", action="store_true",
                    help="run the layer / regularizer ablation instead of the target table")
    ap.add_argument("--sweep", action="store_true",
                    help="with the target table: also the preset sweep on Spot")
    ap.add_argument("--working-sweep", action="store_true",
                    help="with the target table: also the working-mesh sweep on Spot")
    ap.add_argument("--no-targets", action="store_true", help="skip the target table")
    ap.add_argument("--only", default="", help="target table: comma-separated mesh names")
    ap.add_argument("--targets-png", type=Path, default=None,
                    help="target table: also render content / neural / cubic per mesh")
    ap.add_argument("--transfer", action="store_true",
                    help="with the target table: also barycentric vs thin-plate transfer")
    ap.add_argument("--weights", action="append", default=[], type=Path,
                    help="target table / --balanced-sweep: MeshNet weights folder "
                    "(meshnet.pt + meshnet.json); repeat to compare weights in one run "
                    "(default: the shipped weights)")
    ap.add_argument("--presets", default="balanced,paper",
                    help="target table: comma-separated neural presets")
    ap.add_argument("--balanced-sweep", action="store_true",
                    help="with the target table: balanced preset's layer x λs on Spot, "
                    "per weights")
    ap.add_argument("--targets-table", type=Path,
                    default=REPO / "bench/out/neural_targets.md")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    if not args.layers:
        t0 = time.perf_counter()
        rows = [] if args.no_targets else run_targets(args)
        text = target_table(rows, args)
        if args.sweep:
            text += ("\n\nPreset sweep (Spot, cube, on Spot's own mesh):\n\n"
                     + run_preset_sweep(args))
        if args.balanced_sweep:
            text += ("\n\nBalanced preset, layer x λs (Spot, cube):\n\n"
                     + run_balanced_sweep(args))
        if args.working_sweep:
            text += ("\n\nWorking-mesh sweep (Spot, cube, the 2000-face working mesh):\n\n"
                     + run_working_sweep(args))
        if args.transfer:
            text += ("\n\nTransfer to the user's mesh (default preset, cube):\n\n"
                     + run_transfer_comparison(args))
        text += f"\n\n{time.perf_counter() - t0:.0f} s in all."
        print(text)
        args.targets_table.parent.mkdir(parents=True, exist_ok=True)
        args.targets_table.write_text(text + "\n")
        args.targets_table.with_suffix(".json").write_text(json.dumps(rows, indent=1))
        print(f"wrote {args.targets_table}")
        return 0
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
                    p = StylizeParams(preset="paper", iterations=args.iterations, layer=layer,
                                      target_faces=args.faces, device="cpu", output="working",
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
