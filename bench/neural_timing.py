"""Timing of the neural stylization: 300 Adam iterations on a 2000-face mesh.

The paper reports "one or two minutes" for 300 iterations (GPU, reference-width
MeshNet). Target here: under 20 s on this 2-core CPU. As a baseline measured in the
same run, the script times one forward + backward + Adam step of a *reference-width*
MeshNet (iMoonLab sizes, random weights) on the same 2000 faces, up to the same layer,
and reports our per-iteration time as a ratio to it (CPU timings on a shared machine
are noisy: compare the ratios). Uses CUDA when available, else the CPU.

    python bench/neural_timing.py [--iterations 300] [--faces 2000] [--threads 2]

``--cli``: wall time of whole ``lineup stylize`` runs (a fresh process each: start-up,
torch import, weights, resampling, 300 iterations, the transfer to the user's mesh,
writing the file) on the issue-11 target meshes (bench/neural_ablation.py's
TARGET_MESHES), for the default neural preset and for ``--method cubic``; targets
<= 15 s for Spot, <= 60 s for the 69k-face Stanford bunny. Baseline in the same run:
the same command with ``--iterations 0`` (every fixed cost, no optimisation).

    python bench/neural_timing.py --cli [--only spot,stanford-bunny]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))  # neural_ablation's list of target meshes

from lineup.mesh import Mesh  # noqa: E402
from lineup.meshio import load_mesh  # noqa: E402
from lineup.neural import losses as lo  # noqa: E402
from lineup.neural.features import face_neighbors, mesh_input  # noqa: E402
from lineup.neural.meshnet import MeshNet, MeshNetConfig, load_pretrained  # noqa: E402
from lineup.neural.preprocess import prepare  # noqa: E402
from lineup.neural.stylize import GramCache, StylizeParams, stylize  # noqa: E402

#: ../shared next to the repo, or LINEUP_SHARED_DIR (a worktree elsewhere)
DATA = Path(os.environ.get("LINEUP_SHARED_DIR", REPO.parent / "shared")) / "data"
SPOT = DATA / "common-3d-test-models/spot.obj"


def content_mesh() -> Mesh:
    if SPOT.is_file():
        return load_mesh(SPOT)
    import trimesh  # fallback without the shared data: a bumpy sphere

    s = trimesh.creation.icosphere(subdivisions=5)
    v = np.array(s.vertices)
    return Mesh(v + 0.1 * np.sin(4 * v[:, [1, 2, 0]]), np.array(s.faces), "blob")


def reference_step_seconds(prep, layer: str, device: torch.device, reps: int) -> float:
    """Mean seconds of fwd+bwd+Adam of the reference-width MeshNet (random weights)."""
    torch.manual_seed(0)
    net = MeshNet(MeshNetConfig.reference()).to(device).eval()
    for p in net.parameters():
        p.requires_grad_(False)
    V = torch.tensor(prep.vertices, dtype=torch.float32, device=device, requires_grad=True)
    F = torch.tensor(prep.faces, device=device)
    nb = torch.tensor(face_neighbors(prep.faces), device=device)
    opt = torch.optim.Adam([V], lr=0.002)
    times = []
    for i in range(reps + 2):
        t = time.perf_counter()
        feats = net.features(mesh_input(V, F, nb), ("L1", layer))
        g = lo.gram(feats[layer][0])
        loss = (feats["L1"] ** 2).sum() + (g * g).sum() * 1e-6
        opt.zero_grad()
        loss.backward()
        opt.step()
        if device.type == "cuda":
            torch.cuda.synchronize()
        if i >= 2:  # warm-up
            times.append(time.perf_counter() - t)
    return float(np.median(times))


def _wall(cmd: list[str], env: dict[str, str]) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


def cli_timings(args: argparse.Namespace) -> int:
    """Whole-CLI wall times per target mesh and method, with the 0-iteration baseline."""
    from neural_ablation import TARGET_MESHES, target_spec

    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": str(args.threads)}
    names = args.only.split(",") if args.only else list(TARGET_MESHES)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            spec = target_spec(name)
            if spec is None:
                print(f"note: {name} not found under {DATA}")
                continue
            out = str(Path(tmp) / f"{name}.ply")
            base = [sys.executable, "-m", "lineup.cli", "stylize", spec, "-o", out,
                    "--no-plot", "--threads", str(args.threads)]
            t0 = _wall(base + ["--iterations", "0", "--device", "cpu"], env)
            for method, extra in (("neural", ["--device", "cpu"]),
                                  ("cubic", ["--method", "cubic"])):
                t = _wall(base + extra, env)
                target = 60.0 if name == "stanford-bunny" else 15.0
                rows.append({"mesh": name, "method": method, "wall_s": t,
                             "baseline_s": t0, "ratio": t / t0, "target_s": target})
                print(f"{name:15s} {method:6s} {t:6.1f} s (0-iteration run {t0:.1f} s)",
                      flush=True)
    print(f"\nwhole `lineup stylize` runs, OMP/torch threads {args.threads}, load average "
          f"{os.getloadavg()[0]:.1f} at the end\n")
    print("| mesh | method | wall s | target s | 0-iteration neural run s | ratio |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['mesh']} | {r['method']} | {r['wall_s']:.1f} | {r['target_s']:.0f} | "
              f"{r['baseline_s']:.1f} | {r['ratio']:.2f} |")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cli", action="store_true",
                    help="time whole `lineup stylize` runs on the target meshes")
    ap.add_argument("--only", default="", help="--cli: comma-separated target names")
    ap.add_argument("--iterations", type=int, default=300)
    ap.add_argument("--faces", type=int, default=2000)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--layers", default="L3,L4")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows as JSON")
    args = ap.parse_args(argv)
    if args.cli:
        return cli_timings(args)
    torch.set_num_threads(args.threads)
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    name = torch.cuda.get_device_name(0) if device.type == "cuda" else (
        f"CPU, {torch.get_num_threads()} threads")
    content = content_mesh()
    prep = prepare(content, args.faces)
    load_pretrained(device)  # load once, outside the timings
    rows = []
    for layer in args.layers.split(","):
        params = StylizeParams(iterations=args.iterations, layer=layer, device=device.type,
                               target_faces=args.faces)
        stylize(content, "cube", params.model_copy(update={"iterations": 2}),
                cache=GramCache())  # warm-up
        res = stylize(content, "cube", params, cache=GramCache())
        per_it = res.metrics["optimize_seconds"] / max(args.iterations, 1)
        ref = reference_step_seconds(prep, layer, device, reps=10)
        rows.append({
            "layer": layer, "faces": res.metrics["faces"], "iterations": args.iterations,
            "total_s": res.metrics["seconds"], "optimize_s": res.metrics["optimize_seconds"],
            "ms_per_iteration": 1e3 * per_it, "reference_width_ms_per_step": 1e3 * ref,
            "ratio_to_reference_step": per_it / ref,
            "vs_paper_60s": res.metrics["seconds"] / 60.0, "device": name,
        })
    print(f"device: {name}; content {content.name} -> {rows[0]['faces']} faces; "
          f"{args.iterations} iterations; style cube")
    print("| layer | total s | optimise s | ms / iteration | reference-width MeshNet step ms "
          "| ours / reference | total / paper's 60 s |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['layer']} | {r['total_s']:.1f} | {r['optimize_s']:.1f} | "
              f"{r['ms_per_iteration']:.1f} | {r['reference_width_ms_per_step']:.1f} | "
              f"{r['ratio_to_reference_step']:.2f} | {r['vs_paper_60s']:.2f} |")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
