"""``lineup fit`` and the ``--fit auto|never`` stage of ``lineup mix`` / ``lineup lineup``.

Kept out of :mod:`lineup.cli` so that the main CLI only registers the command and
calls :func:`fit_style_if_needed`. It hands in its mesh loader and progress bar
(``load``, ``bar``) rather than being imported back: no ``lineup.cli`` <->
``lineup.fit.cli`` import cycle. :func:`read_prototype_set` is the one reading of
``--prototype-set DIR|builtin`` (``lineup fit`` and ``lineup lineup``).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

from ..errors import LineupInputError
from ..flags import add_renamed
from ..mesh import Mesh

FIT_MODES = ("auto", "never")
#: ``lineup fit`` reads inputs up to 2.5M vertices (a fit decimates a copy; the default
#: caps of :class:`lineup.meshio.MeshLimits` are the spectral engine's)
FIT_LIMITS = {"max_vertices": 2_500_000, "max_faces": 5_000_000}


def read_prototype_set(spec: str) -> dict[str, Mesh]:
    """``--prototype-set``: ``builtin`` -> the built-in prototypes; a folder -> its
    meshes (name -> mesh, names from the file stems made unique)."""
    from .. import cars
    from ..meshio import READ_FORMATS, load_mesh
    from ..naming import unique_names

    if spec == "builtin":
        return cars.prototype_family()
    folder = Path(spec)
    if not folder.is_dir():
        raise LineupInputError(f"--prototype-set {spec!r} is neither 'builtin' nor a folder",
                               code="not-found")
    meshes = [load_mesh(p) for p in sorted(folder.iterdir())
              if p.suffix.lower().lstrip(".") in READ_FORMATS]
    if not meshes:
        raise LineupInputError(f"no mesh file in {folder}", code="not-found")
    return dict(zip(unique_names([m.name for m in meshes]), meshes, strict=True))


def prototype_set(spec: str | None, template: Mesh) -> list[Mesh]:
    """The fit's prior: the meshes of :func:`read_prototype_set` of the template's
    connectivity; None -> the built-in set when the template is a built-in car."""
    from .. import cars

    if spec is None:
        return list(cars.prototype_family().values()) \
            if template.topology_id == cars.CAR_TOPOLOGY_ID else []
    same = [m for m in read_prototype_set(spec).values()
            if m.topology_id == template.topology_id]
    if not same:
        raise LineupInputError(f"no mesh in {spec} has the template's connectivity "
                               f"({template.topology_id})", code="topology-mismatch")
    return same


Bar = Callable[[str, bool], Any]  # lineup.cli.progress_bar: (desc, quiet) -> context


def run_fit(style: Mesh, template: Mesh, prototypes: list[Mesh], params: dict[str, Any],
            quiet: bool, bar: Bar) -> Any:
    """:func:`lineup.fit.fit_mesh` under a progress bar."""
    from . import fit_mesh

    with bar(f"fit {style.name} -> {template.name}", quiet) as cb:
        result = fit_mesh(style, template, prototypes, params, progress=cb)
    if not quiet and result.report.repair:
        print(f"{style.name}: {result.report.repair['summary']}", file=sys.stderr)
    if not quiet and result.report.interior.get("interior_faces"):
        print(f"{style.name}: {result.report.interior['summary']}", file=sys.stderr)
    if not quiet and result.report.extended_vertices:
        print(f"{style.name}: {result.report.extended_vertices} template vertices had no "
              f"input near them ({result.report.unsupported_share:.0%} of the surface: a "
              "missing part?): placed by extending their surroundings' deformation",
              file=sys.stderr)
    from .noise import NOISE_WARN

    if not quiet and result.report.input_noise > NOISE_WARN:
        print(f"{style.name}: noisy, {result.report.input_noise:.2%} of the diagonal along "
              f"the normals (a scan?): above {NOISE_WARN:.1%} the fit's correspondence is "
              "less exact (docs/fit.md)"
              + ("; fitted to a copy smoothed along the normals"
                 if result.report.input_denoised else ""), file=sys.stderr)
    return result


def fit_style_if_needed(style: Mesh, template: Mesh, prototypes: list[Mesh],
                        mode: str, quiet: bool, bar: Bar) -> Mesh:
    """The style itself when it shares the template's connectivity; else (``auto``) the
    template fitted onto it. ``never`` leaves it to the mixer's topology-mismatch."""
    if mode == "never" or style.topology_id == template.topology_id:
        return style
    result = run_fit(style, template, prototypes, {}, quiet, bar)
    rep = result.report
    if not quiet:
        print(f"fitted {style.name} onto {template.name}'s connectivity: chamfer "
              f"{rep.chamfer:.3%}, hausdorff {rep.hausdorff:.2%} of the diagonal, "
              f"{rep.seconds['total']:.1f} s", file=sys.stderr)
    return result.mesh.with_vertices(result.mesh.vertices, name=style.name)


def cmd_fit(args: argparse.Namespace, *, load: Callable[[str], Mesh], bar: Bar) -> int:
    from ..inputs import cad_params, cli_limits
    from ..meshio import load_mesh, save_mesh
    from .landmarks import load_landmarks

    path = Path(args.mesh)
    mesh = load_mesh(path, limits=cli_limits(args, **FIT_LIMITS), cad=cad_params(args)) \
        if path.is_file() else load(args.mesh)
    if args.template is None:  # the set's first member, as the API's fit does
        members = read_prototype_set(args.prototype_set or "builtin")
        template = next(iter(members.values()))
        prototypes = [m for m in members.values() if m.topology_id == template.topology_id]
    else:
        template = load(args.template)
        prototypes = prototype_set(args.prototype_set, template)
    params: dict[str, Any] = {"up_axis": args.up_axis, "forward_axis": args.forward_axis,
                              "unit": args.unit, "check_quality": not args.no_check}
    if args.landmarks:
        params["landmarks"] = load_landmarks(args.landmarks, template.n_vertices)
    result = run_fit(mesh, template, prototypes, params, args.quiet, bar)
    save_mesh(result.mesh, args.out)
    report = result.report.to_dict()
    if args.report:
        args.report.parent.mkdir(parents=True, exist_ok=True)
        args.report.write_text(json.dumps(report, indent=2))
    cad = {"cad": mesh.metadata["cad"]} if mesh.metadata.get("cad") else {}
    print(json.dumps({"out": str(args.out), "template": template.name,
                      "prototypes": len(prototypes), **report, **cad}, indent=2))
    return 0


def add_parser(sub: argparse._SubParsersAction, *, load: Callable[[str], Mesh],
               bar: Bar) -> None:
    p = sub.add_parser(
        "fit", help="fit a family's connectivity onto a car of any mesh",
        description="Write MESH re-meshed with TEMPLATE's connectivity (same faces, same "
        "vertex order) in the template's frame, and print the quality report. A fit "
        "that is clearly bad (not a car) fails with fit-quality-too-low. See docs/fit.md.")
    p.add_argument("mesh", help="the user's car (any mesh file, or STEP / IGES)")
    p.add_argument("-o", "--out", type=Path, required=True, help="output mesh file")
    p.add_argument("--template", default=None,
                   help="template mesh file or built-in car name (default: the prototype "
                        "set's first member, compact for builtin -- as the API's fit)")
    p.add_argument("--prototype-set", default=None, metavar="DIR|builtin",
                   help="the prior: a folder of meshes with the template's connectivity, or "
                   "'builtin' (default: builtin for a built-in template, else none)")
    axes = ("auto", "x", "y", "z", "-x", "-y", "-z")
    add_renamed(p, "--up-axis", "--up", choices=axes, default="auto",
                help="the input's up axis")
    add_renamed(p, "--forward-axis", "--forward", choices=axes, default="auto",
                help="the input's front axis")
    p.add_argument("--unit", choices=("auto", "m", "dm", "cm", "mm", "inch"), default="auto")
    p.add_argument("--landmarks", type=Path, default=None,
                   help='JSON {"<template vertex>": [x, y, z], ...} in the input\'s coordinates')
    p.add_argument("--report", type=Path, default=None, help="also write the report as JSON")
    p.add_argument("--no-check", action="store_true",
                   help="write the result even when the quality check fails")
    p.add_argument("-q", "--quiet", action="store_true")
    from ..inputs import add_cad_options  # lazy: like the rest of this module's imports

    add_cad_options(p)
    p.set_defaults(func=partial(cmd_fit, load=load, bar=bar))
