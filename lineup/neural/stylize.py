"""Neural style transfer between meshes with MeshNet features.

Method of "Neural Style Transfer for 3D Meshes" (the paper in
``../shared/papers/neural-mesh-style.txt``), Eq. 1-7 in :mod:`.losses`:

1. preprocess content ``C`` and style ``S`` (:func:`.preprocess.prepare`: ~2000
   faces, centred, unit sphere);
2. initialise the generated mesh ``M`` to ``C`` (same connectivity);
3. minimise ``Lc(C, M) + lambda_s Ls(S, M) + lambda_r Lr(M)`` over the vertex
   positions of ``M`` with Adam (lr 0.002, betas 0.9 / 0.999) for 300 iterations;
   content = spatial features (L1), style = Gram matrix of one layer (L3 default);
4. map ``M`` back to the user's scale (on the *resampled* connectivity).

:func:`stylize` is a pure function of its inputs (plus the shipped weights): the
service's task and the CLI both call it, passing a ``progress(fraction, stage,
info)`` callback that receives every iteration's loss terms.

Style Gram matrices are cached per (style geometry, face count, layer, weights
version): an in-process LRU and, optionally, an :class:`~lineup.store.ArtifactStore`.
"""

from __future__ import annotations

import io
import time
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field

from ..errors import LineupInputError
from ..mesh import LineupMember, Mesh
from ..progress import DetailedProgress
from ..store import ArtifactStore
from . import losses as lo
from .features import face_neighbors, mesh_input
from .meshnet import LAYERS, MeshNet, load_pretrained, weights_version
from .metrics import quality_metrics
from .preprocess import Prepared, prepare
from .styles import STYLE_NAMES, builtin_style

StyleSpec = Mesh | str


class StylizeParams(BaseModel):
    """Settings of one stylization; defaults are the paper's (Sec. 4.1)."""

    model_config = ConfigDict(extra="forbid")

    iterations: int = Field(300, ge=0, le=5000, description="Adam steps")
    lr: float = Field(0.002, gt=0, le=1.0, allow_inf_nan=False, description="Adam learning rate")
    # finite and bounded: an infinite weight makes every loss NaN at the first step
    style_weight: float = Field(0.01, ge=0, le=1e6, allow_inf_nan=False, description="lambda_s")
    reg_weight: float = Field(30000.0, ge=0, le=1e9, allow_inf_nan=False,
                              description="lambda_r")
    edge_weight: float = Field(1.0, ge=0, le=1e6, allow_inf_nan=False, description="lambda_e")
    normal_weight: float = Field(0.01, ge=0, le=1e6, allow_inf_nan=False,
                                 description="lambda_n")
    laplacian_weight: float = Field(0.1, ge=0, le=1e6, allow_inf_nan=False,
                                    description="lambda_l")
    layer: Literal["L1", "L2", "L3", "L4"] = Field("L3", description="style layer")
    content_layer: Literal["L1", "L2", "L3", "L4"] = Field(
        "L1", description="content layer (the paper: spatial features, L1)")
    target_faces: int = Field(2000, ge=100, le=20000, description="working face count")
    style_faces: int | None = Field(
        None, ge=100, le=20000, description="style face count (None: target_faces)")
    gram_norm: Literal["none", "faces"] = Field(
        "none", description="none: the paper's unnormalised Gram F^T F (default); faces: "
        "per-face Gram F^T F / m, which makes lambda_s independent of the face count "
        "(with our network lambda_s ~ 1 is then the balanced setting)")
    device: str = Field("auto", pattern=r"^(auto|cpu|cuda(:[0-9]{1,2})?)$",
                        description="cpu, cuda (or cuda:N), or auto (cuda when available)")
    seed: int = Field(0, ge=0, le=2**32 - 1,
                      description="seed of the metric sampling (the optimisation is "
                                  "deterministic)")


#: Seconds of one Adam iteration per working face, measured by ``bench/neural_timing.py``
#: on this 2-core CPU (300 iterations on 2000 faces: 8-12 s, i.e. 1.3-2e-5 s), rounded up
#: to the slow end so an estimate errs towards refusing.
SECONDS_PER_FACE_ITERATION = 2.5e-5
#: Fixed cost per content mesh: resampling, features, the style's Gram matrices.
SECONDS_PER_CONTENT = 3.0


def estimate_seconds(params: StylizeParams, n_contents: int = 1) -> float:
    """Predicted CPU seconds of a stylization: the optimisation is ``iterations`` Adam
    steps, each linear in the working face count (MeshNet's convolutions are per face
    and its neighbours), for each content mesh:

    ``t = n_contents * (SECONDS_PER_CONTENT + iterations * target_faces * c)``,
    ``c`` = :data:`SECONDS_PER_FACE_ITERATION`.

    A budget check, not a promise: a GPU is ~10x faster, a loaded CPU slower.
    """
    work = params.iterations * params.target_faces * SECONDS_PER_FACE_ITERATION
    return float(n_contents) * (SECONDS_PER_CONTENT + work)


@dataclass
class StylizeResult:
    """Output of :func:`stylize`.

    Attributes
    ----------
    mesh
        The stylized mesh in the user's frame and scale, on the resampled (~2000
        face) connectivity.
    losses
        One dict per iteration: ``iteration``, ``total``, ``content``, ``style``,
        ``edge``, ``normal``, ``laplacian`` (unweighted terms) and ``regularizer``
        (``lambda_e Ledge + lambda_n Lnormal + lambda_l Llaplacian``).
    metrics
        :func:`.metrics.quality_metrics` plus ``style_loss_initial/final``,
        ``style_loss_reduction``, timings and sizes.
    content_mesh
        The resampled content in the user's frame (same connectivity as ``mesh``): the
        reference for displacement colours.
    """

    mesh: Mesh
    losses: list[dict[str, float]]
    metrics: dict[str, Any]
    content_mesh: Mesh | None = None
    extras: dict[str, Any] = field(default_factory=dict)


# --------------------------------------------------------------------- Gram cache

class GramCache:
    """LRU of per-face style Gram matrices ``G(F_S) / m_S``, optionally backed by a store.

    Keys: ``neural/gram/<weights version>/<layer>/<style hash>-f<faces>.npy``.
    """

    def __init__(self, store: ArtifactStore | None = None, maxsize: int = 64) -> None:
        self.store = store
        self.maxsize = maxsize
        self._lru: OrderedDict[str, np.ndarray] = OrderedDict()
        self.hits = 0
        self.misses = 0

    @staticmethod
    def key(style_hash: str, faces: int, layer: str, version: str) -> str:
        return f"neural/gram/{version}/{layer}/{style_hash}-f{faces}.npy"

    def get(self, key: str) -> np.ndarray | None:
        if key in self._lru:
            self._lru.move_to_end(key)
            self.hits += 1
            return self._lru[key]
        if self.store is not None and self.store.exists(key):
            arr = np.load(io.BytesIO(self.store.get_bytes(key)), allow_pickle=False)
            self._remember(key, arr)
            self.hits += 1
            return arr
        self.misses += 1
        return None

    def put(self, key: str, gram: np.ndarray) -> None:
        self._remember(key, gram)
        if self.store is not None:
            buf = io.BytesIO()
            np.save(buf, gram, allow_pickle=False)
            self.store.put_bytes(key, buf.getvalue())

    def _remember(self, key: str, gram: np.ndarray) -> None:
        self._lru[key] = gram
        self._lru.move_to_end(key)
        while len(self._lru) > self.maxsize:
            self._lru.popitem(last=False)


#: the process-wide cache used when the caller gives none
DEFAULT_GRAM_CACHE = GramCache()


# ------------------------------------------------------------------------ helpers

def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise LineupInputError("CUDA was requested but is not available", code="no-cuda")
    return torch.device(name)


def resolve_style(style: StyleSpec) -> Mesh:
    """A built-in name or a mesh."""
    if isinstance(style, str):
        return builtin_style(style)
    if isinstance(style, Mesh):
        return style
    raise LineupInputError(
        f"style must be one of {', '.join(STYLE_NAMES)} or a mesh", code="unknown-style")


@dataclass
class _Working:
    """A prepared mesh with its torch tensors."""

    prep: Prepared
    V: torch.Tensor
    F: torch.Tensor
    nb: torch.Tensor


def _working(prep: Prepared, device: torch.device) -> _Working:
    return _Working(
        prep,
        torch.tensor(prep.vertices, dtype=torch.float32, device=device),
        torch.tensor(prep.faces, dtype=torch.int64, device=device),
        torch.tensor(face_neighbors(prep.faces), dtype=torch.int64, device=device),
    )


def per_face_gram(model: MeshNet, w: _Working, layer: str) -> torch.Tensor:
    """``G(F_l) / m`` of a working mesh (no grad)."""
    with torch.no_grad():
        f = model.features(mesh_input(w.V, w.F, w.nb), (layer,))[layer][0]
        return lo.gram(f) / f.shape[1]


def style_gram(
    model: MeshNet,
    style: Mesh,
    layer: str,
    faces: int,
    device: torch.device,
    cache: GramCache,
    version: str,
) -> tuple[torch.Tensor, Prepared, bool]:
    """Per-face style Gram, from the cache when possible; ``(G, prepared, hit)``."""
    key = GramCache.key(style.geometry_hash, faces, layer, version)
    prep = prepare(style, faces)
    hit = cache.get(key)
    if hit is not None:
        return torch.tensor(hit, device=device), prep, True
    g = per_face_gram(model, _working(prep, device), layer)
    cache.put(key, g.detach().cpu().numpy().astype(np.float32))
    return g, prep, False


def _terms(
    model: MeshNet,
    V: torch.Tensor,
    w: _Working,
    topo: lo.Topology,
    f_content: torch.Tensor,
    g_style: torch.Tensor,
    p: StylizeParams,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    layers = tuple(dict.fromkeys((p.content_layer, p.layer)))
    x = mesh_input(V, w.F, w.nb)
    feats = model.features(x, layers)
    fm_style = feats[p.layer][0]
    m = fm_style.shape[1]
    lc = lo.content_loss(f_content, feats[p.content_layer][0])
    if p.gram_norm == "faces":
        ls = lo.style_loss(g_style, lo.gram(fm_style) / m)
    else:  # the paper's unnormalised Gram; the cached per-face style Gram scaled to m
        ls = lo.style_loss(m * g_style, lo.gram(fm_style))
    normals = x.normals[0].T
    le = lo.edge_loss(V, topo.edges)
    ln = lo.normal_consistency(normals, topo.face_pairs)
    ll = lo.laplacian_loss(V, topo.laplacian)
    reg = p.edge_weight * le + p.normal_weight * ln + p.laplacian_weight * ll
    total = lc + p.style_weight * ls + p.reg_weight * reg
    return total, {"content": lc, "style": ls, "edge": le, "normal": ln, "laplacian": ll,
                   "regularizer": reg}


# ------------------------------------------------------------------------- public

def stylize(
    content: Mesh,
    style: StyleSpec,
    params: StylizeParams | None = None,
    progress: DetailedProgress | None = None,
    *,
    cache: GramCache | None = None,
    model: MeshNet | None = None,
) -> StylizeResult:
    """Deform ``content`` towards the geometric style of ``style``.

    Parameters
    ----------
    content
        Any triangle mesh (any topology, boundaries and non-manifold edges allowed).
    style
        ``"cube"``, ``"octahedron"``, ``"decahedron"``, ``"icosahedron"`` or a mesh.
    params
        :class:`StylizeParams` (paper defaults).
    progress
        ``progress(fraction, stage, info)``; stages ``prepare``, ``style``,
        ``optimize`` (once per iteration, ``info`` = that iteration's loss dict) and
        ``done``.
    cache
        Style Gram cache (default: the process-wide LRU without a store).
    model
        A MeshNet to use instead of the shipped weights (tests).

    Returns
    -------
    StylizeResult
    """
    p = params or StylizeParams()
    cache = cache if cache is not None else DEFAULT_GRAM_CACHE
    report = progress or (lambda f, s, i: None)
    t0 = time.perf_counter()
    device = resolve_device(p.device)
    net = model if model is not None else load_pretrained(device)
    # a caller-supplied model gets its own cache namespace, keyed by its object id
    version = weights_version() if model is None else f"custom{id(model):x}"
    style_mesh = resolve_style(style)
    style_label = style if isinstance(style, str) else style_mesh.name
    report(0.0, "prepare", {})
    wc = _working(prepare(content, p.target_faces), device)
    topo = lo.topology(wc.prep.faces, wc.prep.vertices.shape[0]).to(device)
    report(0.01, "style", {})
    g_style, _, hit = style_gram(net, style_mesh, p.layer, p.style_faces or p.target_faces,
                                 device, cache, version)
    with torch.no_grad():
        f_content = net.features(mesh_input(wc.V, wc.F, wc.nb),
                                 (p.content_layer,))[p.content_layer][0]
    V = wc.V.clone().requires_grad_(True)
    opt = torch.optim.Adam([V], lr=p.lr, betas=(0.9, 0.999))
    history: list[dict[str, float]] = []
    t_opt = time.perf_counter()
    for it in range(p.iterations):
        total, terms = _terms(net, V, wc, topo, f_content, g_style, p)
        opt.zero_grad(set_to_none=True)
        total.backward()
        opt.step()
        row = {"iteration": it, "total": float(total.detach())}
        row.update({k: float(v.detach()) for k, v in terms.items()})
        history.append(row)
        report(0.02 + 0.95 * (it + 1) / max(p.iterations, 1), "optimize", row)
    opt_seconds = time.perf_counter() - t_opt
    with torch.no_grad():
        total, terms = _terms(net, V, wc, topo, f_content, g_style, p)
    V_out = V.detach().cpu().numpy().astype(np.float64)
    final_terms = {k: float(v) for k, v in terms.items()}
    ls0 = history[0]["style"] if history else final_terms["style"]
    metrics: dict[str, Any] = quality_metrics(V_out, wc.prep.vertices, wc.prep.faces)
    metrics.update({
        "style": style_label,
        "layer": p.layer,
        "iterations": p.iterations,
        "style_loss_initial": ls0,
        "style_loss_final": final_terms["style"],
        "style_loss_reduction": 1.0 - final_terms["style"] / ls0 if ls0 > 0 else 0.0,
        "content_loss_final": final_terms["content"],
        "regularizer_final": final_terms["regularizer"],
        "total_loss_final": float(total),
        "faces": int(wc.prep.faces.shape[0]),
        "source_faces": content.n_faces,
        "seconds": time.perf_counter() - t0,
        "optimize_seconds": opt_seconds,
        "device": str(device),
        "weights_version": version,
        "style_gram_cached": hit,
    })
    report(1.0, "done", {"seconds": metrics["seconds"]})
    name = f"{content.name}-{style_label}"
    return StylizeResult(
        mesh=wc.prep.to_user_mesh(V_out, name),
        losses=history,
        metrics=metrics,
        content_mesh=wc.prep.to_user_mesh(wc.prep.vertices, content.name),
    )


def stylize_many(
    contents: dict[str, Mesh] | Sequence[Mesh],
    style: StyleSpec,
    params: StylizeParams | None = None,
    progress: DetailedProgress | None = None,
    *,
    cache: GramCache | None = None,
) -> list[LineupMember]:
    """Stylize several meshes with one style -> :class:`lineup.mesh.LineupMember` list.

    The style Gram matrix is computed once (cached) and shared. Each member's
    ``source_mesh`` is its resampled content (same vertices as the result, for
    displacement colours); ``extras`` carry the method, params and metrics, so
    ``lineup.gltf.lineup_to_glb(members)`` writes the line-up.
    """
    items = list(contents.items()) if isinstance(contents, dict) else [
        (m.name, m) for m in contents]
    if not items:
        raise LineupInputError("no content meshes given", code="no-content")
    p = params or StylizeParams()
    cache = cache if cache is not None else DEFAULT_GRAM_CACHE
    members = []
    for k, (name, mesh) in enumerate(items):
        def sub(f: float, stage: str, info: dict, k: int = k, name: str = name) -> None:
            if progress is not None:
                progress((k + f) / len(items), stage, {**info, "member": name})

        res = stylize(mesh, style, p, sub, cache=cache)
        members.append(LineupMember(
            name=name,
            mesh=Mesh(res.mesh.vertices, res.mesh.faces, name),
            source_mesh=res.content_mesh,
            extras={"method": "neural", "params": p.model_dump(), "metrics": res.metrics},
        ))
    return members


__all__ = ["LAYERS", "GramCache", "StylizeParams", "StylizeResult", "stylize", "stylize_many"]
