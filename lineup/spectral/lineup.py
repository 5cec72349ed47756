"""One style mesh applied to a family of prototypes: the paper's portfolio (Sec. 3.4).

"Since we only have to calculate the eigenvectors of a potentially unseen new style
source, while we can fall back to our precomputed prototypes for each category, the
computational effort is minimal." Accordingly :func:`style_lineup`

* takes every prototype basis from the :class:`~lineup.spectral.cache.BasisCache`
  (computed once, ever);
* computes the style's basis once per line-up -- and, in the own-basis mode, its
  whole style band ``E_s W_s C_s`` once, because that term of Eq. 12 does not depend
  on the prototype; each member then costs one projection of the prototype.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import BandError, TopologyMismatchError
from ..mesh import LineupMember, Mesh
from ..progress import Progress
from . import multilevel
from .basis import Basis, scaled_progress
from .mixing import (
    AUTO_TOLERANCE,
    METHODS,
    ROUTES,
    Method,
    Route,
    band_part,
    fast_split,
    get_basis,
    keep_unreferenced,
    mean_mesh,
    relative_info,
    spectrum_size,
    style_term,
)
from .weights import MixWeights

if TYPE_CHECKING:
    from .cache import BasisCache



def check_family(style: Mesh, prototypes: Mapping[str, Mesh]) -> None:
    """Raise :class:`TopologyMismatchError` naming both topology ids on a mismatch."""
    for name, proto in prototypes.items():
        if proto.topology_id != style.topology_id:
            raise TopologyMismatchError(
                f"prototype {name!r} has topology {proto.topology_id} but the style "
                f"{style.name!r} has topology {style.topology_id}: a line-up needs meshes "
                "with identical connectivity (same faces, same vertex order)",
                prototype=name,
                prototype_topology=proto.topology_id,
                style_topology=style.topology_id,
            )


def style_lineup(
    style: Mesh,
    prototypes: Mapping[str, Mesh],
    weights: MixWeights | dict | None = None,
    *,
    method: Method = "spectral",
    solver: Route = "auto",
    cache: BasisCache | None = None,
    progress: Progress | None = None,
    laplacian: str = "cotangent",
    mass: str = "voronoi",
    degree: int | None = None,
    tolerance: float = AUTO_TOLERANCE,
) -> list[Any]:
    """Transfer the style of ``style`` to every prototype.

    Parameters
    ----------
    style
        The (possibly unseen) style mesh.
    prototypes
        ``{name: mesh}``, all with the style's connectivity.
    weights
        :class:`MixWeights`; default: the paper's content ``[0, 100)`` / style
        ``[100, 3000)``.
    method
        ``spectral`` (own bases, the paper), ``spectral-shared`` (style projected onto
        each prototype's basis), ``spectral-combinatorial`` (the family-wide graph
        basis) or ``mean`` (the paper's baseline: vertex average).
    solver
        ``auto`` (default: the fast route when its a-posteriori estimate of the
        area-RMS deviation from the exact route is ``<= tolerance`` of the smallest
        prototype diagonal, else exact), ``exact`` or ``fast`` (Chebyshev filter for
        the style band's upper cut).
    cache
        Where prototype (and style) bases live; without one, everything is solved.
    progress
        ``progress(fraction, stage)``.
    tolerance
        See ``solver``.

    Returns
    -------
    list[LineupMember]
        One member per prototype, in the mapping's order; ``extras`` carries the
        method, solver, the route taken with its ``error_estimate`` (relative to the
        member's diagonal), weights and the source ids.
    """
    if method not in METHODS:
        raise BandError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if solver not in ROUTES:
        raise BandError(f"solver must be auto, exact or fast, got {solver!r}")
    if not prototypes:
        raise BandError("a line-up needs at least one prototype", code="no-prototypes")
    check_family(style, prototypes)
    w = MixWeights.parse(weights)
    Member = LineupMember
    n_modes = spectrum_size(style)
    coarse_ok = solver != "exact" and method != "mean"
    level = multilevel.level_for(style, w, n_modes, cache) if coarse_ok else None
    if level is not None:
        return _lineup_on_level(level, style, prototypes, w, Member, method=method,
                                solver=solver, cache=cache, progress=progress,
                                laplacian=laplacian, mass=mass, degree=degree,
                                tolerance=tolerance)
    wc, ws = w.content(n_modes), w.style(n_modes)
    split = fast_split(w, n_modes) if solver != "exact" else None
    k_first = split[0] if split else ws.k
    lap = "combinatorial" if method == "spectral-combinatorial" else laplacian
    total = len(prototypes) + 1
    tol_abs = tolerance * min(p.diagonal for p in prototypes.values())
    opts = {"solver": solver, "tolerance_abs": tol_abs, "laplacian": lap, "mass": mass,
            "degree": degree, "cache": cache}

    def stage(i: float, s: str) -> None:
        if progress:
            progress(min(1.0, i / total), s)

    def within(i: float, j: float, prefix: str) -> Progress | None:
        """The eigensolve of a step reports inside that step's share of the job."""
        return scaled_progress(progress, min(1.0, i / total), min(1.0, j / total), prefix)

    def bases_of(mesh: Mesh, report: Progress | None = None) -> Callable[[int], Basis]:
        return lambda k: get_basis(mesh, k, laplacian=lap, mass=mass, cache=cache,
                                   progress=report)

    style_part = None
    info: dict[str, Any] = {"route": "mean"} if method == "mean" else {}
    sb = None
    if method in ("spectral", "spectral-combinatorial"):
        stage(0, f"style basis ({style.name})")
        report = within(0, 1, f"style basis ({style.name}): ")
        if method == "spectral":
            style_bases = bases_of(style, report)
        else:
            sb = get_basis(style, max(wc.k, k_first), laplacian=lap, mass=mass, cache=cache,
                           progress=report)
            style_bases = _grow(sb, bases_of(style, report))
        style_part, info = style_term(style, style_bases, style, w, n_modes, **opts)  # type: ignore[arg-type]
    extras_common = {
        "method": method,
        "solver": solver,
        "laplacian": lap,
        "weights": w.summary(),
        "style": {"name": style.name, "geometry_hash": style.geometry_hash},
        "topology_id": style.topology_id,
    }
    members = []
    for i, (name, proto) in enumerate(prototypes.items(), start=1):
        stage(i, f"mixing {name}")  # step i of `total`: [i, i + 1) / total
        Vp = proto.vertices
        part_info = info
        if method == "mean":
            V = mean_mesh(proto, style)
        else:
            if method == "spectral-combinatorial":
                cb = sb  # identical across the family: connectivity only
            else:
                kc = wc.k if method == "spectral" else max(wc.k, k_first)
                cb = get_basis(proto, kc, laplacian=lap, mass=mass, cache=cache,
                               progress=within(i, i + 0.9, f"basis {name}: "))
            assert cb is not None
            if method == "spectral-shared":
                part, part_info = style_term(
                    style, _grow(cb, bases_of(proto)), proto, w, n_modes, **opts  # type: ignore[arg-type]
                )
            else:
                part = style_part
            V = keep_unreferenced(band_part(cb, Vp, wc) + part, cb, np.asarray(Vp))
        mesh = proto.with_vertices(V, name=f"{name}-{style.name}")
        extras = dict(extras_common)
        extras.update(_route_extras(part_info, proto.diagonal))
        extras["prototype"] = {"name": name, "geometry_hash": proto.geometry_hash}
        members.append(Member(name=name, mesh=mesh, source_mesh=proto, extras=extras))
    stage(total, "line-up done")
    return members


def prepare_prototypes(
    prototypes: Mapping[str, Mesh],
    weights: MixWeights | dict | None = None,
    *,
    method: Method = "spectral",
    cache: BasisCache | None = None,
    laplacian: str = "cotangent",
    mass: str = "voronoi",
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Compute and cache every prototype basis a later :func:`style_lineup` reads.

    The content band's modes of each prototype (``spectral``), or the modes the
    shared style term starts from (``spectral-shared``), on the coarse level a large
    family is mixed on (:mod:`.multilevel`); with a cache it also calibrates the fast
    route's degree on the family. Returns ``{"k", "level_vertices", "degree"}``.
    """
    if not prototypes:
        raise BandError("a prototype set needs at least one prototype", code="no-prototypes")
    w = MixWeights.parse(weights)
    first = next(iter(prototypes.values()))
    check_family(first, prototypes)
    level = (multilevel.level_for(first, w, spectrum_size(first), cache) if method != "mean"
             else None)
    if method in ("mean", "spectral-combinatorial"):
        return {"k": 0, "level_vertices": level.coarse.n_vertices if level else first.n_vertices}
    ref = level.restrict(first) if level else first
    n_modes = spectrum_size(ref)
    k = w.content(n_modes).k
    if method == "spectral-shared":
        split = fast_split(w, n_modes)
        k = max(k, split[0] if split else w.style(n_modes).k)
    for i, (name, proto) in enumerate(prototypes.items()):
        if progress:
            progress(i / len(prototypes), f"basis of {name}")
        mesh = level.restrict(proto) if level else proto
        get_basis(mesh, k, laplacian=laplacian, mass=mass, cache=cache)
    degree = None
    if cache is not None and fast_split(w, n_modes) is not None:
        # calibrate the fast route once on the family (a prototype standing in for a
        # style): its filter parameters and the degree its estimate needed are cached
        # per topology, so a new style starts at that degree instead of climbing
        if progress:
            progress(0.9, "calibrating the fast route")
        _, info = style_term(
            ref, bases_of_mesh(ref, laplacian, mass, cache), ref, w, n_modes,
            solver="auto", tolerance_abs=AUTO_TOLERANCE * ref.diagonal, laplacian=laplacian,
            mass=mass, degree=None, cache=cache,
        )
        degree = info.get("degree")
    if progress:
        progress(1.0, "prototype bases ready")
    return {"k": k, "level_vertices": ref.n_vertices, "degree": degree}


def bases_of_mesh(
    mesh: Mesh, laplacian: str, mass: str, cache: BasisCache | None
) -> Callable[[int], Basis]:
    """``k -> the first k modes of mesh`` (from the cache when given)."""
    return lambda k: get_basis(mesh, k, laplacian=laplacian, mass=mass, cache=cache)


def _lineup_on_level(
    level: multilevel.Level,
    style: Mesh,
    prototypes: Mapping[str, Mesh],
    w: MixWeights,
    Member: type,
    **kwargs: Any,
) -> list[Any]:
    """The line-up of the coarse level, prolongated to the fine meshes (see multilevel)."""
    coarse = style_lineup(
        level.restrict(style),
        {name: level.restrict(p) for name, p in prototypes.items()},
        w,
        **kwargs,
    )
    members = []
    for (name, proto), cm in zip(prototypes.items(), coarse, strict=True):
        V = level.prolongate(cm.mesh.vertices)
        extras = dict(cm.extras)
        extras["style"] = {"name": style.name, "geometry_hash": style.geometry_hash}
        extras["prototype"] = {"name": name, "geometry_hash": proto.geometry_hash}
        extras["topology_id"] = style.topology_id
        extras["level"] = level.summary()
        mesh = proto.with_vertices(V, name=f"{name}-{style.name}")
        members.append(Member(name=name, mesh=mesh, source_mesh=proto, extras=extras))
    return members


def _grow(basis: Basis, more: Callable[[int], Basis]) -> Callable[[int], Basis]:
    """``basis`` truncated when it has enough modes, else ``more(k)``."""
    return lambda k: basis.truncated(k) if basis.k >= k else more(k)


def _route_extras(info: dict[str, Any], diagonal: float) -> dict[str, Any]:
    """The JSON-safe route fields of a member's extras (estimate relative to its diagonal)."""
    if not info:
        return {}
    rel = relative_info(info, diagonal)
    keys = ("route", "error_estimate", "tolerance", "degree", "filter", "cut_exact",
            "exact_unavailable",
            "fast_rejected")
    return {k: rel[k] for k in keys if k in rel}
