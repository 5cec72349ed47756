"""What the CLI commands accept as a mesh: a file, or the name of a built-in car.

A STEP or IGES file is tessellated on the way in (:mod:`lineup.cad`) under the
``--cad-*`` options that :func:`add_cad_options` gives a command.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .cad import DEFAULT_ANGULAR_TOLERANCE, DEFAULT_CAD, DEFAULT_RELATIVE_TOLERANCE, CadParams
from .errors import MeshError
from .mesh import Mesh
from .meshio import DEFAULT_LIMITS, MeshLimits, load_mesh, repair_mesh


def cli_limits(args: argparse.Namespace | None = None, **caps: int) -> MeshLimits:
    """The CLI's :class:`MeshLimits`: STEP / IGES always tessellated in the memory-capped
    child (``--cad-max-memory``), mesh files parsed in-process; ``caps`` override the
    vertex and face caps."""
    mib = getattr(args, "cad_max_memory", None) or DEFAULT_LIMITS.parse_memory_bytes // 2**20
    return MeshLimits(isolate_cad=True, parse_memory_bytes=int(mib) * 2**20, **caps)


def load_input_mesh(spec: str, cad: CadParams = DEFAULT_CAD,
                    limits: MeshLimits | None = None) -> Mesh:
    """A mesh file, or the name of a built-in car when no such file exists; files are
    read under ``limits`` (default :func:`cli_limits`)."""
    path = Path(spec)
    if path.exists() or path.suffix:
        return load_mesh(path, cad=cad, limits=limits or cli_limits())
    # only for a name: lineup.cars pulls in scipy.interpolate and builds the template
    # faces at import (~0.4-2 s of a CLI run that reads files)
    from . import cars

    if spec in cars.PROTOTYPE_NAMES + cars.STYLE_NAMES:
        return cars.car(spec)
    raise MeshError(
        f"{spec!r} is neither a mesh file nor a built-in car "
        f"({', '.join(cars.PROTOTYPE_NAMES + cars.STYLE_NAMES)})",
        code="not-found",
    )


def add_cad_options(p: argparse.ArgumentParser) -> None:
    """``--cad-tolerance``, ``--cad-relative-tolerance``, ``--cad-angular-tolerance``."""
    g = p.add_argument_group("STEP / IGES inputs (tessellated with OpenCASCADE)")
    g.add_argument(
        "--cad-tolerance",
        type=float,
        default=None,
        metavar="MM",
        help="chordal tolerance: largest distance of a triangle from the surface, "
        "in mm (default: --cad-relative-tolerance x the bounding-box diagonal)",
    )
    g.add_argument(
        "--cad-relative-tolerance",
        type=float,
        default=DEFAULT_RELATIVE_TOLERANCE,
        metavar="F",
        help="chordal tolerance as a fraction of the bounding-box "
        f"diagonal ({DEFAULT_RELATIVE_TOLERANCE:g})",
    )
    g.add_argument(
        "--cad-angular-tolerance",
        type=float,
        default=DEFAULT_ANGULAR_TOLERANCE,
        metavar="RAD",
        help="largest angle between the normals along a triangle "
        f"edge, radians ({DEFAULT_ANGULAR_TOLERANCE:g})",
    )
    g.add_argument(
        "--cad-max-memory",
        type=int,
        default=DEFAULT_LIMITS.parse_memory_bytes // 2**20,
        metavar="MIB",
        help="memory the tessellation may use (it runs in a capped child process; "
        f"past it: mesh-too-complex) ({DEFAULT_LIMITS.parse_memory_bytes // 2**20})",
    )


def cad_params(args: argparse.Namespace) -> CadParams:
    """The :class:`CadParams` of a command's ``--cad-*`` options (defaults without them)."""
    return CadParams(
        tolerance=getattr(args, "cad_tolerance", None),
        relative_tolerance=getattr(args, "cad_relative_tolerance", DEFAULT_RELATIVE_TOLERANCE),
        angular_tolerance=getattr(args, "cad_angular_tolerance", DEFAULT_ANGULAR_TOLERANCE),
    )


def cad_summary(mesh: Mesh) -> str | None:
    """One line about a tessellated CAD input, None for a mesh file."""
    rep = mesh.metadata.get("cad")
    if not rep:
        return None
    return (
        f"tessellated {mesh.name} ({rep['format'].upper()}, {rep['solids']} solids, "
        f"{rep['faces']} faces, file unit {rep['file_unit'] or '?'} -> mm): "
        f"{rep['triangles']} triangles, {rep['vertices']} vertices at "
        f"{rep['chordal_tolerance']:.3g} mm / {rep['angular_tolerance']:g} rad"
    )


def repair_note(mesh: Mesh) -> str | None:
    """One line about an input with something to repair (None when it is clean): what
    :func:`lineup.meshio.repair_mesh` finds on the mesh as read; the mesh itself is not
    changed here (a fit or a stylization repairs its input, a mixer uses it as is)."""
    _, rep = repair_mesh(mesh, keep_order=True)
    return f"{mesh.name}: {rep.summary}" if rep.changed else None
