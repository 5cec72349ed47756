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
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..deprecation import renamed
from ..errors import BandError, TopologyMismatchError
from ..mesh import LineupMember, Mesh
from ..progress import Progress
from . import multilevel
from .basis import Basis, scaled_progress
from .mixing import (
    AUTO_TOLERANCE,
    METHODS,
    Method,
    Route,
    band_part,
    bases_of_mesh,
    check_route,
    fast_split,
    get_basis,
    keep_unreferenced,
    mean_mesh,
    relative_info,
    spectrum_size,
    style_term,
)
from .weights import MixWeights, Resolved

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
    route: Route = "auto",
    cache: BasisCache | None = None,
    progress: Progress | None = None,
    laplacian: str = "cotangent",
    mass: str = "voronoi",
    degree: int | None = None,
    route_tolerance: float = AUTO_TOLERANCE,
    solver: Route | None = None,
    tolerance: float | None = None,
) -> list[LineupMember]:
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
    route
        ``auto`` (default: the fast route when its a-posteriori estimate of the
        area-RMS deviation from the exact route is ``<= route_tolerance`` of the
        smallest prototype diagonal, else exact), ``exact`` or ``fast`` (Chebyshev
        filter for the style band's upper cut).
    cache
        Where prototype (and style) bases live; without one, everything is solved.
    progress
        ``progress(fraction, stage)``.
    route_tolerance
        See ``route``.
    solver, tolerance
        Deprecated spellings of ``route`` and ``route_tolerance`` (they warn).

    Returns
    -------
    list[LineupMember]
        One member per prototype, in the mapping's order; ``extras`` carries the
        method, the route asked for (``solver``), the route taken with its
        ``error_estimate`` (relative to the member's diagonal), weights and the source
        ids.
    """
    route = renamed("style_lineup", "solver", solver, "route", route, "auto")
    route_tolerance = renamed("style_lineup", "tolerance", tolerance, "route_tolerance",
                              route_tolerance, AUTO_TOLERANCE)
    check_lineup(style, prototypes, method, route)
    w = MixWeights.parse(weights)
    n_modes = spectrum_size(style)
    coarse_ok = route != "exact" and method != "mean"
    level = multilevel.level_for(style, w, n_modes, cache) if coarse_ok else None
    if level is not None:
        return _lineup_on_level(level, style, prototypes, w, method=method, route=route,
                                cache=cache, progress=progress, laplacian=laplacian,
                                mass=mass, degree=degree, route_tolerance=route_tolerance)
    plan = LineupPlan.build(style, w, n_modes, method=method, route=route, cache=cache,
                            laplacian=laplacian, mass=mass, degree=degree,
                            tolerance_abs=route_tolerance
                            * min(p.diagonal for p in prototypes.values()))
    total = len(prototypes) + 1

    def stage(i: float, s: str) -> None:
        if progress:
            progress(min(1.0, i / total), s)

    def within(i: float, j: float, prefix: str) -> Progress | None:
        """The eigensolve of a step reports inside that step's share of the job."""
        return scaled_progress(progress, min(1.0, i / total), min(1.0, j / total), prefix)

    if method in ("spectral", "spectral-combinatorial"):
        stage(0, f"style basis ({style.name})")
    style_part = plan.style_once(within(0, 1, f"style basis ({style.name}): "))
    extras_common = plan.extras()
    members = []
    for i, (name, proto) in enumerate(prototypes.items(), start=1):
        stage(i, f"mixing {name}")  # step i of `total`: [i, i + 1) / total
        V, part_info = plan.mix_member(proto, style_part,
                                       within(i, i + 0.9, f"basis {name}: "))
        members.append(lineup_member(name, proto, style, V,
                                     {**extras_common, **_route_extras(part_info, proto.diagonal)}))
    stage(total, "line-up done")
    return members


def check_lineup(style: Mesh, prototypes: Mapping[str, Mesh], method: str, route: str) -> None:
    """Raise :class:`BandError` on an unknown method or route or no prototypes, and
    :class:`TopologyMismatchError` on a prototype of another connectivity."""
    if method not in METHODS:
        raise BandError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    check_route(route)
    if not prototypes:
        raise BandError("a line-up needs at least one prototype", code="no-prototypes")
    check_family(style, prototypes)


@dataclass(frozen=True)
class StylePart:
    """What a line-up computes of the style once, for every member.

    ``term`` is the style term ``E_s W_s C_s`` of Eq. 12 where it does not depend on
    the prototype (own and combinatorial bases), with its route ``info``; ``basis`` is
    the combinatorial basis, identical across the family (connectivity only).
    """

    term: np.ndarray | None
    info: dict[str, Any]
    basis: Basis | None


@dataclass(frozen=True)
class LineupPlan:
    """The parts of one line-up every member shares: bands, bases' options, the route.

    :meth:`style_once` is the style's share (its basis and, where it does not depend
    on the prototype, the style term), :meth:`mix_member` one prototype's Eq. 12.
    """

    style: Mesh
    weights: MixWeights
    method: Method
    n_modes: int
    laplacian: str
    mass: str
    cache: BasisCache | None
    route: Route
    route_options: dict[str, Any]
    content: Resolved
    k_first: int

    @classmethod
    def build(
        cls,
        style: Mesh,
        w: MixWeights,
        n_modes: int,
        *,
        method: Method,
        route: Route,
        cache: BasisCache | None,
        laplacian: str,
        mass: str,
        degree: int | None,
        tolerance_abs: float,
    ) -> LineupPlan:
        """The plan of a line-up with the style's spectrum of ``n_modes`` modes.

        ``k_first`` is the number of style modes the style term reads first: the fast
        route's exact head where it splits the band, else the whole style band.
        """
        split = fast_split(w, n_modes) if route != "exact" else None
        lap = "combinatorial" if method == "spectral-combinatorial" else laplacian
        options = {"route": route, "tolerance_abs": tolerance_abs, "laplacian": lap,
                   "mass": mass, "degree": degree, "cache": cache}
        return cls(style, w, method, n_modes, lap, mass, cache, route, options,
                   w.content(n_modes), split[0] if split else w.style(n_modes).k)

    def bases_of(self, mesh: Mesh, report: Progress | None = None) -> Callable[[int], Basis]:
        """``k -> the first k modes of mesh`` with this line-up's operator."""
        return bases_of_mesh(mesh, self.laplacian, self.mass, self.cache, report)

    def style_once(self, report: Progress | None) -> StylePart:
        """The style's share of the line-up; ``report`` follows its eigensolve."""
        if self.method == "mean":
            return StylePart(None, {"route": "mean"}, None)
        if self.method == "spectral-shared":
            return StylePart(None, {}, None)  # in each prototype's basis: per member
        style, sb = self.style, None
        if self.method == "spectral":
            style_bases = self.bases_of(style, report)
        else:
            sb = get_basis(style, max(self.content.k, self.k_first), laplacian=self.laplacian,
                           mass=self.mass, cache=self.cache, progress=report)
            style_bases = _grow(sb, self.bases_of(style, report))
        term, info = style_term(style, style_bases, style, self.weights, self.n_modes,
                                **self.route_options)
        return StylePart(term, info, sb)

    def mix_member(
        self, proto: Mesh, style_part: StylePart, report: Progress | None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Eq. 12 for one prototype: its vertices and the route info of its style term.

        ``report`` follows the prototype's eigensolve (a cache miss).
        """
        if self.method == "mean":
            return mean_mesh(proto, self.style), style_part.info
        if self.method == "spectral-combinatorial":
            cb = style_part.basis  # identical across the family: connectivity only
        else:
            kc = self.content.k if self.method == "spectral" else max(self.content.k,
                                                                     self.k_first)
            cb = get_basis(proto, kc, laplacian=self.laplacian, mass=self.mass,
                           cache=self.cache, progress=report)
        assert cb is not None
        part, info = style_part.term, style_part.info
        if self.method == "spectral-shared":
            part, info = style_term(self.style, _grow(cb, self.bases_of(proto)), proto,
                                    self.weights, self.n_modes, **self.route_options)
        Vp = proto.vertices
        return keep_unreferenced(band_part(cb, Vp, self.content) + part, cb, np.asarray(Vp)), info

    def extras(self) -> dict[str, Any]:
        """The extras every member of the line-up carries."""
        style = self.style
        return {
            "method": self.method,
            "solver": self.route,  # the route asked for (the key the extras always had)
            "laplacian": self.laplacian,
            "weights": self.weights.summary(),
            "style": {"name": style.name, "geometry_hash": style.geometry_hash},
            "topology_id": style.topology_id,
        }


def lineup_member(
    name: str, proto: Mesh, style: Mesh, V: np.ndarray, extras: dict[str, Any]
) -> LineupMember:
    """The member ``name``: ``proto`` with the vertices ``V``, named after both meshes."""
    mesh = proto.with_vertices(V, name=f"{name}-{style.name}")
    extras = {**extras, "prototype": {"name": name, "geometry_hash": proto.geometry_hash}}
    return LineupMember(name=name, mesh=mesh, source_mesh=proto, extras=extras)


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
    if cache is not None:
        if progress:
            progress(0.9, "calibrating the fast route")
        degree = calibrate_fast_route(ref, w, cache, laplacian=laplacian, mass=mass)
    if progress:
        progress(1.0, "prototype bases ready")
    return {"k": k, "level_vertices": ref.n_vertices, "degree": degree}


def calibrate_fast_route(
    reference: Mesh, weights: MixWeights | dict | None, cache: BasisCache, *,
    laplacian: str = "cotangent", mass: str = "voronoi",
) -> int | None:
    """Calibrate the fast route once on a family: the degree its style filter needs.

    ``reference`` is a prototype (on the level the family is mixed on) standing in
    for a style; its filter parameters and the degree its a-posteriori estimate needed
    are cached per topology (:func:`.mixing.degree_hint_name`), so every later style
    of the family starts at that degree instead of climbing from the default (and a
    hard style that climbs further does not move it). Returns the degree, None where
    the weights have no fast split (no upper cut in the style band). Reads the
    reference's own basis from ``cache`` (computed if missing).
    """
    w = MixWeights.parse(weights)
    n_modes = spectrum_size(reference)
    if fast_split(w, n_modes) is None:
        return None
    _, info = style_term(
        reference, bases_of_mesh(reference, laplacian, mass, cache), reference, w, n_modes,
        route="auto", tolerance_abs=AUTO_TOLERANCE * reference.diagonal,
        laplacian=laplacian, mass=mass, degree=None, cache=cache,
    )
    return info.get("degree")


def _lineup_on_level(
    level: multilevel.Level,
    style: Mesh,
    prototypes: Mapping[str, Mesh],
    w: MixWeights,
    **kwargs: Any,
) -> list[LineupMember]:
    """The line-up of the coarse level, prolongated to the fine meshes; a band to the
    top adds back the fine meshes' detail (:func:`multilevel.lift`)."""
    style_l = level.restrict(style)
    protos_l = {name: level.restrict(p) for name, p in prototypes.items()}
    coarse = style_lineup(style_l, protos_l, w, **kwargs)
    n_modes = spectrum_size(style)
    tc, ts = multilevel.tails(w, n_modes)
    summary = multilevel.lift_summary(level, w, n_modes)
    members = []
    for (name, proto), cm in zip(prototypes.items(), coarse, strict=True):
        V = multilevel.lift(level, cm.mesh.vertices,
                            [(tc, proto.vertices, protos_l[name].vertices),
                             (ts, style.vertices, style_l.vertices)])
        extras = dict(cm.extras)
        extras["style"] = {"name": style.name, "geometry_hash": style.geometry_hash}
        extras["prototype"] = {"name": name, "geometry_hash": proto.geometry_hash}
        extras["topology_id"] = style.topology_id
        extras["level"] = summary
        mesh = proto.with_vertices(V, name=f"{name}-{style.name}")
        members.append(LineupMember(name=name, mesh=mesh, source_mesh=proto, extras=extras))
    return members


def _grow(basis: Basis, more: Callable[[int], Basis]) -> Callable[[int], Basis]:
    """``basis`` truncated when it has enough modes, else ``more(k)``."""
    return lambda k: basis.truncated(k) if basis.k >= k else more(k)


def _route_extras(info: dict[str, Any], diagonal: float) -> dict[str, Any]:
    """The JSON-safe route fields of a member's extras (estimate relative to its diagonal).

    ``tolerance`` repeats ``route_tolerance`` for one release (its old name).
    """
    if not info:
        return {}
    rel = relative_info(info, diagonal)
    keys = ("route", "reason", "error_estimate", "route_tolerance", "tolerance", "degree",
            "filter", "cut_exact", "exact_unavailable", "fast_rejected")
    return {k: rel[k] for k in keys if k in rel}
