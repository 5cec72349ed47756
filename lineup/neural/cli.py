"""``lineup stylize`` and ``lineup train-meshnet``.

:func:`add_parser` hooks both subcommands into the main ``lineup`` CLI
(:mod:`lineup.cli`); :func:`main` runs them standalone::

    python -m lineup.neural.cli stylize spot.obj -o spot_cube.obj --style cube
    python -m lineup.neural.cli train-meshnet --out lineup/neural/weights
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm

from ..flags import add_renamed

#: the style layers (same as lineup.neural.meshnet.LAYERS, kept here to avoid torch)
LAYERS: tuple[str, ...] = ("L1", "L2", "L3", "L4")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add ``stylize`` and ``train-meshnet`` to an argparse subparsers object.

    Each parser sets ``func`` (called with the parsed namespace, returns an exit code).
    Registering imports neither torch nor the network (the main CLI stays fast).
    """
    from .styles import STYLE_NAMES, STYLIZE_METHODS  # lazy: torch, only when the command runs

    p = subparsers.add_parser(
        "stylize",
        help="stylize a mesh: neural style transfer (MeshNet Gram matrices) or cubic "
        "stylization",
        description="Deform CONTENT towards the geometric style of a style mesh "
        "(--method neural, the paper neural-mesh-style) or into a cube style (--method "
        "cubic, Liu & Jacobson 2019). The result is on CONTENT's own vertices and faces. "
        "Writes OUT, the loss / energy curve as <stem>.losses.json and <stem>.losses.png, "
        "and prints the quality metrics.",
    )
    p.add_argument("content", help="content mesh file (obj/ply/off/stl/glb) or the name of "
                   "a built-in car (lineup cars)")
    p.add_argument("--method", choices=STYLIZE_METHODS, default="neural",
                   help="neural (default) or cubic")
    p.add_argument("--preset", choices=("balanced", "paper"), default=None,
                   help="neural loss weights: balanced (default) or the paper's literal ones")
    p.add_argument("--cubeness", type=float, default=None,
                   help="cubic: lambda, the weight of the L1 term (0.2)")
    p.add_argument("-o", "--out", type=Path, required=True, help="output mesh file")
    p.add_argument("--style", default="cube",
                   help=f"{'|'.join(STYLE_NAMES)} or a mesh file (default cube)")
    p.add_argument("--iterations", type=int, default=None,
                   help="Adam steps (300); cubic: local-global iterations at most (100)")
    p.add_argument("--layer", choices=LAYERS, default=None,
                   help="style layer (preset: L2 balanced, L3 paper)")
    p.add_argument("--style-weight", type=float, default=None,
                   help="lambda_s (preset: 30 balanced, 0.01 paper)")
    p.add_argument("--reg-weight", type=float, default=None, help="lambda_r (30000)")
    p.add_argument("--lr", type=float, default=None,
                   help="Adam learning rate (preset: 0.008 balanced, 0.002 paper)")
    add_renamed(p, "--target-faces", "--faces", type=int, default=None, metavar="N",
                help="working face count (2000)")
    p.add_argument("--device", default=None, help="cpu, cuda or auto (auto)")
    p.add_argument("--threads", type=int, default=None,
                   help="torch CPU threads for this run (default: the thread policy, "
                   "see `lineup doctor`; on a busy 2-core machine 1 thread ran faster than 2)")
    p.add_argument("--no-plot", action="store_true", help="skip the PNG loss plot")
    p.set_defaults(func=_cmd_stylize)

    t = subparsers.add_parser(
        "train-meshnet",
        help="train the MeshNet feature extractor",
        description="Build the generated classification set (or read Manifold40) and "
        "train MeshNet with AdamW + cosine schedule; writes meshnet.pt and meshnet.json.",
    )
    t.add_argument("--out", type=Path, default=Path("lineup/neural/weights"),
                   help="output folder (default: lineup/neural/weights)")
    t.add_argument("--manifold40", type=Path, default=None,
                   help="train on a Manifold40 copy (<class>/<train|test>/*.obj) instead")
    t.add_argument("--epochs", type=int, default=None)
    t.add_argument("--batch-size", type=int, default=None)
    t.add_argument("--lr", type=float, default=None)
    t.add_argument("--mask-ratio", type=float, default=None,
                   help="fraction of faces dropped before pooling in training (0.95)")
    t.add_argument("--dropout", type=float, default=None, help="classifier dropout (0.5)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--widths", choices=("small", "wide", "reference"), default=None,
                   help="channel widths (MeshNetConfig.preset; default: the shipped ones)")
    t.add_argument("--rotation", choices=("so3", "octahedral", "none"), default=None,
                   help="rotation augmentation of the generated set (default: the shipped "
                   "weights')")
    t.add_argument("--unseen-per-class", type=int, default=None,
                   help="samples per class of the unseen-instance split")
    t.add_argument("--threads", type=int, default=1,
                   help="torch threads (1: on a shared CPU, 2 threads ran 3x slower)")
    t.add_argument("--train-per-class", type=int, default=None)
    t.add_argument("--test-per-class", type=int, default=None)
    t.add_argument("--no-cars", action="store_true", help="leave out the car class")
    t.add_argument("--cache", type=Path, default=Path.home() / ".cache/lineup/meshnet-dataset",
                   help="dataset cache folder")
    t.add_argument("--device", default="cpu")
    t.set_defaults(func=_cmd_train)


class _Bar:
    """tqdm bar driven by ``progress(fraction, stage, info)`` callbacks."""

    def __init__(self, desc: str) -> None:
        self.bar = tqdm(total=1000, desc=desc, unit="‰", leave=True,
                        bar_format="{l_bar}{bar}| {elapsed}<{remaining} {postfix}")

    def __call__(self, fraction: float, stage: str, info: dict | None = None) -> None:
        self.bar.n = int(round(1000 * min(max(fraction, 0.0), 1.0)))
        post = {"stage": stage}
        for k, v in (info or {}).items():
            if isinstance(v, float):
                post[k] = f"{v:.4g}"
            elif isinstance(v, int | str):
                post[k] = v
        self.bar.set_postfix(post, refresh=False)
        self.bar.refresh()

    def close(self) -> None:
        self.bar.close()


def _cmd_stylize(args: argparse.Namespace) -> int:
    from ..inputs import load_input_mesh  # lazy: `lineup --help` and light commands stay fast
    from ..meshio import load_mesh, save_mesh  # lazy: only when the command runs

    content = load_input_mesh(args.content)
    bar = _Bar(f"stylize {content.name}")
    params: Any
    try:
        if args.method == "cubic":
            from ..cubic import CubicParams, cubic_stylize  # lazy: only for this method

            cubic = {"cubeness": args.cubeness, "iterations": args.iterations}
            params = CubicParams(**{k: v for k, v in cubic.items() if v is not None})
            res = cubic_stylize(content, params, progress=bar)
            mesh, curve_rows, metrics = res.mesh, res.energies, res.metrics
        else:
            import torch  # noqa: F401  (lazy: start-up time; imported before the override)

            from ..threads import apply_thread_policy
            from .stylize import StylizeParams, stylize  # lazy: torch, only when it runs

            if args.threads is not None:  # the policy's override for this run
                apply_thread_policy(1, override=args.threads)

            overrides = {
                "preset": args.preset, "iterations": args.iterations, "layer": args.layer,
                "style_weight": args.style_weight, "reg_weight": args.reg_weight,
                "lr": args.lr, "target_faces": args.target_faces, "device": args.device,
            }
            params = StylizeParams(**{k: v for k, v in overrides.items() if v is not None})
            style = args.style if args.style in _style_names() else load_mesh(Path(args.style))
            result = stylize(content, style, params, progress=bar)
            mesh, curve_rows, metrics = result.mesh, result.losses, result.metrics
    finally:
        bar.close()
    save_mesh(mesh, args.out)
    stem = args.out.with_suffix("")
    curve = Path(f"{stem}.losses.json")
    curve.write_text(json.dumps({"method": args.method, "params": params.model_dump(),
                                 "losses": curve_rows, "metrics": metrics}, indent=1))
    written = [str(args.out), str(curve)]
    if not args.no_plot:
        from .plots import plot_losses  # lazy: matplotlib, only when a plot is asked for

        png = Path(f"{stem}.losses.png")
        plot_losses(curve_rows, png, title=f"{content.name} <- {metrics['style']} "
                    f"({args.method})")
        written.append(str(png))
    print(json.dumps(metrics, indent=1))
    if metrics.get("repair"):
        print(f"{content.name}: {metrics['repair']['summary']}")
    print("wrote " + ", ".join(written))
    return 0


def _style_names() -> tuple[str, ...]:
    from .styles import STYLE_NAMES  # lazy: torch, only when the command runs

    return STYLE_NAMES


def _cmd_train(args: argparse.Namespace) -> int:
    # lazy: torch, only when the command runs
    from .dataset import DatasetConfig, cached_dataset, load_manifold40

    # lazy: torch, only when the command runs
    from .train import TrainConfig, save_weights, train_meshnet

    tcfg = TrainConfig(seed=args.seed, threads=args.threads)
    for name in ("epochs", "batch_size", "lr"):
        if getattr(args, name) is not None:
            setattr(tcfg, name, getattr(args, name))
    if args.widths is not None:
        from .meshnet import MeshNetConfig  # lazy: torch

        tcfg.model = MeshNetConfig.preset(args.widths)
    for name in ("mask_ratio", "dropout"):
        if getattr(args, name) is not None:
            setattr(tcfg.model, name, getattr(args, name))
    dcfg = None
    unseen = None
    notes: list[str] = []
    bar = _Bar("dataset")
    try:
        if args.manifold40 is not None:
            train, test = load_manifold40(args.manifold40,
                                          progress=lambda f, s: bar(f, s, None))
            notes = [f"Manifold40 from {args.manifold40}"]
        else:
            dcfg = DatasetConfig(seed=args.seed, include_cars=not args.no_cars)
            if args.train_per_class is not None:
                dcfg.train_per_class = args.train_per_class
            if args.test_per_class is not None:
                dcfg.test_per_class = args.test_per_class
            if args.unseen_per_class is not None:
                dcfg.unseen_per_class = args.unseen_per_class
            if args.rotation is not None:
                dcfg.rotation = args.rotation
            train, test, unseen, notes = cached_dataset(
                dcfg, args.cache, progress=lambda f, s: bar(f, s, None))
    finally:
        bar.close()
    for n in notes:
        print("note:", n)
    print(f"{len(train)} train / {len(test)} test samples, classes: "
          f"{', '.join(train.class_names)}")
    bar = _Bar("train-meshnet")
    try:
        model, report = train_meshnet(train, test, tcfg, progress=bar, device=args.device,
                                      unseen=unseen)
    finally:
        bar.close()
    pt, js = save_weights(model, report, args.out, train_cfg=tcfg, dataset_cfg=dcfg,
                          dataset_notes=notes)
    if report.unseen_accuracy is not None:
        print(f"unseen-instance accuracy {report.unseen_accuracy:.3f} "
              f"({report.n_unseen} samples)")
    print(f"test accuracy {report.test_accuracy:.3f}, train {report.train_seconds:.0f} s, "
          f"{report.n_parameters} parameters, {pt.stat().st_size / 1e6:.2f} MB")
    print(f"wrote {pt} and {js}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Standalone entry point: ``python -m lineup.neural.cli {stylize,train-meshnet}``."""
    parser = argparse.ArgumentParser(prog="lineup-neural", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    add_parser(sub)
    args = parser.parse_args(argv)
    from ..errors import LineupInputError  # lazy: torch, only when the command runs

    try:
        return int(args.func(args))
    except LineupInputError as exc:
        print(f"error [{exc.code}]: {exc.detail}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
