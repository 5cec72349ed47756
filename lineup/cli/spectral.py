"""``lineup basis``, ``lineup mix`` and ``lineup lineup``: the spectral commands."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .. import __version__
from ..errors import LineupInputError
from ..flags import add_renamed
from ..inputs import add_cad_options, load_input_mesh
from ..naming import unique_names
from ._common import (
    EXIT_OK,
    FORMATS,
    add_band_options,
    add_cache_options,
    add_fit_option,
    add_route_options,
    load,
    open_cache,
    progress_bar,
    route_text,
    say,
    weights_from_args,
)

#: ``--basis`` of ``lineup mix`` (deprecated) -> the ``--method`` it stands for
METHOD_OF_BASIS = {"own": "spectral", "shared": "spectral-shared",
                   "combinatorial": "spectral-combinatorial"}


# --------------------------------------------------------------------------- basis


def cmd_basis(args: argparse.Namespace) -> int:
    from ..spectral.basis import compute_basis  # lazy: `lineup --help` stays fast
    from ..spectral.cache import encode_basis_npz  # lazy: `lineup --help` stays fast

    mesh = load_input_mesh(args.mesh)
    cache = open_cache(args)
    t0 = time.perf_counter()
    with progress_bar(f"basis {mesh.name}", args.quiet) as cb:
        if cache is not None and args.eigensolver == "auto":
            basis = cache.get_or_compute(mesh, args.k, args.laplacian, args.mass, progress=cb)
        else:
            basis = compute_basis(mesh, args.k, laplacian=args.laplacian, mass=args.mass,
                                  eigensolver=args.eigensolver, progress=cb)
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
        "eigensolver": basis.eigensolver or "cache",
        # the old key, kept for one release (docs/glossary.md: eigensolver)
        "solver": basis.eigensolver or "cache",
        "seconds": round(dt, 3),
        "cache": None if cache is None else cache.stats(),
        "eigenvalues_first": [float(x) for x in lam[:6]],
        "eigenvalue_last": float(lam[-1]),
        "out": str(args.out) if args.out else None,
    }
    print(json.dumps(summary, indent=2))
    return EXIT_OK


# --------------------------------------------------------------------------- mix


def mix_method(args: argparse.Namespace) -> str:
    """``--method``, or the method of the deprecated ``--basis`` (with one warning)."""
    if getattr(args, "basis", None) is None:
        return args.method
    method = METHOD_OF_BASIS[args.basis]
    print(f"warning: --basis is deprecated; use --method {method}", file=sys.stderr)
    return method


def cmd_mix(args: argparse.Namespace) -> int:
    from ..fit.cli import fit_style_if_needed  # lazy: `lineup --help` stays fast
    from ..meshio import save_mesh  # lazy: `lineup --help` stays fast
    from ..spectral.mixing import mix  # lazy: `lineup --help` stays fast

    content = load(args, args.content)
    style = fit_style_if_needed(load(args, args.style), content, [content], args.fit,
                                args.quiet, progress_bar)
    weights = weights_from_args(args)
    cache = open_cache(args)
    t0 = time.perf_counter()
    with progress_bar(f"mix {content.name} + {style.name}", args.quiet) as cb:
        V, info = mix(content, style, weights, method=mix_method(args), route=args.route,
                      route_tolerance=args.route_tolerance, cache=cache, progress=cb,
                      return_info=True)
    out = content.with_vertices(V, name=f"{content.name}-{style.name}")
    save_mesh(out, args.out)
    say(args, f"wrote {args.out} ({out.n_vertices} vertices, vertex order of "
              f"{content.name}) in {time.perf_counter() - t0:.2f} s; {route_text(info)}")
    return EXIT_OK


# --------------------------------------------------------------------------- lineup


def run_lineup(style: Any, prototypes: dict[str, Any], args: argparse.Namespace) -> list[Any]:
    """:func:`~lineup.spectral.lineup.style_lineup` under the band and route options."""
    from ..spectral.lineup import style_lineup  # lazy: `lineup --help` stays fast

    weights = weights_from_args(args)
    cache = open_cache(args)
    with progress_bar(f"line-up {style.name}", args.quiet) as cb:
        return style_lineup(style, prototypes, weights, method=args.method,
                            route=args.route, route_tolerance=args.route_tolerance,
                            cache=cache, progress=cb)


def lineup_extras(style: Any, args: argparse.Namespace, seconds: float) -> dict[str, Any]:
    """The scene ``extras`` of a line-up GLB written by the CLI."""
    return {
        "generator": f"lineup {__version__} (cli)",
        "method": args.method,
        "route": args.route,
        # the old key, kept for one release (docs/glossary.md: route)
        "solver": args.route,
        "style": {"name": style.name, "geometry_hash": style.geometry_hash},
        "seconds": round(seconds, 3),
    }


def _export_members(members: Sequence[Any], directory: Path, fmt: str) -> list[Path]:
    from ..meshio import save_mesh  # lazy: `lineup --help` stays fast

    return [save_mesh(m.mesh.with_vertices(m.mesh.vertices, name=m.name),
                      directory / f"{m.name}.{fmt}") for m in members]


def lineup_prototypes(args: argparse.Namespace) -> dict[str, Any]:
    """The prototypes of ``lineup lineup``: the files named, the ``--prototype-set``
    (a folder or ``builtin``), else the built-in family."""
    from ..fit.cli import read_prototype_set  # lazy: `lineup --help` stays fast

    if args.prototypes and args.prototype_set is not None:
        raise LineupInputError("name prototype files or --prototype-set, not both")
    if args.prototypes:
        meshes = [load(args, p) for p in args.prototypes]
        return dict(zip(unique_names([m.name for m in meshes]), meshes, strict=True))
    return read_prototype_set(args.prototype_set or "builtin")


def cmd_lineup(args: argparse.Namespace) -> int:
    from ..exports import export_lineup, scene_format  # lazy: `lineup --help` stays fast
    from ..fit.cli import fit_style_if_needed  # lazy: only line-ups import the fit
    from ..gltf import lineup_to_glb
    from ..surface import wear_materials

    style = load(args, args.style)
    prototypes = lineup_prototypes(args)
    first = next(iter(prototypes.values()))
    style = fit_style_if_needed(style, first, list(prototypes.values()), args.fit, args.quiet,
                                progress_bar)
    t0 = time.perf_counter()
    members = wear_materials(run_lineup(style, prototypes, args), style, args.materials)
    dt = time.perf_counter() - t0
    fmt = scene_format(args.out.suffix) or "glb"
    if fmt == "glb":
        data = lineup_to_glb(members, extras=lineup_extras(style, args, dt),
                             displacement_colors=args.colors, spacing=args.spacing)
    else:  # .usdz / .usd / .step: members, names, layout and materials (lineup.exports)
        data = export_lineup(members, fmt, spacing=args.spacing)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_bytes(data)
    say(args, f"wrote {args.out}: {len(members)} members "
              f"({', '.join(m.name for m in members)}) in {dt:.2f} s")
    if members and "route" in members[0].extras:
        say(args, f"style term: {route_text(members[0].extras)}")
    if args.export_dir:
        paths = _export_members(members, args.export_dir, args.format)
        say(args, f"wrote {len(paths)} member files to {args.export_dir}")
    if args.png:
        from ..render import render_lineup  # lazy: matplotlib (~0.5 s), only for --png

        render_lineup(members, args.png, style=style, displacement_colors=args.colors)
        say(args, f"wrote {args.png}")
    return EXIT_OK


# --------------------------------------------------------------------------- parsers


def add_method_option(p: argparse.ArgumentParser, **kwargs: Any) -> None:
    """``--method`` (spectral, spectral-shared, spectral-combinatorial, mean)."""
    from ..spectral.mixing import METHODS  # lazy: `lineup --help` stays fast

    p.add_argument("--method", choices=METHODS, default="spectral", **kwargs)


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``basis``, ``mix`` and ``lineup``."""
    p = sub.add_parser("basis", help="compute (and cache) a Laplacian eigenbasis",
                       description="Solve L e = lambda M e for the K lowest modes of MESH "
                       "and print a JSON summary; -o writes the basis (.npz, float32 "
                       "eigenvectors).")
    p.add_argument("mesh", help="mesh file or built-in car name")
    p.add_argument("-k", type=int, default=100, help="number of modes (100)")
    p.add_argument("--laplacian", choices=("cotangent", "combinatorial", "robust"),
                   default="cotangent")
    p.add_argument("--mass", choices=("voronoi", "barycentric"), default="voronoi")
    add_renamed(p, "--eigensolver", "--solver", choices=("auto", "eigsh", "dense"),
                default="auto", help="auto (default): eigsh for small k, one dense solve "
                "for large k; eigsh; dense")
    p.add_argument("-o", "--out", type=Path, default=None, help="write the basis (.npz)")
    add_cache_options(p)
    p.set_defaults(func=cmd_basis)

    p = sub.add_parser("mix", help="mix the content of one mesh with the style of another",
                       description="V_mix = E_c W_c C_c + E_s W_s C_s. OUT's format comes "
                       "from its extension (.obj .ply .off .glb .stl); vertex order is the "
                       "content's.")
    p.add_argument("content", help="content mesh (file or built-in car)")
    p.add_argument("style", help="style mesh (same topology)")
    p.add_argument("-o", "--out", type=Path, required=True, help="output mesh file")
    add_band_options(p)
    add_method_option(p, help="spectral: each mesh's own basis (the paper); "
                      "spectral-shared: the content's; spectral-combinatorial: the "
                      "family-wide graph basis; mean: the vertex average")
    p.add_argument("--basis", choices=tuple(METHOD_OF_BASIS), default=None,
                   help=argparse.SUPPRESS)  # deprecated: --method (mix_method warns)
    add_route_options(p)
    add_fit_option(p)
    add_cad_options(p)
    add_cache_options(p)
    p.set_defaults(func=cmd_mix)

    p = sub.add_parser("lineup", help="apply one style to a family of prototypes -> GLB",
                       description="One style mesh on N prototypes (the built-in family when "
                       "none are named), written as one GLB with a named node per member.")
    p.add_argument("style", help="style mesh (file or built-in car)")
    p.add_argument("prototypes", nargs="*", help="prototype meshes (default: built-in family)")
    p.add_argument("--prototype-set", default=None, metavar="DIR|builtin",
                   help="the prototypes: a folder of meshes of one connectivity, or "
                   "'builtin' (the default when no prototype files are named)")
    p.add_argument("-o", "--out", type=Path, required=True,
                   help="output .glb, or .usdz / .usd / .step (members, names, layout, "
                   "materials)")
    add_band_options(p)
    add_method_option(p)
    add_route_options(p)
    p.add_argument("--materials", choices=("prototype", "style"), default="prototype",
                   help="what the members wear: their prototype's UVs and materials "
                   "(default) or the style car's")
    p.add_argument("--colors", action="store_true",
                   help="per-vertex colours of the displacement from each prototype")
    p.add_argument("--spacing", type=float, default=0.25,
                   help="gap between members, fraction of their median width (0.25)")
    p.add_argument("--png", type=Path, default=None, help="also render a PNG")
    p.add_argument("--export-dir", type=Path, default=None,
                   help="also write each member alone into this folder")
    add_renamed(p, "--format", "--export-format", choices=FORMATS, default="obj",
                help="the format of the --export-dir files (obj)")
    add_fit_option(p)
    add_cad_options(p)
    add_cache_options(p)
    p.set_defaults(func=cmd_lineup)
