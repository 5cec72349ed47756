"""Neural style transfer between meshes with MeshNet features.

Method of "Neural Style Transfer for 3D Meshes" (the paper in
``../shared/papers/neural-mesh-style.txt``), Eq. 1-7 in :mod:`.losses`:

1. preprocess content ``C`` and style ``S`` (:func:`.preprocess.prepare`: ~2000
   faces, centred, unit sphere);
2. initialise the generated mesh ``M`` to ``C`` (same connectivity);
3. minimise ``Lc(C, M) + lambda_s Ls(S, M) + lambda_r Lr(M)`` over the vertex
   positions of ``M`` with Adam (betas 0.9 / 0.999; paper: lr 0.002) for 300 steps;
   content = spatial features (L1), style = Gram matrix of one layer (L3 default);
   (:attr:`StylizeParams.flip_guard`: the part of a step that would turn a face over
   is undone, :func:`reject_flips`);
4. carry the working deformation to every vertex of the user's own mesh
   (:mod:`.transfer`: each user vertex follows the working facet it lies on, with a
   thin-plate solve blended in where that would flip a face) and map it back to the
   user's frame and units.

:attr:`StylizeParams.preset` picks the loss weights: ``"balanced"`` (default, chosen
from the ablation in ``docs/neural.md``) or ``"paper"`` (the paper's literal weights).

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

from ..errors import LineupInputError
from ..mesh import LineupMember, Mesh
from ..meshio.repair import repair_mesh
from ..progress import DetailedProgress
from ..store import ArtifactStore
from ..threads import torch_follows_policy
from . import losses as lo
from .features import face_neighbors, mesh_input
from .meshnet import LAYERS, MeshNet, load_pretrained, weights_version
from .metrics import flipped_faces, quality_metrics
from .params import (  # noqa: F401 - re-exported: the settings moved, their names stay
    BALANCED_WEIGHTS,
    PAPER_WEIGHTS,
    PRESETS,
    SECONDS_PER_CONTENT,
    SECONDS_PER_FACE_ITERATION,
    StylizeParams,
    estimate_seconds,
)
from .preprocess import Prepared, prepare
from .styles import STYLE_NAMES, builtin_style
from .transfer import blend_flip_free, displacement_transfer, facet_transfer

StyleSpec = Mesh | str


@dataclass
class StylizeResult:
    """Output of :func:`stylize`.

    Attributes
    ----------
    mesh
        The stylized mesh in the user's frame and scale: the user's own vertices (same
        count and order) and faces (``output="working"``: the resampled working mesh).
    losses
        One dict per iteration: ``iteration``, ``total``, ``content``, ``style``,
        ``edge``, ``normal``, ``laplacian`` (unweighted terms) and ``regularizer``
        (``lambda_e Ledge + lambda_n Lnormal + lambda_l Llaplacian``).
    metrics
        :func:`.metrics.quality_metrics` plus ``style_loss_initial/final``,
        ``style_loss_reduction``, timings and sizes.
    content_mesh
        The content on the same connectivity as ``mesh`` (the user's mesh itself, or
        the resampled content with ``output="working"``): the reference for
        displacement colours and for the metrics.
    extras
        ``working_mesh`` / ``working_content``: the optimised working mesh and the
        resampled content, in the user's frame.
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
        :class:`StylizeParams` (preset "balanced").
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
    torch_follows_policy()  # the thread policy of this process, if one was applied
    t0 = time.perf_counter()
    device = resolve_device(p.device)
    net = model if model is not None else load_pretrained(device)
    # a caller-supplied model gets its own cache namespace, keyed by its object id
    version = weights_version() if model is None else f"custom{id(model):x}"
    style_mesh = resolve_style(style)
    style_label = style if isinstance(style, str) else style_mesh.name
    report(0.0, "prepare", {})
    # the input stage (lineup.meshio.repair): the working mesh is made from the
    # repaired content; the result still lands on the content's own vertices
    repaired, repair = repair_mesh(content)
    wc = _working(prepare(repaired, p.target_faces), device)
    report(0.01, "style", {})
    g_style, _, hit = style_gram(net, style_mesh, p.layer, p.style_faces or p.target_faces,
                                 device, cache, version)
    run = optimize(net, wc, g_style, p, report)
    V_work = run.vertices
    working = quality_metrics(V_work, wc.prep.vertices, wc.prep.faces)
    report(0.93, "transfer", {})
    t_tr = time.perf_counter()
    name = f"{content.name}-{style_label}"
    out_mesh, ref_mesh, metrics = _output_mesh(content, wc.prep, V_work, name, p, working)
    transfer_seconds = time.perf_counter() - t_tr
    metrics.update({f"working_{k}": v for k, v in working.items()})
    metrics.update({"method": "neural", "preset": p.preset, "style": style_label,
                    "layer": p.layer, "iterations": p.iterations})
    metrics.update(run.summary())
    metrics.update({
        "faces": int(wc.prep.faces.shape[0]),
        "source_faces": content.n_faces,
        "output_vertices": out_mesh.n_vertices,
        "output_faces": out_mesh.n_faces,
        "seconds": time.perf_counter() - t0,
        "optimize_seconds": run.seconds,
        "transfer_seconds": transfer_seconds,
        "device": str(device),
        # what the thread policy left torch with (lineup.threads): the CLI and a
        # worker's pool process are compared by it (bench/service_step.py)
        "torch_threads": {"intra_op": int(torch.get_num_threads()),
                          "inter_op": int(torch.get_num_interop_threads())},
        "weights_version": version,
        "style_gram_cached": hit,
        "repair": repair.model_dump(),
    })
    report(1.0, "done", {"seconds": metrics["seconds"]})
    return StylizeResult(
        mesh=out_mesh,
        losses=run.history,
        metrics=metrics,
        content_mesh=ref_mesh,
        extras={"working_mesh": wc.prep.to_user_mesh(V_work, name),
                "working_content": wc.prep.to_user_mesh(wc.prep.vertices, content.name)},
    )


@dataclass
class Optimization:
    """The optimised working vertices, one loss row per iteration and the final terms."""

    vertices: np.ndarray
    history: list[dict[str, float]]
    final_terms: dict[str, float]
    final_total: float
    rejected: int
    seconds: float
    #: wall seconds of each iteration (loss, backward, Adam step, flip guard, report)
    step_times: list[float] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        """The loss fields of the result's metrics (the reduction is of the style loss
        from the first iteration to the end)."""
        final = self.final_terms
        ls0 = self.history[0]["style"] if self.history else final["style"]
        return {
            "style_loss_initial": ls0,
            "style_loss_final": final["style"],
            "style_loss_reduction": 1.0 - final["style"] / ls0 if ls0 > 0 else 0.0,
            "content_loss_final": final["content"],
            "regularizer_final": final["regularizer"],
            "total_loss_final": self.final_total,
            "rejected_vertex_steps": self.rejected,
            # the median, not seconds / iterations: one slow step (a busy neighbour, the
            # first step's allocations) does not move it; what the CLI and a service
            # job are compared by (bench/service_step.py)
            "step_seconds": (float(np.median(self.step_times)) if self.step_times
                             else None),
        }


def optimize(
    net: MeshNet,
    wc: _Working,
    g_style: torch.Tensor,
    p: StylizeParams,
    report: DetailedProgress,
) -> Optimization:
    """Step 3 of the module docstring: Adam on the working vertices from the content.

    Minimises ``Lc + lambda_s Ls + lambda_r Lr`` (:func:`_terms`) for
    ``p.iterations`` steps; with :attr:`StylizeParams.flip_guard` the part of a step
    that would turn a face over is undone (:func:`reject_flips`). ``report`` gets
    each iteration's loss row (stage ``optimize``).
    """
    topo = lo.topology(wc.prep.faces, wc.prep.vertices.shape[0]).to(wc.V.device)
    with torch.no_grad():
        f_content = net.features(mesh_input(wc.V, wc.F, wc.nb),
                                 (p.content_layer,))[p.content_layer][0]
    V = wc.V.clone().requires_grad_(True)
    opt = Adam(V, lr=p.lr, betas=(0.9, 0.999))
    n0 = _face_normals(wc.V, wc.F) if p.flip_guard else None
    history: list[dict[str, float]] = []
    rejected = 0
    t_opt = time.perf_counter()
    step_times: list[float] = []
    for it in range(p.iterations):
        t_step = time.perf_counter()
        total, terms = _terms(net, V, wc, topo, f_content, g_style, p)
        V.grad = None
        total.backward()
        before = V.detach().clone() if n0 is not None else None
        opt.step()
        row = {"iteration": it, "total": float(total.detach())}
        row.update({k: float(v.detach()) for k, v in terms.items()})
        if n0 is not None and before is not None:
            with torch.no_grad():
                k = reject_flips(V, before, wc.F, n0)
            rejected += k
            row["rejected_vertices"] = k
        history.append(row)
        report(0.02 + 0.9 * (it + 1) / max(p.iterations, 1), "optimize", row)
        step_times.append(time.perf_counter() - t_step)
    seconds = time.perf_counter() - t_opt
    with torch.no_grad():
        total, terms = _terms(net, V, wc, topo, f_content, g_style, p)
    return Optimization(
        vertices=V.detach().cpu().numpy().astype(np.float64),
        history=history,
        final_terms={k: float(v) for k, v in terms.items()},
        final_total=float(total),
        rejected=rejected,
        seconds=seconds,
        step_times=step_times,
    )


def _output_mesh(
    content: Mesh,
    prep: Prepared,
    V_work: np.ndarray,
    name: str,
    p: StylizeParams,
    working: dict[str, Any],
) -> tuple[Mesh, Mesh, dict[str, Any]]:
    """``(result, the mesh it is measured against, its quality metrics)`` of the output
    :attr:`StylizeParams.output` asks for: the working mesh itself, or the working
    deformation carried to the user's own vertices (:func:`to_user_mesh`)."""
    if p.output == "working":
        out_mesh = prep.to_user_mesh(V_work, name)
        return out_mesh, prep.to_user_mesh(prep.vertices, content.name), dict(working)
    out_mesh, tinfo = to_user_mesh(content, prep, V_work, name,
                                   stiffness=p.transfer_stiffness, mode=p.transfer)
    metrics = quality_metrics(out_mesh.vertices, content.vertices, content.faces)
    metrics.update(tinfo)
    return out_mesh, content, metrics


def to_user_mesh(content: Mesh, prep: Prepared, V_work: np.ndarray, name: str, *,
                 stiffness: float = 100.0,
                 mode: Literal["facets", "thin-plate"] = "facets") -> tuple[Mesh, dict[str, Any]]:
    """The working result ``V_work`` (normalised frame) carried to ``content``'s vertices.

    When the working mesh *is* the user's mesh (resampling left it alone) the result is
    taken as is. Otherwise a first fit carries the working displacements to every user
    vertex: ``mode="facets"`` (default) :func:`.transfer.facet_transfer`, each user
    vertex moved with the working facet it lies on (the working result's flat facets
    stay flat on the user's mesh: that is where the style is); ``mode="thin-plate"`` the
    stiff :func:`.transfer.displacement_transfer`, smooth everywhere. Same faces and
    vertex order as ``content``, in the user's frame and units.

    Flip-free: either fit can turn a user triangle over where two working facets meet
    sharply (the facet fit has kinks along working edges; the stiff thin-plate fit
    follows them closely). If the fit has flipped faces (w.r.t. the content), a
    smoother thin-plate solve (``stiffness`` itself after the facet fit, then down
    tenfold at a time, at most four solves, until it has none) replaces it around
    those faces only (:func:`.transfer.blend_flip_free`); elsewhere the fit stays.
    ``info`` says which fit and stiffnesses were used and how many vertices were blended.
    """
    V_user = prep.norm.apply(content.vertices)
    same = (prep.faces.shape == content.faces.shape and np.array_equal(prep.faces, content.faces)
            and prep.vertices.shape == V_user.shape)
    if same:
        return content.with_vertices(prep.norm.invert(V_work), name), {
            "transfer": "identity", "transfer_stiffness": None, "transfer_solves": 0}
    D = V_work - prep.vertices

    def solve(s: float) -> np.ndarray:
        T = displacement_transfer(V_user, content.faces, prep.vertices, prep.faces,
                                  stiffness=s)
        return T.apply(D)

    solves = 0
    if mode == "facets":
        X_fit = facet_transfer(V_user, prep.vertices, prep.faces, D)
        smooth_ladder = [stiffness * 10.0 ** (-k) for k in range(4)]
    else:
        X_fit = solve(stiffness)
        solves += 1
        smooth_ladder = [stiffness * 10.0 ** (-k) for k in range(1, 4)]
    info: dict[str, Any] = {"transfer": mode, "transfer_stiffness": stiffness,
                            "transfer_blended_vertices": 0}
    if flipped_faces(V_user + X_fit, V_user, content.faces) > 0:
        X_smooth = X_fit
        for s in smooth_ladder:
            X_smooth = solve(s)
            solves += 1
            if flipped_faces(V_user + X_smooth, V_user, content.faces) == 0:
                break
        X, t = blend_flip_free(V_user, content.faces, X_fit, X_smooth)
        info.update({"transfer": f"{mode} blend", "transfer_smooth_stiffness": s,
                     "transfer_blended_vertices": int((t < 1.0).sum())})
    else:
        X = X_fit
    info["transfer_solves"] = solves
    return content.with_vertices(prep.norm.invert(V_user + X), name), info


class Adam:
    """Adam (Kingma & Ba 2015, Algorithm 1) on one tensor, with ``torch.optim.Adam``'s
    arithmetic (eps added after the bias-corrected square root).

    Why not ``torch.optim.Adam``: constructing it imports ``torch._dynamo``, 2.5-4 s of
    start-up on this CPU, which every ``lineup stylize`` run would pay for 300 steps of
    a few lines of arithmetic (the 15 s target of a whole CLI run). A test checks that
    the iterates equal ``torch.optim.Adam``'s.
    """

    def __init__(self, param: torch.Tensor, lr: float, betas: tuple[float, float] = (0.9, 0.999),
                 eps: float = 1e-8) -> None:
        self.param, self.lr, self.eps = param, lr, eps
        self.b1, self.b2 = betas
        self.m = torch.zeros_like(param)
        self.v = torch.zeros_like(param)
        self.t = 0

    @torch.no_grad()
    def step(self) -> None:
        g = self.param.grad
        if g is None:
            return
        self.t += 1
        self.m.mul_(self.b1).add_(g, alpha=1 - self.b1)
        self.v.mul_(self.b2).addcmul_(g, g, value=1 - self.b2)
        bc1 = 1 - self.b1**self.t
        bc2 = 1 - self.b2**self.t
        denom = (self.v.sqrt() / bc2**0.5).add_(self.eps)
        self.param.addcdiv_(self.m, denom, value=-self.lr / bc1)


def _face_normals(V: torch.Tensor, F: torch.Tensor) -> torch.Tensor:
    """Unnormalised face normals ``(b - a) x (c - a)`` (``(m, 3)``)."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return torch.linalg.cross(b - a, c - a)


def reject_flips(V: torch.Tensor, before: torch.Tensor, F: torch.Tensor, n0: torch.Tensor,
                 max_rounds: int = 50) -> int:
    """Undo the step on the vertices of faces it turned over; returns how many were undone.

    A face is flipped when its normal makes more than 90 degrees with the content's
    (``n . n0 <= 0``). Its three vertices go back to ``before``. Reverting a vertex can
    flip a neighbour (its other corners still moved), so this repeats; it ends because
    the set of reverted vertices only grows, and with every vertex reverted the mesh is
    ``before``, which had no flipped face (by induction from the content, which has
    none). In place on ``V`` (no grad).
    """
    reverted = torch.zeros(V.shape[0], dtype=torch.bool, device=V.device)
    for _ in range(max_rounds):
        bad = (_face_normals(V, F) * n0).sum(1) <= 0
        if not bool(bad.any()):
            break
        idx = F[bad].reshape(-1)
        reverted[idx] = True
        V.data[idx] = before[idx]
    else:  # pragma: no cover - a fallback that the induction argument says is never hit
        V.data.copy_(before)
        reverted[:] = True
    return int(reverted.sum())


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
    ``source_mesh`` is its content on the result's connectivity (for displacement
    colours); ``extras`` carry the method, params and metrics, so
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
            mesh=res.mesh.with_vertices(res.mesh.vertices, name),
            source_mesh=res.content_mesh,
            extras={"method": "neural", "params": p.model_dump(), "metrics": res.metrics},
        ))
    return members


__all__ = ["LAYERS", "GramCache", "StylizeParams", "StylizeResult", "stylize", "stylize_many"]
