"""The ``lineup`` console script (see docs/cli.md).

Subcommands: ``basis``, ``mix``, ``lineup``, ``demo``, ``cars`` (this module), ``fit``
(:mod:`lineup.fit.cli`), the
neural ``stylize`` / ``train-meshnet`` (registered from :mod:`lineup.neural.cli` when
it imports), and ``api`` / ``worker`` / ``serve``, which hand over to the service and
worker packages -- imported lazily, so the library CLI never imports fastapi or
celery unless one of those is run.

Bad user input (:class:`~lineup.errors.LineupInputError`: an unreadable mesh, a band
outside the spectrum, meshes of different topology) prints one ``lineup: error:``
line with the stable error code and exits with status 2, without a traceback.
Long steps show tqdm progress bars on a terminal (``--quiet`` turns them off).
Bases are cached in ``$LINEUP_CACHE_DIR`` (default ``~/.cache/lineup``), so a second
run over the same meshes costs file reads, not eigensolves.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from . import __version__
from .errors import BandError, LineupInputError
from .inputs import (
    add_cad_options,
    cad_params,
    cad_summary,
    cli_limits,
    load_input_mesh,
    repair_note,
)
from .naming import unique_names
from .progress import Progress

#: Exit codes.
EXIT_OK, EXIT_FAILURE, EXIT_USAGE = 0, 1, 2


# --------------------------------------------------------------------------- helpers


@contextmanager
def progress_bar(desc: str, quiet: bool) -> Iterator[Progress]:
    """A tqdm bar driven by the library's ``progress(fraction, stage)`` callbacks."""
    from tqdm import tqdm  # lazy: only when a bar is drawn

    # disable=None: bars on a terminal only, so logs of scripts stay clean
    bar = tqdm(total=100, desc=desc, unit="%", disable=True if quiet else None,
               bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed} {postfix}",
               file=sys.stderr, leave=False)

    def update(fraction: float, stage: str) -> None:
        bar.n = max(bar.n, int(round(100 * min(max(fraction, 0.0), 1.0))))
        bar.set_postfix_str(stage[:40], refresh=False)
        bar.refresh()

    try:
        yield update
    finally:
        bar.close()


def parse_band(text: str) -> tuple[int, int | None]:
    """``"0:100"`` -> ``(0, 100)``; ``"100:"`` -> ``(100, None)`` (to the top)."""
    lo, sep, hi = text.partition(":")
    try:
        if not sep:
            raise ValueError
        band = (int(lo) if lo.strip() else 0, int(hi) if hi.strip() else None)
    except ValueError:
        raise BandError(
            f"a band is LO:HI in mode indices (e.g. 0:100, 100:3000, or 100: for 'to the "
            f"top'), got {text!r}",
            code="invalid-band",
        ) from None
    return band


def weights_from_args(args: argparse.Namespace) -> Any:
    from .spectral.weights import MixWeights  # lazy: `lineup --help` and light commands stay fast

    return MixWeights(
        content_band=parse_band(args.content_band),
        style_band=parse_band(args.style_band),
        ramp=args.ramp,
        content_gain=args.content_gain,
        style_gain=args.gain,
    )


def open_cache(args: argparse.Namespace) -> Any:
    """The basis cache: ``--cache`` if given, else ``$LINEUP_CACHE_DIR`` / the default."""
    if getattr(args, "no_cache", False):
        return None
    from .spectral.cache import BasisCache  # lazy: `lineup --help` and light commands stay fast
    from .store import open_store  # lazy: `lineup --help` and light commands stay fast

    return BasisCache(open_store(args.cache))


def _say(args: argparse.Namespace, text: str) -> None:
    if not getattr(args, "quiet", False):
        print(text)


def _load(args: argparse.Namespace, spec: str) -> Any:
    """:func:`load_input_mesh` under the command's ``--cad-*`` options; says what a
    STEP / IGES input was tessellated into."""
    mesh = load_input_mesh(spec, cad_params(args), cli_limits(args))
    for line in (cad_summary(mesh), repair_note(mesh)):
        if line:
            _say(args, line)
    return mesh


# --------------------------------------------------------------------------- commands


def cmd_basis(args: argparse.Namespace) -> int:
    from .spectral.basis import compute_basis  # lazy: `lineup --help` and light commands stay fast
    from .spectral.cache import encode_basis_npz  # lazy: `lineup --help` stays fast

    mesh = load_input_mesh(args.mesh)
    cache = open_cache(args)
    t0 = time.perf_counter()
    with progress_bar(f"basis {mesh.name}", args.quiet) as cb:
        if cache is not None and args.solver == "auto":
            basis = cache.get_or_compute(mesh, args.k, args.laplacian, args.mass, progress=cb)
        else:
            basis = compute_basis(mesh, args.k, laplacian=args.laplacian, mass=args.mass,
                                  solver=args.solver, progress=cb)
            if cache is not None:
                cache.put(basis)
    dt = time.perf_counter() - t0
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_bytes(encode_basis_npz(basis))
    lam = basis.eigenvalues
    summary = {
        "mesh": mesh.name,
        "n_vertices": mesh.n_vertices,
        "topology_id": mesh.topology_id,
        "k": basis.k,
        "laplacian": basis.laplacian,
        "mass": basis.mass_kind,
        "solver": basis.solver or "cache",
        "seconds": round(dt, 3),
        "cache": None if cache is None else cache.stats(),
        "eigenvalues_first": [float(x) for x in lam[:6]],
        "eigenvalue_last": float(lam[-1]),
        "out": str(args.out) if args.out else None,
    }
    print(json.dumps(summary, indent=2))
    return EXIT_OK


#: ``--basis`` of ``lineup mix`` (deprecated) -> the ``--method`` it stands for
METHOD_OF_BASIS = {"own": "spectral", "shared": "spectral-shared",
                   "combinatorial": "spectral-combinatorial"}


def mix_method(args: argparse.Namespace) -> str:
    """``--method``, or the method of the deprecated ``--basis`` (with one warning)."""
    if getattr(args, "basis", None) is None:
        return args.method
    method = METHOD_OF_BASIS[args.basis]
    print(f"warning: --basis is deprecated; use --method {method}", file=sys.stderr)
    return method


def cmd_mix(args: argparse.Namespace) -> int:
    from .fit.cli import fit_style_if_needed  # lazy: `lineup --help` stays fast
    from .meshio import save_mesh  # lazy: `lineup --help` and light commands stay fast
    from .spectral.mixing import mix_by_method  # lazy: `lineup --help` and light commands stay fast

    content = _load(args, args.content)
    style = fit_style_if_needed(_load(args, args.style), content, [content], args.fit,
                                args.quiet, progress_bar)
    weights = weights_from_args(args)
    cache = open_cache(args)
    t0 = time.perf_counter()
    with progress_bar(f"mix {content.name} + {style.name}", args.quiet) as cb:
        got = mix_by_method(content, style, weights, method=mix_method(args),
                            solver=args.solver, cache=cache, progress=cb,
                            tolerance=args.tolerance, return_info=True)
    # ``mean`` uses no spectrum and returns the vertices only
    V, info = got if isinstance(got, tuple) else (got, {"route": "mean"})
    out = content.with_vertices(V, name=f"{content.name}-{style.name}")
    save_mesh(out, args.out)
    _say(args, f"wrote {args.out} ({out.n_vertices} vertices, vertex order of "
               f"{content.name}) in {time.perf_counter() - t0:.2f} s; {_route_text(info)}")
    return EXIT_OK


def _run_lineup(
    style: Any,
    prototypes: dict[str, Any],
    args: argparse.Namespace,
) -> list[Any]:
    from .spectral.lineup import style_lineup  # lazy: `lineup --help` and light commands stay fast

    weights = weights_from_args(args)
    cache = open_cache(args)
    with progress_bar(f"line-up {style.name}", args.quiet) as cb:
        return style_lineup(style, prototypes, weights, method=args.method,
                            solver=args.solver, cache=cache, progress=cb,
                            tolerance=args.tolerance)


def _route_text(info: dict[str, Any]) -> str:
    """``route fast (error estimate 6.5e-05 of the diagonal, ...)`` for the user."""
    text = f"route {info.get('route', '?')}"
    if info.get("route") == "fast":
        text += (f" (error estimate {info.get('error_estimate', 0.0):.1e} of the diagonal, "
                 f"tolerance {info.get('tolerance', 0.0):.1e}, degree {info.get('degree')})")
    elif "fast_rejected" in info:
        text += " (the fast route's estimate was above the tolerance)"
    if "level" in info:
        text += f", on the {info['level']['vertices']}-vertex level"
    return text


def _add_solver_options(p: argparse.ArgumentParser) -> None:
    from .spectral.mixing import AUTO_TOLERANCE, ROUTES  # lazy: like METHODS above

    p.add_argument("--solver", choices=ROUTES, default="auto",
                   help="auto (default): the fast Chebyshev route when its a-posteriori "
                   "error estimate is within --tolerance, else exact; exact; fast")
    p.add_argument("--tolerance", type=float, default=AUTO_TOLERANCE,
                   help="auto's bound on the estimated area-RMS deviation from the exact "
                   f"route, fraction of the bbox diagonal ({AUTO_TOLERANCE:g})")


def _lineup_extras(style: Any, args: argparse.Namespace, seconds: float) -> dict[str, Any]:
    return {
        "generator": f"lineup {__version__} (cli)",
        "method": args.method,
        "solver": args.solver,
        "style": {"name": style.name, "geometry_hash": style.geometry_hash},
        "seconds": round(seconds, 3),
    }


def _export_members(members: Sequence[Any], directory: Path, fmt: str) -> list[Path]:
    from .meshio import save_mesh  # lazy: `lineup --help` and light commands stay fast

    return [save_mesh(m.mesh.with_vertices(m.mesh.vertices, name=m.name),
                      directory / f"{m.name}.{fmt}") for m in members]


def cmd_lineup(args: argparse.Namespace) -> int:
    from . import cars  # lazy: `lineup --help` and light commands stay fast
    from .gltf import lineup_to_glb  # lazy: `lineup --help` and light commands stay fast

    style = _load(args, args.style)
    if args.prototypes:
        meshes = [_load(args, p) for p in args.prototypes]
        prototypes = dict(zip(unique_names([m.name for m in meshes]), meshes, strict=True))
    else:
        prototypes = cars.prototype_family()
    from .fit.cli import fit_style_if_needed  # lazy: only line-ups import the fit

    first = next(iter(prototypes.values()))
    style = fit_style_if_needed(style, first, list(prototypes.values()), args.fit, args.quiet,
                                progress_bar)
    t0 = time.perf_counter()
    members = _run_lineup(style, prototypes, args)
    dt = time.perf_counter() - t0
    glb = lineup_to_glb(members, extras=_lineup_extras(style, args, dt),
                        displacement_colors=args.colors, spacing=args.spacing)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_bytes(glb)
    _say(args, f"wrote {args.out}: {len(members)} members "
               f"({', '.join(m.name for m in members)}) in {dt:.2f} s")
    if members and "route" in members[0].extras:
        _say(args, f"style term: {_route_text(members[0].extras)}")
    if args.export_dir:
        paths = _export_members(members, args.export_dir, args.export_format)
        _say(args, f"wrote {len(paths)} member files to {args.export_dir}")
    if args.png:
        from .render import render_lineup  # lazy: matplotlib (~0.5 s), only for --png

        render_lineup(members, args.png, style=style, displacement_colors=args.colors)
        _say(args, f"wrote {args.png}")
    return EXIT_OK


def cmd_demo(args: argparse.Namespace) -> int:
    from . import cars  # lazy: `lineup --help` and light commands stay fast
    from .gltf import lineup_to_glb  # lazy: `lineup --help` and light commands stay fast

    # lazy: matplotlib (~0.5 s), only for --png
    from .render import STYLE_PAINT, VIEW_3Q, VIEW_SIDE, RenderItem, render_items

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    style = cars.car(args.style)
    prototypes = cars.prototype_family()
    t0 = time.perf_counter()
    members = _run_lineup(style, prototypes, args)
    dt = time.perf_counter() - t0
    extras = _lineup_extras(style, args, dt)
    glb_path = out / "lineup.glb"
    glb_path.write_bytes(lineup_to_glb(members, extras=extras, displacement_colors=args.colors))
    # the render: style car first, then the family -- paint, side view, and where the
    # style landed (displacement from each prototype)
    items = [RenderItem(style, f"style: {style.name}", paint=STYLE_PAINT)] + [
        RenderItem(m.mesh, m.name, m.source_mesh) for m in members
    ]
    png = out / "lineup.png"
    title = (f"Lineup demo: style '{style.name}' on the built-in prototypes "
             f"({args.method}, {args.solver}, bands {args.content_band} / {args.style_band})")
    render_items(items, png, views=(VIEW_3Q, VIEW_SIDE), title=title)
    before = out / "prototypes.png"
    render_items([items[0]] + [RenderItem(p, n) for n, p in prototypes.items()], before,
                 views=(VIEW_3Q, VIEW_SIDE), title="before: the smooth prototypes")
    disp = out / "lineup-displacement.png"
    render_items(items[1:], disp, views=(VIEW_3Q, VIEW_SIDE), displacement_colors=True,
                 title=f"where the style of '{style.name}' landed (|v - v_prototype|)")
    summary = {
        "style": style.name,
        "prototypes": list(prototypes),
        "method": args.method,
        "solver": args.solver,
        "route": members[0].extras.get("route") if members else None,
        "error_estimate": members[0].extras.get("error_estimate") if members else None,
        "seconds": round(dt, 3),
        "files": [str(glb_path), str(png), str(before), str(disp)],
    }
    if not args.quiet:
        print(json.dumps(summary, indent=2))
    return EXIT_OK


def cmd_cars(args: argparse.Namespace) -> int:
    from . import cars  # lazy: `lineup --help` and light commands stay fast
    from .meshio import save_mesh  # lazy: `lineup --help` and light commands stay fast

    out: Path = args.out
    names = list(cars.PROTOTYPE_NAMES) + ([] if args.prototypes_only else
                                          list(cars.STYLE_NAMES))
    paths = [save_mesh(cars.car(n), out / f"{n}.{args.format}") for n in names]
    if args.render:
        from .render import RenderItem, render_items  # lazy: matplotlib (~0.5 s), only for --png

        render_items([RenderItem(cars.car(n), n) for n in names], out / "cars.png")
        paths.append(out / "cars.png")
    _say(args, f"wrote {len(paths)} files to {out} (topology {cars.CAR_TOPOLOGY_ID}, "
               f"{cars.N_VERTICES} vertices each)")
    return EXIT_OK


def _delegate(target: str, what: str) -> Callable[[argparse.Namespace], int]:
    """A command that imports ``module:function`` only when it runs."""

    def run(args: argparse.Namespace) -> int:
        module, _, func = target.partition(":")
        try:
            fn = getattr(importlib.import_module(module), func)
        except (ImportError, AttributeError) as exc:
            print(f"lineup: error: `lineup {args.command}` needs the {what} "
                  f"({target}), which is not available: {exc}", file=sys.stderr)
            return EXIT_USAGE
        rc = fn(args)
        return int(rc) if isinstance(rc, int) else EXIT_OK

    return run


# --------------------------------------------------------------------------- parser


def _add_band_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("mix weights (the paper's Eq. 12)")
    g.add_argument("--content-band", default="0:100", metavar="LO:HI",
                   help="modes taken from the content/prototype (default 0:100)")
    g.add_argument("--style-band", default="100:3000", metavar="LO:HI",
                   help="modes taken from the style; 'LO:' = to the top (default 100:3000)")
    g.add_argument("--ramp", type=float, default=0.0, metavar="W",
                   help="raised-cosine transition width in modes at each band edge (0)")
    g.add_argument("--gain", type=float, default=1.0, metavar="G",
                   help="style gain; > 1 exaggerates the style (1)")
    g.add_argument("--content-gain", type=float, default=1.0, metavar="G",
                   help="content gain (1)")


def _add_fit_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fit", choices=("auto", "never"), default="auto",
                   help="a style of another connectivity: auto = fit the content's / first "
                   "prototype's connectivity onto it first (lineup fit); never = refuse")


def _add_cache_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cache", default=None, metavar="DIR|URL",
                   help="basis cache location (default $LINEUP_CACHE_DIR or ~/.cache/lineup)")
    p.add_argument("--no-cache", action="store_true", help="neither read nor write bases")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars or messages")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The argument parser.

    ``command`` is the subcommand about to run: only the service / neural command
    named there gets its real options (importing its package); the others appear in
    ``--help`` without importing anything.
    """
    from .spectral.mixing import METHODS  # lazy: `lineup --help` and light commands stay fast

    parser = argparse.ArgumentParser(
        prog="lineup",
        description="Design line-ups by mesh style transfer (spectral mixing, MeshNet).",
        epilog="Meshes: .obj .ply .off .stl .glb .gltf, or a built-in car name "
               "(compact sedan suv sport van | gt rally luxury offroad). See docs/cli.md.",
    )
    parser.add_argument("--version", action="version", version=f"lineup {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser("basis", help="compute (and cache) a Laplacian eigenbasis",
                       description="Solve L e = lambda M e for the K lowest modes of MESH "
                       "and print a JSON summary; -o writes the basis (.npz, float32 "
                       "eigenvectors).")
    p.add_argument("mesh", help="mesh file or built-in car name")
    p.add_argument("-k", type=int, default=100, help="number of modes (100)")
    p.add_argument("--laplacian", choices=("cotangent", "combinatorial", "robust"),
                   default="cotangent")
    p.add_argument("--mass", choices=("voronoi", "barycentric"), default="voronoi")
    p.add_argument("--solver", choices=("auto", "eigsh", "dense"), default="auto")
    p.add_argument("-o", "--out", type=Path, default=None, help="write the basis (.npz)")
    _add_cache_options(p)
    p.set_defaults(func=cmd_basis)

    p = sub.add_parser("mix", help="mix the content of one mesh with the style of another",
                       description="V_mix = E_c W_c C_c + E_s W_s C_s. OUT's format comes "
                       "from its extension (.obj .ply .off .glb .stl); vertex order is the "
                       "content's.")
    p.add_argument("content", help="content mesh (file or built-in car)")
    p.add_argument("style", help="style mesh (same topology)")
    p.add_argument("-o", "--out", type=Path, required=True, help="output mesh file")
    _add_band_options(p)
    p.add_argument("--method", choices=METHODS, default="spectral",
                   help="spectral: each mesh's own basis (the paper); spectral-shared: the "
                   "content's; spectral-combinatorial: the family-wide graph basis; mean: "
                   "the vertex average")
    p.add_argument("--basis", choices=tuple(METHOD_OF_BASIS), default=None,
                   help="deprecated: --method spectral|spectral-shared|spectral-combinatorial")
    _add_solver_options(p)
    _add_fit_option(p)
    add_cad_options(p)
    _add_cache_options(p)
    p.set_defaults(func=cmd_mix)

    p = sub.add_parser("lineup", help="apply one style to a family of prototypes -> GLB",
                       description="One style mesh on N prototypes (the built-in family when "
                       "none are named), written as one GLB with a named node per member.")
    p.add_argument("style", help="style mesh (file or built-in car)")
    p.add_argument("prototypes", nargs="*", help="prototype meshes (default: built-in family)")
    p.add_argument("-o", "--out", type=Path, required=True, help="output .glb")
    _add_band_options(p)
    p.add_argument("--method", choices=METHODS, default="spectral")
    _add_solver_options(p)
    p.add_argument("--colors", action="store_true",
                   help="per-vertex colours of the displacement from each prototype")
    p.add_argument("--spacing", type=float, default=0.25,
                   help="gap between members, fraction of their median width (0.25)")
    p.add_argument("--png", type=Path, default=None, help="also render a PNG")
    p.add_argument("--export-dir", type=Path, default=None,
                   help="also write each member alone into this folder")
    p.add_argument("--export-format", choices=("obj", "ply", "off", "glb"), default="obj")
    _add_fit_option(p)
    add_cad_options(p)
    _add_cache_options(p)
    p.set_defaults(func=cmd_lineup)

    p = sub.add_parser("demo", help="the built-in line-up: GLB + PNG renders",
                       description="Apply a built-in style car to the five built-in "
                       "prototypes; writes DIR/lineup.glb, DIR/lineup.png, "
                       "DIR/lineup-displacement.png and DIR/prototypes.png.")
    p.add_argument("-o", "--out", type=Path, default=Path("lineup-demo"),
                   help="output folder (./lineup-demo)")
    p.add_argument("--style", default="gt", help="built-in style car (gt rally luxury offroad)")
    _add_band_options(p)
    p.add_argument("--method", choices=METHODS, default="spectral")
    _add_solver_options(p)
    p.add_argument("--colors", action="store_true", help="displacement colours in the GLB")
    _add_cache_options(p)
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("cars", help="export the built-in car family",
                       description="Write the five prototypes and the style cars (one "
                       "shared topology) as mesh files.")
    p.add_argument("-o", "--out", type=Path, required=True, help="output folder")
    p.add_argument("--format", choices=("obj", "ply", "off", "glb", "stl"), default="obj")
    p.add_argument("--prototypes-only", action="store_true")
    p.add_argument("--render", action="store_true", help="also write cars.png")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_cars)

    from .fit.cli import add_parser as add_fit_parser  # lazy: keeps `lineup --help` fast

    add_fit_parser(sub, load=load_input_mesh, bar=progress_bar)
    _add_service_commands(sub, command)
    _add_neural_commands(sub, command in NEURAL_COMMANDS)
    return parser


#: ``command: (module, add-arguments function, run function, help)``: the service and
#: worker packages own their options; their modules are imported only when one of
#: these commands runs (they pull in pydantic-settings, uvicorn, celery).
SERVICE_COMMANDS: dict[str, tuple[str, str, str, str]] = {
    "api": ("service.cli", "add_api_arguments", "run_api", "run the HTTP API (uvicorn)"),
    "worker": ("worker.cli", "add_worker_arguments", "run_worker", "run a Celery worker"),
    "serve": ("service.cli", "add_serve_arguments", "run_serve",
              "API + workers + embedded Redis in one command"),
}


def _add_service_commands(sub: argparse._SubParsersAction, command: str | None) -> None:
    for name, (module, add_fn, run_fn, text) in SERVICE_COMMANDS.items():
        if name != command:  # listed in --help, never parsed: no import
            sub.add_parser(name, help=text, add_help=False)
            continue
        p = sub.add_parser(name, help=text, description=f"{text} ({module}:{run_fn}).")
        try:
            mod = importlib.import_module(module)
            getattr(mod, add_fn)(p)
        except (ImportError, AttributeError):
            # keep parsing whatever was given; the command itself reports the problem
            p.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
        p.set_defaults(func=_delegate(f"{module}:{run_fn}",
                                      "web service" if name != "worker" else "worker package"))


#: Subcommands that lineup.neural.cli registers (its add_parser imports torch: ~3-6 s).
NEURAL_COMMANDS = {
    "stylize": "neural style transfer with MeshNet features (needs torch)",
    "train-meshnet": "train the MeshNet feature extractor (needs torch)",
}


def _add_neural_commands(sub: argparse._SubParsersAction, full: bool) -> None:
    """Register the neural commands: for real when one of them runs, else as entries
    in the command list only, so ``lineup mix ...`` does not pay for importing torch."""
    if full:
        try:
            from .neural.cli import add_parser  # lazy: torch (~3-6 s), only for neural commands
        except ImportError as exc:  # neural package absent: say so when it is asked for
            for name in NEURAL_COMMANDS:
                p = sub.add_parser(name, help=NEURAL_COMMANDS[name])
                p.set_defaults(func=_unavailable(name, exc))
            return
        add_parser(sub)
        return
    for name, text in NEURAL_COMMANDS.items():
        sub.add_parser(name, help=text, add_help=False)


def _unavailable(name: str, exc: Exception) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        print(f"lineup: error: `lineup {name}` is not available: {exc}", file=sys.stderr)
        return EXIT_USAGE

    return run


def _command_of(argv: Sequence[str]) -> str | None:
    """The first positional token (the subcommand), skipping global options."""
    for tok in argv:
        if not tok.startswith("-"):
            return tok
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``lineup`` console script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(_command_of(argv))
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except LineupInputError as exc:
        print(f"lineup: error: {exc.detail} [{exc.code}]", file=sys.stderr)
        return EXIT_USAGE
    except FileNotFoundError as exc:
        print(f"lineup: error: {exc.strerror}: {exc.filename}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        print(f"lineup: error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        print("lineup: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
