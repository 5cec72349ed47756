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

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from ..errors import BandError, TopologyMismatchError
from ..mesh import LineupMember, Mesh
from ..progress import Progress
from . import filters
from .mixing import (
    METHODS,
    Method,
    band_part,
    fast_split,
    get_basis,
    keep_unreferenced,
    mean_mesh,
    spectrum_size,
    style_band_fast,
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
    solver: Literal["exact", "fast"] = "exact",
    cache: BasisCache | None = None,
    progress: Progress | None = None,
    laplacian: str = "cotangent",
    mass: str = "voronoi",
    degree: int = filters.DEFAULT_DEGREE,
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
        ``exact`` or ``fast`` (Chebyshev filter for the style band's upper cut).
    cache
        Where prototype (and style) bases live; without one, everything is solved.
    progress
        ``progress(fraction, stage)``.

    Returns
    -------
    list[LineupMember]
        One member per prototype, in the mapping's order; ``extras`` carries the
        method, solver, weights and the source ids.
    """
    if method not in METHODS:
        raise BandError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if solver not in ("exact", "fast"):
        raise BandError(f"solver must be exact or fast, got {solver!r}")
    if not prototypes:
        raise BandError("a line-up needs at least one prototype", code="no-prototypes")
    check_family(style, prototypes)
    w = MixWeights.parse(weights)
    Member = LineupMember
    n_modes = spectrum_size(style)
    wc, ws = w.content(n_modes), w.style(n_modes)
    split = fast_split(w, n_modes) if solver == "fast" else None
    k_style = split[0] if split else ws.k
    lap = "combinatorial" if method == "spectral-combinatorial" else laplacian
    total = len(prototypes) + 1

    def stage(i: float, s: str) -> None:
        if progress:
            progress(min(1.0, i / total), s)

    Vs = style.vertices
    style_part = None
    if method in ("spectral", "spectral-combinatorial"):
        stage(0, f"style basis ({style.name})")
        kk = k_style if method == "spectral" else max(wc.k, k_style)
        sb = get_basis(style, kk, laplacian=lap, mass=mass, cache=cache)
        if split is None:
            style_part = band_part(sb, Vs, ws)
        else:
            k_exact, cut, gain = split
            style_part = style_band_fast(
                style, sb, style, k_exact, cut, gain, ws, lap, mass, degree, cache
            )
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
        stage(i - 0.5, f"mixing {name}")
        Vp = proto.vertices
        if method == "mean":
            V = mean_mesh(proto, style)
        else:
            kc = wc.k if method == "spectral" else max(wc.k, k_style)
            if method == "spectral-combinatorial":
                cb = sb  # identical across the family: connectivity only
            else:
                cb = get_basis(proto, kc, laplacian=lap, mass=mass, cache=cache)
            if method == "spectral-shared":
                if split is None:
                    part = band_part(cb, Vs, ws)
                else:
                    k_exact, cut, gain = split
                    part = style_band_fast(
                        style, cb, proto, k_exact, cut, gain, ws, lap, mass, degree, cache
                    )
            else:
                part = style_part
            V = keep_unreferenced(band_part(cb, Vp, wc) + part, cb, np.asarray(Vp))
        mesh = proto.with_vertices(V, name=f"{name}-{style.name}")
        extras = dict(extras_common)
        extras["prototype"] = {"name": name, "geometry_hash": proto.geometry_hash}
        members.append(Member(name=name, mesh=mesh, source_mesh=proto, extras=extras))
    stage(total, "line-up done")
    return members
