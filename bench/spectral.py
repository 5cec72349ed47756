"""Benchmark of the spectral engine (issue 2, "What must be shown").

For one Umetani car (n = 6146) and the armadillo (n = 43243; dense parts skipped):

* Laplacian assembly (cotangent stiffness + Voronoi mass);
* basis time for k = 100, 300 with the chosen solver (eigsh) and, car only, k = 3000
  (dense standard-form evd), against plain ``scipy.linalg.eigh(L.toarray(),
  M.toarray())`` in the same run (ratio);
* one mix from cached (float32) bases, including the two cache reads;
* a five-member line-up from an unseen style with cached prototype bases (the other
  five Umetani cars are the prototypes): (a) exact own-basis route vs one full
  standard-form solve of the style car, (b) the fast route (eigsh + Chebyshev) and
  its deviation from (a), (c) the shared-basis route (no eigensolve of the style
  car), (d) one re-mix from cached bases;
* the own-vs-shared comparison on the cars (metrics + a PNG).

The machine is shared, so absolute timings are noisy: read the ratios. Results go to
``docs/spectral-bench.json`` and the table between the ``bench:`` markers of
``docs/spectral.md``.

Usage::

    python bench/spectral.py [--no-armadillo] [--no-compare] [--no-write]
    python bench/spectral.py --only-b 5    # issue 13: unseen styles, default solver
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path


def _threads_from_argv() -> str:
    """BLAS threads, set before numpy loads: ``--threads N``; default 1 when overloaded.

    On an oversubscribed machine (load average above the core count) a multi-threaded
    OpenBLAS spins in barriers and a dense solve gets many times slower; one thread per
    process is the honest setting there. Ratios are taken within one run either way.
    """
    if "--threads" in sys.argv:
        return sys.argv[sys.argv.index("--threads") + 1]
    if os.getloadavg()[0] > (os.cpu_count() or 1):
        return "1"
    return ""


_THREADS = _threads_from_argv()
if _THREADS:
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[_var] = _THREADS

import numpy as np  # noqa: E402
import scipy.linalg as sla  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from lineup.meshio import Mesh, load_mesh  # noqa: E402
from lineup.spectral import (  # noqa: E402
    BasisCache,
    MixWeights,
    Remixer,
    compute_basis,
    mix_from_bases,
    prepare_prototypes,
    style_lineup,
)
from lineup.spectral.laplacian import cotangent_stiffness, mass_matrix, operator  # noqa: E402
from lineup.spectral.mixing import band_part  # noqa: E402
from lineup.store import LocalStore  # noqa: E402

SHARED = Path(os.environ.get("LINEUP_SHARED_DIR", REPO.parent / "shared")) / "data"
UMETANI = SHARED / "umetani_cars_xuyanwen2012"
ARMADILLO = SHARED / "libigl-tutorial-data" / "armadillo.obj"
DOCS = REPO / "docs"

Row = dict[str, object]


def timed(fn: Callable[[], object], repeat: int = 1) -> tuple[float, object]:
    """Median wall time of ``repeat`` calls and the last result."""
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def smooth_family(mesh: Mesh, count: int) -> dict[str, Mesh]:
    """Prototypes for a mesh without a family: smooth anisotropic deformations of it."""
    out = {}
    V = mesh.vertices
    lo, hi = V.min(0), V.max(0)
    u = (V - lo) / (hi - lo)
    for i in range(count):
        rng = np.random.default_rng(i)
        scale = 1 + rng.uniform(-0.15, 0.15, 3)
        bend = 0.05 * (hi - lo).max() * np.sin(np.pi * u @ rng.normal(size=(3, 3)) * 0.5)
        out[f"proto{i}"] = mesh.with_vertices((V - V.mean(0)) * scale + V.mean(0) + bend)
    return out


def max_dev(a: list, b: list) -> float:
    """Largest vertex distance between two line-ups, in bbox diagonals of the member."""
    return max(
        float(np.linalg.norm(x.mesh.vertices - y.mesh.vertices, axis=1).max() / x.mesh.diagonal)
        for x, y in zip(a, b, strict=True)
    )


def median_dev(a: list, b: list) -> float:
    """Median vertex distance over all members, in bbox diagonals of each member."""
    d = [np.linalg.norm(x.mesh.vertices - y.mesh.vertices, axis=1) / x.mesh.diagonal
         for x, y in zip(a, b, strict=True)]
    return float(np.median(np.concatenate(d)))


def rms_dev(x: object, y: object) -> float:
    """Area-weighted RMS distance of two members / diagonal (what auto's estimate bounds)."""
    from lineup.spectral.laplacian import mass_matrix

    xm, ym = x.mesh, y.mesh  # type: ignore[attr-defined]
    m = mass_matrix(xm.vertices, xm.faces)
    D = xm.vertices - ym.vertices
    return float(np.sqrt((m[:, None] * D * D).sum() / m.sum()) / xm.diagonal)


def bench_mesh(
    label: str,
    style: Mesh,
    prototypes: dict[str, Mesh],
    *,
    dense: bool,
    cache_dir: Path,
    weights: MixWeights | None = None,
    basis_ks: tuple[int, ...] = (100, 300),
) -> list[Row]:
    rows: list[Row] = []
    n = style.n_vertices

    def add(what: str, seconds: float, **kw: object) -> None:
        rows.append({"mesh": label, "n": n, "what": what, "seconds": seconds, **kw})
        extra = "  ".join(f"{k}={v}" for k, v in kw.items())
        log(f"{label:10s} {what:52s} {seconds:9.3f} s  {extra}")

    V, F = style.vertices, style.faces
    t, _ = timed(lambda: (cotangent_stiffness(V, F), mass_matrix(V, F, "voronoi")), repeat=5)
    add("Laplacian assembly (cotangent + Voronoi)", t)

    for k in basis_ks:
        t, b = timed(lambda k=k: compute_basis(style, k, eigensolver="auto"))
        add(f"basis k={k} ({b.solver})", t)

    weights = weights or MixWeights()  # the paper's content [0, 100), style [100, 3000)
    kc = weights.content(n).k
    ks_full = weights.style(n).k
    lo = weights.style_band[0]
    complement = MixWeights(
        content_band=weights.content_band, style_band=(lo, None), ramp=weights.ramp
    )
    cache = BasisCache(LocalStore(cache_dir / label))
    # prototype bases: computed once, offline (the paper's "precomputed prototypes")
    t0 = time.perf_counter()
    for p in prototypes.values():
        cache.get_or_compute(p, weights.content(p.n_vertices).k)
    add(f"prototype bases k={kc}, 5 meshes (offline, once)", time.perf_counter() - t0)
    proto_keys = list(cache.store.list(f"{cache.prefix}/"))
    fresh_count = [0]

    def fresh_cache() -> BasisCache:
        """A cache holding only the prototypes' bases: the style is unseen."""
        fresh_count[0] += 1
        c = BasisCache(LocalStore(cache_dir / f"{label}-run{fresh_count[0]}"))
        for key in proto_keys:
            c.store.put_bytes(key, cache.store.get_bytes(key))
        return c

    t_gen = t_std = t_a = None
    exact = None
    if dense:
        op = operator(style)
        Ld, Md = op.L.toarray(), np.diag(op.mass)
        t_gen, _ = timed(lambda: sla.eigh(Ld, Md))
        add("baseline scipy.linalg.eigh(L.toarray(), M.toarray())", t_gen)
        for r in rows:  # the eigsh rows above, as ratios to this baseline
            if str(r.get("what", "")).startswith("basis k="):
                r["vs_baseline"] = round(float(r["seconds"]) / t_gen, 4)  # type: ignore[arg-type]
        del Ld, Md
        isq = 1 / np.sqrt(op.mass)

        def standard() -> object:
            S = op.L.toarray() * isq[:, None] * isq[None, :]
            return sla.eigh(S, driver="evd", overwrite_a=True, check_finite=False)

        t_std, _ = timed(standard)
        add("one full standard-form solve (evd)", t_std, vs_baseline=round(t_std / t_gen, 3))
        cache_a = fresh_cache()
        t_a, exact = timed(
            lambda: style_lineup(style, prototypes, weights, route="exact", cache=cache_a)
        )
        # the load changes by the minute: time the reference solve again right after
        t_std2, _ = timed(standard)
        add("one full standard-form solve (evd), again after (a)", t_std2)
        t_std = 0.5 * (t_std + t_std2)
        sb = cache_a.get(style, ks_full)
        assert sb is not None
        add(
            f"basis k={ks_full} ({sb.solver}, inside the line-up)",
            sb.seconds,
            vs_baseline=round(sb.seconds / t_gen, 3),
        )
        add(
            "(a) line-up, 5 cars, exact own bases",
            t_a,
            vs_full_solve=round(t_a / t_std, 3),
            vs_its_own_style_solve=round(t_a / sb.seconds, 3),
            target="<= 1.15",
        )
    cache_b = fresh_cache()  # the default route must pay for the style's eigsh too
    for proto_ in prototypes.values():  # a prepared family: prototype bases cached
        cache_b.get_or_compute(proto_, weights.content(n).k)
    t_b, fast = timed(lambda: style_lineup(style, prototypes, weights, cache=cache_b))
    ex = fast[0].extras
    kw: dict[str, object] = {
        "target": "<= 2 s",
        "route": ex.get("route"),
        "filter": ex.get("filter"),
        "degree": ex.get("degree"),
        "estimate": f"{ex.get('error_estimate', 0.0):.2e}",
    }
    if exact is not None:
        kw["max_dev_vs_exact_diag"] = f"{max_dev(fast, exact):.2e}"
        kw["median_dev_vs_exact_diag"] = f"{median_dev(fast, exact):.2e}"
        rms = max(rms_dev(a, b) for a, b in zip(fast, exact, strict=True))
        kw["rms_dev_vs_exact_diag"] = f"{rms:.2e}"
    add("(b) line-up, 5 cars, default solver (auto)", t_b, **kw)
    # (c) shared basis: the Chebyshev parameters of each prototype are prototype
    # properties (computed once with its basis); warm them, then time
    style_lineup(style, prototypes, weights, method="spectral-shared", route="fast", cache=cache)
    t_c, shared = timed(
        lambda: style_lineup(
            style, prototypes, weights, method="spectral-shared", route="fast", cache=cache
        ),
        repeat=3,
    )
    add("(c) line-up, 5 cars, shared basis (fast)", t_c, target="< 1 s")

    # one mix from cached bases (two cache reads + projections)
    name, proto = next(iter(prototypes.items()))
    # without a dense style basis the re-mix uses the complement form [lo, top)
    ks = ks_full if dense else complement.style(n).k
    cache_r = cache_a if dense else cache_b
    w2 = weights if dense else complement

    def one_mix() -> np.ndarray:
        cb = cache_r.get(proto, kc)
        sb_ = cache_r.get(style, ks)
        assert cb is not None and sb_ is not None
        return mix_from_bases(cb, proto.vertices, sb_, style.vertices, w2)

    t_mix, _ = timed(one_mix, repeat=5)
    add(f"one mix from cached float32 bases (k_s={ks}, incl. reads)", t_mix)
    cb, sb2 = cache_r.get(proto, kc), cache_r.get(style, ks)
    t_m, _ = timed(lambda: mix_from_bases(cb, proto.vertices, sb2, style.vertices, w2), repeat=21)
    add(f"mix_from_bases, bases in memory (k_s={ks})", t_m)
    remixer = Remixer(cb, proto.vertices, sb2, style.vertices)
    tweaks = [w2.model_copy(update={"style_gain": g}) for g in np.linspace(0.5, 2.0, 21)]
    it = iter(tweaks)
    t_d, _ = timed(lambda: remixer.mix(next(it)), repeat=21)
    add(f"(d) re-mix (Remixer, new gain each time, k_s={ks})", t_d, target="< 20 ms")
    if exact is not None:
        rows.append({"mesh": label, "shared_vs_exact_diag": max_dev(shared, exact)})
    return rows


# ------------------------------------------------------------------ own vs shared


def compare_metrics(
    style: Mesh,
    content: Mesh,
    cb,
    sb,
    w: MixWeights,
    extra: dict[str, np.ndarray] | None = None,
) -> tuple[dict[str, object], np.ndarray, np.ndarray]:
    """Own-basis (paper) vs shared-basis mix of one style onto one prototype.

    Metrics (lengths in bbox diagonals of the content car):

    * ``content_leak``: area-RMS of ``P_c(V_mix) - P_c(V_c)``, the change of the
      content's own low band (its first ``content_band`` modes): how much the mix
      disturbs the coarse shape it should keep (0 by construction for the shared basis);
    * ``detail``: area-RMS of ``V_mix - P_c(V_mix)``, the detail layer that landed
      (compare ``style_detail``, the style's own);
    * ``flipped_vs_content``: fraction of faces whose normal turns by > 90 degrees
      against the content (fold-overs);
    * ``roughness``: ``sqrt(trace(D^T L_c D) / area)`` of ``D = V_mix - V_c``.
    """
    own = mix_from_bases(cb, content.vertices, sb, style.vertices, w)
    shared = mix_from_bases(cb, content.vertices, cb, style.vertices, w)
    op = operator(content)
    area = float(op.mass.sum())
    diag = content.diagonal
    low = MixWeights(content_band=w.content_band, style_gain=0.0)

    def rms(X: np.ndarray) -> float:
        return float(np.sqrt((op.mass[:, None] * X * X).sum() / area) / diag)

    def normals(V: np.ndarray) -> np.ndarray:
        f = content.faces
        nrm = np.cross(V[f[:, 1]] - V[f[:, 0]], V[f[:, 2]] - V[f[:, 0]])
        return nrm / np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)

    n0 = normals(content.vertices)
    Pc = band_part(cb, content.vertices, low.content(cb.n_modes))
    out: dict[str, object] = {
        "content": content.name,
        "style": style.name,
        "distance": float(np.linalg.norm(content.vertices - style.vertices, axis=1).mean() / diag),
        "style_detail": rms(
            style.vertices - band_part(sb, style.vertices, low.content(sb.n_modes))
        ),
    }
    for name, V in (("own", own), ("shared", shared), *(extra or {}).items()):
        P = band_part(cb, V, low.content(cb.n_modes))
        D = V - content.vertices
        out[name] = {
            "content_leak": rms(P - Pc),
            "detail": rms(V - P),
            "flipped_vs_content": float(np.mean((normals(V) * n0).sum(1) < 0)),
            "roughness": float(np.sqrt(np.einsum("ij,ij->", D, op.L @ D) / area) / diag),
        }
    return out, own, shared


def compare_own_shared(
    style: Mesh,
    prototypes: dict[str, Mesh],
    cache: BasisCache,
    w: MixWeights | None = None,
    png: Path | None = DOCS / "spectral-own-vs-shared.png",
) -> dict[str, object]:
    """Own vs shared on every prototype with the complement band [100, top) (k = 100
    bases from the cache), and with the paper's bands [0,100)/[100,3000) (k = 3000,
    dense) on the prototype farthest from the style, rendered to ``png``."""
    w = w or MixWeights()
    n = style.n_vertices
    lo = w.style_band[0]
    top = MixWeights(content_band=w.content_band, style_band=(lo, None), ramp=w.ramp)
    kc = top.content(n).k
    sb_top = cache.get_or_compute(style, top.style(n).k)
    per = []
    for name, proto in prototypes.items():
        cb = cache.get_or_compute(proto, kc)
        m, _, _ = compare_metrics(style, proto, cb, sb_top, top)
        m["prototype"] = name
        m["bands"] = f"[0,{top.content_band[1]})+[{lo},top)"
        per.append(m)
    far_name = max(per, key=lambda m: m["distance"])["prototype"]
    far = prototypes[str(far_name)]
    k = w.style(n).k
    # two variants of the shared basis that avoid a hard cut at mode 3000: the fast
    # route's smooth Chebyshev roll-off, and the band to the top (no upper cut)
    from lineup.spectral import mix

    extra = {
        "shared_fast": mix(far, style, w, method="spectral-shared", route="fast", cache=cache),
        "shared_top": mix(far, style, top, method="spectral-shared", cache=cache),
    }
    paper, own, shared = compare_metrics(
        style, far, cache.get_or_compute(far, k), cache.get_or_compute(style, k), w, extra
    )
    paper["prototype"] = far_name
    paper["bands"] = f"[0,{w.content_band[1]})+[{lo},{w.style_band[1]})"
    out: dict[str, object] = {"complement_band": per, "paper_bands": paper}
    if png is not None:
        try:
            from lineup.render import RenderItem, render_items

            items = [
                RenderItem(far, "content (prototype)"),
                RenderItem(style, "style"),
                RenderItem(far.with_vertices(own), "own bases (paper)"),
                RenderItem(far.with_vertices(shared), "shared basis"),
                RenderItem(far.with_vertices(extra["shared_fast"]), "shared, fast roll-off"),
                RenderItem(far.with_vertices(extra["shared_top"]), f"shared, [{lo}, top)"),
            ]
            render_items(
                items,
                png,
                views=[(35.0, 18.0), (215.0, 18.0), (0.0, 8.0)],
                panel_inches=4.2,
                dpi=100,
                title=f"bands {paper['bands']}: own vs shared basis",
            )
            out["png"] = str(png.relative_to(REPO))
        except Exception as exc:  # rendering is a nice-to-have here
            out["png_error"] = f"{type(exc).__name__}: {exc}"
    return out


def compare_table(cmp: dict[str, object]) -> str:
    """Markdown table of :func:`compare_own_shared`'s metrics."""
    lines = [
        "| prototype | bands | distance to style | content leak own / shared | "
        "detail own / shared (style's own) | flipped faces own / shared | "
        "roughness own / shared |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    rows = [*cmp["complement_band"], cmp["paper_bands"]]  # type: ignore[misc]
    paper = cmp["paper_bands"]
    for variant in ("shared_fast", "shared_top"):
        if variant in paper:  # type: ignore[operator]
            rows.append(
                {**paper, "shared": paper[variant], "bands": f"{paper['bands']} vs {variant}"}  # type: ignore[index,dict-item]
            )
    for m in rows:
        bands = m["bands"]  # type: ignore[index]
        o, s = m["own"], m["shared"]  # type: ignore[index]
        lines.append(
            f"| {m['prototype']} | {bands} | {m['distance']:.3f} | "  # type: ignore[index]
            f"{o['content_leak']:.1e} / {s['content_leak']:.1e} | "
            f"{o['detail']:.2e} / {s['detail']:.2e} ({m['style_detail']:.2e}) | "  # type: ignore[index]
            f"{o['flipped_vs_content']:.2%} / {s['flipped_vs_content']:.2%} | "
            f"{o['roughness']:.3f} / {s['roughness']:.3f} |"
        )
    return "\n".join(lines)


# ------------------------------------------------------------------ output


def table(rows: list[Row]) -> str:
    lines = [
        "| mesh | n | what | seconds | ratio / notes |",
        "|---|---:|---|---:|---|",
    ]
    for r in rows:
        if "what" not in r:
            continue
        notes = ", ".join(
            f"{k} {v}" for k, v in r.items() if k not in ("mesh", "n", "what", "seconds")
        )
        s = float(r["seconds"])  # type: ignore[arg-type]
        val = f"{s * 1000:.1f} ms" if s < 0.1 else f"{s:.2f}"
        lines.append(f"| {r['mesh']} | {r['n']} | {r['what']} | {val} | {notes} |")
    return "\n".join(lines)


def write_docs(md: str, marker: str = "bench") -> None:
    path = DOCS / "spectral.md"
    if not path.exists():
        return
    text = path.read_text()
    start, end = f"<!-- {marker}:start -->", f"<!-- {marker}:end -->"
    if start in text and end in text:
        head, rest = text.split(start, 1)
        _, tail = rest.split(end, 1)
        path.write_text(f"{head}{start}\n{md}\n{end}{tail}")


def only_b(style: Mesh, protos: dict[str, Mesh], rounds: int) -> int:
    """Issue 13's target: unseen style, prepared family, paper bands, default solver.

    ``rounds`` line-ups, each from a style never seen by the cache (the car scaled by
    ``1 + 1e-9 r``: a new geometry hash, the same shape to 1e-9), against one exact
    line-up (dense k = 3000 style solve, cached and reused for every round; the 1e-9
    scale moves the exact answer by ~1e-9 of the diagonal, far below what is measured).
    Prints the time, the route, the estimate and the true max / median / area-RMS
    deviations, and stores them under ``target_b_rounds`` in docs/spectral-bench.json.
    """
    weights = MixWeights()
    out: list[dict[str, object]] = []
    with tempfile.TemporaryDirectory(prefix="lineup-bench-b-") as tmp:
        cache = BasisCache(LocalStore(Path(tmp)))
        t_prep, _ = timed(lambda: prepare_prototypes(protos, weights, cache=cache))
        log(f"prototype preparation (bases + calibration) {t_prep:.2f} s")
        t_ex, exact = timed(lambda: style_lineup(style, protos, weights, route="exact",
                                                 cache=cache))
        log(f"exact line-up (dense style solve) {t_ex:.2f} s")
        for r in range(1, rounds + 1):
            unseen = style.with_vertices(style.vertices * (1 + 1e-9 * r), name=style.name)
            t, got = timed(lambda u=unseen: style_lineup(u, protos, weights, cache=cache))
            ex = got[0].extras
            row = {
                "seconds": t, "route": ex.get("route"), "filter": ex.get("filter"),
                "degree": ex.get("degree"), "estimate": ex.get("error_estimate"),
                "max_dev": max_dev(got, exact), "median_dev": median_dev(got, exact),
                "rms_dev": max(rms_dev(a, b) for a, b in zip(got, exact, strict=True)),
                "load": os.getloadavg()[0],
            }
            out.append(row)
            log("(b) " + "  ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}"
                                   for k, v in row.items()))
    path = DOCS / "spectral-bench.json"
    data = json.loads(path.read_text()) if path.exists() else {}
    data["target_b_rounds"] = out
    path.write_text(json.dumps(data, indent=1))
    return 0


def only_a(style: Mesh, protos: dict[str, Mesh], rounds: int) -> int:
    """Target (a) with alternating rounds, robust to a machine whose load changes."""
    weights = MixWeights()
    op = operator(style)
    isq = 1 / np.sqrt(op.mass)

    def standard() -> object:
        S = op.L.toarray() * isq[:, None] * isq[None, :]
        return sla.eigh(S, driver="evd", overwrite_a=True, check_finite=False)

    t_std, t_a = [], []
    with tempfile.TemporaryDirectory(prefix="lineup-bench-a-") as tmp:
        base = BasisCache(LocalStore(Path(tmp) / "protos"))
        for p in protos.values():
            base.get_or_compute(p, weights.content(p.n_vertices).k)
        keys = list(base.store.list("bases/"))
        for r in range(rounds):
            t_std.append(timed(standard)[0])
            c = BasisCache(LocalStore(Path(tmp) / f"r{r}"))
            for key in keys:
                c.store.put_bytes(key, base.store.get_bytes(key))
            t_a.append(timed(lambda c=c: style_lineup(style, protos, weights, route="exact",
                                                      cache=c))[0])
            log(f"round {r}: full solve {t_std[-1]:.2f} s, exact line-up {t_a[-1]:.2f} s")
    ratio = min(t_a) / min(t_std)
    log(f"(a) min/min ratio {ratio:.3f} (target <= 1.15); all: std {t_std}, lineup {t_a}")
    out = DOCS / "spectral-bench.json"
    if out.exists():
        data = json.loads(out.read_text())
        data["target_a_rounds"] = {"full_solve_s": t_std, "lineup_s": t_a, "min_ratio": ratio}
        out.write_text(json.dumps(data, indent=1))
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--no-armadillo", action="store_true")
    ap.add_argument("--smoke", action="store_true", help="tiny run on the knight (checks code)")
    ap.add_argument("--only-compare", action="store_true", help="only own vs shared")
    ap.add_argument(
        "--only-a",
        type=int,
        default=0,
        metavar="N",
        help="only target (a): N alternating rounds of full solve / exact line-up, min/min",
    )
    ap.add_argument(
        "--only-b",
        type=int,
        default=0,
        metavar="N",
        help="only issue 13's target: N unseen-style line-ups with the default solver "
        "against one exact line-up (time, route, estimate, deviations)",
    )
    ap.add_argument("--no-compare", action="store_true")
    ap.add_argument("--no-write", action="store_true", help="do not update docs/")
    ap.add_argument("--threads", default="", help="BLAS threads (default: 1 if overloaded)")
    args = ap.parse_args(argv)
    if args.smoke:
        knight = load_mesh(SHARED / "libigl-tutorial-data" / "decimated-knight.off")
        fam = smooth_family(knight, 5)
        w = MixWeights(content_band=(0, 20), style_band=(20, 300))
        with tempfile.TemporaryDirectory(prefix="lineup-bench-") as tmp:
            rows = bench_mesh(
                "knight", knight, fam, dense=True, cache_dir=Path(tmp), weights=w, basis_ks=(20,)
            )
            rows += bench_mesh(
                "knight-nd", knight, fam, dense=False, cache_dir=Path(tmp), weights=w,
                basis_ks=(20,),
            )  # fmt: skip
            cmp = compare_own_shared(knight, fam, BasisCache(Path(tmp) / "c"), w, png=None)
        print(table(rows))
        print(compare_table(cmp))
        return 0
    paths = sorted(UMETANI.glob("*.obj"))
    if len(paths) < 6:
        print(f"Umetani cars not found in {UMETANI}", file=sys.stderr)
        return 2
    cars = [load_mesh(p) for p in paths]
    style, protos = cars[0], {c.name[:8]: c for c in cars[1:]}
    if args.only_a:
        return only_a(style, protos, args.only_a)
    if args.only_b:
        return only_b(style, protos, args.only_b)
    if args.only_compare:
        with tempfile.TemporaryDirectory(prefix="lineup-bench-c-") as tmp:
            cmp = compare_own_shared(style, protos, BasisCache(LocalStore(tmp)))
        print(compare_table(cmp))
        if not args.no_write:
            write_docs(compare_table(cmp), "compare")
            out = DOCS / "spectral-bench.json"
            data = json.loads(out.read_text()) if out.exists() else {}
            data["own_vs_shared"] = cmp
            out.write_text(json.dumps(data, indent=1))
        return 0
    rows: list[Row] = []
    comparison = None
    with tempfile.TemporaryDirectory(prefix="lineup-bench-") as tmp:
        tmpd = Path(tmp)
        rows += bench_mesh("car", style, protos, dense=True, cache_dir=tmpd)
        if not args.no_compare:
            log("own vs shared comparison (two dense k=3000 bases)")
            try:
                comparison = compare_own_shared(
                    style, protos, BasisCache(LocalStore(tmpd / "car-run1"))
                )
                log("\n" + compare_table(comparison))
            except Exception as exc:  # never lose the timing table to the comparison
                log(f"comparison failed: {type(exc).__name__}: {exc}")
        if not args.no_armadillo and ARMADILLO.is_file():
            arm = load_mesh(ARMADILLO)
            rows += bench_mesh("armadillo", arm, smooth_family(arm, 5), dense=False, cache_dir=tmpd)
    md = table(rows)
    print(md)
    if not args.no_write:
        import platform

        meta = {
            "date_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime()),
            "cpus": os.cpu_count(),
            "load_avg": os.getloadavg(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "blas_threads": _THREADS or "default",
        }
        (DOCS / "spectral-bench.json").write_text(
            json.dumps({"meta": meta, "rows": rows, "own_vs_shared": comparison}, indent=1)
        )
        load = ", ".join(f"{x:.1f}" for x in meta["load_avg"])  # type: ignore[union-attr]
        write_docs(
            md + f"\n\n_Run {meta['date_utc']} UTC, load average {load}, "
            f"BLAS threads: {meta['blas_threads']}._"
        )
        if comparison is not None:
            write_docs(compare_table(comparison), "compare")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
