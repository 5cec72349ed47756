"""``lineup demo`` and ``lineup cars``: the built-in car family."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from ._common import (
    EXIT_OK,
    FORMATS,
    add_band_options,
    add_cache_options,
    add_route_options,
    say,
)
from .spectral import add_method_option, lineup_extras, run_lineup


def cmd_demo(args: argparse.Namespace) -> int:
    from .. import cars  # lazy: `lineup --help` stays fast
    from ..gltf import lineup_to_glb  # lazy: `lineup --help` stays fast

    # lazy: matplotlib (~0.5 s), only when the demo renders
    from ..render import STYLE_PAINT, VIEW_3Q, VIEW_SIDE, RenderItem, render_items

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    style = cars.car(args.style)
    prototypes = cars.prototype_family()
    t0 = time.perf_counter()
    members = run_lineup(style, prototypes, args)
    dt = time.perf_counter() - t0
    glb_path = out / "lineup.glb"
    glb_path.write_bytes(lineup_to_glb(members, extras=lineup_extras(style, args, dt),
                                       displacement_colors=args.colors))
    # the render: style car first, then the family -- paint, side view, and where the
    # style landed (displacement from each prototype)
    items = [RenderItem(style, f"style: {style.name}", paint=STYLE_PAINT)] + [
        RenderItem(m.mesh, m.name, m.source_mesh) for m in members
    ]
    png = out / "lineup.png"
    title = (f"Lineup demo: style '{style.name}' on the built-in prototypes "
             f"({args.method}, route {args.route}, bands {args.content_band} / "
             f"{args.style_band})")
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
        # the route asked for; "route" below is the one the line-up took
        "requested_route": args.route,
        "solver": args.route,  # the old key of requested_route, kept for one release
        "route": members[0].extras.get("route") if members else None,
        "error_estimate": members[0].extras.get("error_estimate") if members else None,
        "seconds": round(dt, 3),
        "files": [str(glb_path), str(png), str(before), str(disp)],
    }
    if not args.quiet:
        print(json.dumps(summary, indent=2))
    return EXIT_OK


def cmd_cars(args: argparse.Namespace) -> int:
    from .. import cars  # lazy: `lineup --help` stays fast
    from ..meshio import save_mesh  # lazy: `lineup --help` stays fast

    out: Path = args.out
    names = list(cars.PROTOTYPE_NAMES) + ([] if args.prototypes_only else
                                          list(cars.STYLE_NAMES))
    paths = [save_mesh(cars.car(n), out / f"{n}.{args.format}") for n in names]
    if args.render:
        from ..render import RenderItem, render_items  # lazy: matplotlib, only for --render

        render_items([RenderItem(cars.car(n), n) for n in names], out / "cars.png")
        paths.append(out / "cars.png")
    say(args, f"wrote {len(paths)} files to {out} (topology {cars.CAR_TOPOLOGY_ID}, "
              f"{cars.N_VERTICES} vertices each)")
    return EXIT_OK


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``demo`` and ``cars``."""
    p = sub.add_parser("demo", help="the built-in line-up: GLB + PNG renders",
                       description="Apply a built-in style car to the five built-in "
                       "prototypes; writes DIR/lineup.glb, DIR/lineup.png, "
                       "DIR/lineup-displacement.png and DIR/prototypes.png.")
    p.add_argument("-o", "--out", type=Path, default=Path("lineup-demo"),
                   help="output folder (./lineup-demo)")
    p.add_argument("--style", default="gt", help="built-in style car (gt rally luxury offroad)")
    add_band_options(p)
    add_method_option(p)
    add_route_options(p)
    p.add_argument("--colors", action="store_true", help="displacement colours in the GLB")
    add_cache_options(p)
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("cars", help="export the built-in car family",
                       description="Write the five prototypes and the style cars (one "
                       "shared topology) as mesh files.")
    p.add_argument("-o", "--out", type=Path, required=True, help="output folder")
    p.add_argument("--format", choices=FORMATS, default="obj")
    p.add_argument("--prototypes-only", action="store_true")
    p.add_argument("--render", action="store_true", help="also write cars.png")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_cars)
