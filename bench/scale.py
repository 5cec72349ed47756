"""Large families: the built-in cars subdivided to 24k ... 1.56M vertices (issue 13).

One table per size (6k, 25k, 100k, 400k, 1.6M = the built-in family subdivided 0..4
times by ``lineup.spectral.multilevel.subdivide``; style car ``gt``, the five
prototypes, the paper's bands [0, 100) / [100, 3000), default ``route="auto"``):

* prototype-set preparation (``prepare_prototypes``: the bases a line-up reads, into a
  fresh cache);
* a new style's line-up (``style_lineup``, unseen style, prepared family);
* writing the line-up GLB;
* a preview re-mix per member (``Remixer`` on the level's bases -- content k = 100,
  the style's k = 3000 from one dense solve of the 6k level, computed once, read back
  memory-mapped -- prolongated to the fine mesh): moving the style band's lower edge
  (a pass over the band's eigenvectors) and moving the style gain alone;
* peak RSS of the process that ran the size (each size runs in its own process);
* the error against the exact route where it can be computed: at 6k the exact line-up
  (dense k = 3000 style solve); at 25k the fine-level fast route on the 24k mesh itself
  against the prolongated 6k-level result (how much the answer moves with the level);
* the baseline in the same run: ``scipy.sparse.linalg.eigsh`` shift-invert, k = 100, of
  the fine style mesh (up to ``--baseline-max`` vertices; it factorises the whole mesh).

``--family permuted``: the same meshes with their vertex order permuted (one fixed
random permutation per size, faces renumbered) -- a family that is *not* a detected
subdivision, so it runs on a decimated level (``multilevel.decimated_level``). Its
tables add the level's construction and fit error and the deviation from the
subdivision route on the un-permuted family (same surfaces), and at 25k from the 24k
fine-level fast route; its re-mix rows use bases of the decimated level's real shape,
mass and keys but synthetic eigenvector values (as ``bench/storage.py``: the costs
depend on the shapes only, and a dense k = 3000 solve per size's own level would take
~3 min each). ``--family loop``: the built-in cars refined by Loop subdivision
(``trimesh.remesh.subdivide_loop``: a smooth surface off the base's flat triangles,
other face layout, so a decimated level too); no subdivision-route reference.

Usage::

    python bench/scale.py [--quick] [--sizes 6k,25k,100k,400k,1.6M] [--baseline-max 400k]
                          [--family nested|permuted|loop] [--no-write]

``--quick``: sizes 6k and 100k, no exact line-up, no re-mix basis, no level check.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

DOCS = REPO / "docs"
SIZES = {"6k": 0, "25k": 1, "100k": 2, "400k": 3, "1.6M": 4}


def _parse_size(text: str) -> int:
    t = text.strip().lower()
    mult = {"k": 1_000, "m": 1_000_000}.get(t[-1:], 1)
    return int(float(t[:-1] if mult > 1 else t) * mult)


def _timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _deviation(members: list, ref: list, perm: Any = None) -> Any:
    """Per-vertex |a - b| / diagonal over a line-up (``perm``: ref's vertex order -> a's)."""
    import numpy as np

    return np.concatenate([
        np.linalg.norm(a.mesh.vertices - (b.mesh.vertices if perm is None
                                          else b.mesh.vertices[perm]), axis=1) / b.mesh.diagonal
        for a, b in zip(members, ref, strict=True)
    ])


def _stats(dev: Any) -> str:
    import numpy as np

    return (f"max {dev.max():.2e}, median {np.median(dev):.2e}, "
            f"RMS {np.sqrt(np.mean(dev ** 2)):.2e}")


def run_one(level: int, work: Path, remix_dir: Path, quick: bool, baseline_max: int,
            family: str = "nested") -> dict:
    """Everything for one size, in this process (its peak RSS is the size's)."""
    import numpy as np

    from lineup import cars
    from lineup.gltf import lineup_to_glb
    from lineup.mesh import Mesh
    from lineup.spectral import BasisCache, MixWeights, Remixer, compute_basis
    from lineup.spectral import multilevel as ml
    from lineup.spectral.lineup import prepare_prototypes, style_lineup
    from lineup.store import LocalStore

    rows: list[tuple[str, str, str]] = []
    t_build0 = time.perf_counter()
    protos = cars.prototype_family()
    style = cars.car("gt")
    if family == "loop":
        from trimesh.remesh import subdivide_loop

        def loop(m: Any) -> Any:
            V, F = subdivide_loop(m.vertices, m.faces, iterations=level) if level else (
                m.vertices, m.faces)
            return Mesh(V, F, m.name)

        protos = {k: loop(v) for k, v in protos.items()}
        style = loop(style)
    else:
        for _ in range(level):
            protos = {k: ml.subdivide(v, name=k) for k, v in protos.items()}
            style = ml.subdivide(style, name="gt")
    n = style.n_vertices
    decimated_family = family != "nested"
    perm = None
    if family == "permuted":
        # one fixed permutation per size: new vertex i is old vertex perm[i]
        perm = np.random.default_rng(13).permutation(n)
        inv = np.argsort(perm)

        def permuted(m: Any) -> Any:
            return Mesh(m.vertices[perm], inv[m.faces], m.name)

        protos = {k: permuted(v) for k, v in protos.items()}
        style = permuted(style)

        def unpermuted(m: Any) -> Any:
            # exactly the subdivided mesh again: V[perm][inv] = V, perm[inv[F]] = F
            return Mesh(m.vertices[inv], perm[m.faces], m.name)
    how = {"nested": "subdivide", "permuted": "subdivide, permute the vertices",
           "loop": "Loop-subdivide"}[family]
    rows.append((f"build the family ({how})", f"{time.perf_counter() - t_build0:.2f} s",
                 f"{len(protos)} prototypes + style, {style.n_faces} faces each"))
    w = MixWeights()
    cache = BasisCache(LocalStore(work / f"cache-{family}-{level}"))
    if decimated_family and n > ml.MULTILEVEL_MIN_N:
        # the decimated level alone (prepare_prototypes builds it first and stores it)
        top = ml.band_top(w, n)
        assert top is not None
        t_lv, lv = _timed(lambda: ml.decimated_level(protos[next(iter(protos))],
                                                     ml.COARSE_MIN_MODES_RATIO * top, cache=cache))
        ml._MEMO.clear()  # prepare_prototypes reads it back from the cache, as a worker would
        rows.append(("decimated level (built once, stored in the cache)", f"{t_lv:.2f} s",
                     f"{lv.coarse.n_vertices} vertices; fine surface to the coarse one: max "
                     f"{lv.error['max']:.1e}, RMS {lv.error['rms']:.1e} of the diagonal"))
    t_prep, prep = _timed(lambda: prepare_prototypes(protos, w, cache=cache))
    rows.append(("prototype-set preparation", f"{t_prep:.2f} s",
                 f"k = {prep['k']} on the {prep['level_vertices']}-vertex level"))
    t_line, members = _timed(lambda: style_lineup(style, protos, w, cache=cache))
    ex = members[0].extras
    note = (f"route {ex.get('route')}, filter {ex.get('filter')}, degree {ex.get('degree')}, "
            f"estimate {ex.get('error_estimate', 0):.1e} of the diagonal")
    if "level" in ex:
        note += f", on the {ex['level']['vertices']}-vertex {ex['level']['kind']} level"
    rows.append(("new style's line-up (5 members, auto)", f"{t_line:.2f} s", note))
    t_glb, glb = _timed(lambda: lineup_to_glb(members))
    rows.append(("line-up GLB", f"{t_glb:.2f} s", f"{len(glb) / 2**20:.0f} MB"))
    del glb
    # the peak so far is the family's, its preparation and its line-up; the references
    # below (another line-up, re-mix bases) come after
    rss_lineup = _rss_mb()
    result: dict[str, Any] = {"n": n, "level": level, "family": family, "prep_s": t_prep,
                              "lineup_s": t_line, "glb_s": t_glb, "route": ex,
                              "rss_lineup_mb": rss_lineup}
    if perm is not None and "level" in ex:
        # same surfaces, un-permuted: the subdivision route's line-up (own cache)
        sub_cache = BasisCache(LocalStore(work / f"cache-nested-for-permuted-{level}"))
        nested = {k: unpermuted(v) for k, v in protos.items()}
        prepare_prototypes(nested, w, cache=sub_cache)
        ref = style_lineup(unpermuted(style), nested, w, cache=sub_cache)
        del nested
        dev = _deviation(members, ref, perm)
        rows.append(("decimated vs subdivision route (6082-vertex base): deviation / diagonal",
                     "", _stats(dev)))
        result.update(sub_dev_max=float(dev.max()), sub_dev_median=float(np.median(dev)))
        del ref
    lvl = ml.level_for(style, w, n, cache) or None
    style_l = lvl.restrict(style) if lvl else style
    P = lvl.P if lvl else None
    if not quick:
        remix_cache = BasisCache(LocalStore(remix_dir))
        if decimated_family:
            sys.path.insert(0, str(REPO / "bench"))
            from storage import _synthetic_basis

            t_sb, sb = _timed(lambda: _synthetic_basis(style_l, 3000, 2))
            rows.append(("style basis k=3000 for the re-mix (synthetic values)",
                         f"{t_sb:.2f} s", f"{style_l.n_vertices}-vertex level, float32"))
        else:
            t_sb, sb = _timed(lambda: remix_cache.get_or_compute(style_l, 3000))
            rows.append(("style basis k=3000 for the re-mix (once)", f"{t_sb:.2f} s",
                         f"{style_l.n_vertices}-vertex level, float32, cached"))
        name0, p0 = next(iter(protos.items()))
        p0_l = lvl.restrict(p0) if lvl else p0
        cb = cache.get(p0_l, 100)
        assert cb is not None
        r = Remixer(cb, p0_l.vertices, sb, style_l.vertices, prolongation=P)
        # two kinds of slider move: a band edge (a new pass over the band's
        # eigenvectors) and the style gain alone (the Remixer reuses its gain-1 parts)
        times, gain_times = [], []
        for i in range(11):
            t, V = _timed(lambda i=i: r.mix(MixWeights(content_band=(0, 100),
                                                       style_band=(95 + i, 3000))))
            times.append(t)
        r.mix(w)  # the paper's bands, then only the gain moves
        for g in np.linspace(0.5, 1.5, 11):
            t, _ = _timed(lambda g=g: r.mix(MixWeights(style_gain=float(g))))
            gain_times.append(t)
        assert V.shape == (n, 3)
        t_remix, t_gain = statistics.median(times), statistics.median(gain_times)
        prolong = ", prolongated" if P is not None else ""
        rows.append(("preview re-mix per member (Remixer), band edge moved",
                     f"{t_remix * 1e3:.1f} ms", "median of 11, style band from 95..105" + prolong))
        rows.append(("preview re-mix per member (Remixer), style gain moved",
                     f"{t_gain * 1e3:.1f} ms", "median of 11, gain-1 parts reused" + prolong))
        result["remix_s"], result["remix_gain_s"] = t_remix, t_gain
        if level == 0 and not decimated_family:
            t_ex, exact = _timed(lambda: style_lineup(style, protos, w, route="exact",
                                                      cache=remix_cache))
            dev = np.concatenate([
                np.linalg.norm(a.mesh.vertices - b.mesh.vertices, axis=1) / b.mesh.diagonal
                for a, b in zip(members, exact, strict=True)
            ])
            rows.append(("exact line-up (dense k=3000 style solve cached above)",
                         f"{t_ex:.2f} s", ""))
            rows.append(("auto vs exact: deviation / diagonal", "",
                         f"max {dev.max():.2e}, median {np.median(dev):.2e}"))
            result.update(dev_max=float(dev.max()), dev_median=float(np.median(dev)))
        if level == 1:
            saved = ml.MULTILEVEL_MIN_N
            ml.MULTILEVEL_MIN_N = 10**9
            try:
                t_f, fine = _timed(lambda: style_lineup(style, protos, w, cache=cache))
            finally:
                ml.MULTILEVEL_MIN_N = saved
            dev = np.concatenate([
                np.linalg.norm(a.mesh.vertices - b.mesh.vertices, axis=1) / b.mesh.diagonal
                for a, b in zip(members, fine, strict=True)
            ])
            fx = fine[0].extras
            rows.append(("fine-level fast route on the 24k mesh itself", f"{t_f:.2f} s",
                         f"estimate {fx.get('error_estimate', 0):.1e}, degree {fx.get('degree')}"))
            what = "decimated level" if decimated_family else "6k-level"
            rows.append((f"{what} (prolongated) vs 24k-level: deviation / diagonal", "",
                         _stats(dev)))
            result.update(level_dev_max=float(dev.max()), level_dev_median=float(np.median(dev)))
    if n <= baseline_max:
        t_b, _ = _timed(lambda: compute_basis(style, 100, eigensolver="eigsh"))
        rows.append(("baseline: scipy eigsh shift-invert k=100 of the fine style",
                     f"{t_b:.2f} s", f"line-up / baseline = {t_line / t_b:.3f}"))
        result["baseline_s"] = t_b
    else:
        rows.append(("baseline: scipy eigsh shift-invert k=100 of the fine style", "not run",
                     f"n > --baseline-max {baseline_max}"))
    rows.append(("peak RSS up to the line-up and its GLB", f"{rss_lineup / 1024:.2f} GB",
                 "the family, its preparation and the new style's line-up"))
    rss = _rss_mb()
    rows.append(("peak RSS of this size's process", f"{rss / 1024:.2f} GB",
                 "with the references and re-mix rows"))
    result["rss_mb"] = rss
    result["rows"] = rows
    return result


def table(res: dict) -> str:
    run = f" — run {res['run']}" if res.get("run") else ""
    fam = res.get("family", "nested")
    how = {"nested": "subdivided", "permuted": "subdivided", "loop": "Loop-subdivided"}[fam]
    how = f"built-in cars {how} {res['level']}×" + (", vertices permuted" if fam == "permuted"
                                                   else "")
    lines = [f"**n = {res['n']}** ({how}){run}", "",
             "| what | time / size | notes |", "|---|---:|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in res["rows"]]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--sizes", default=None, help="comma list of 6k,25k,100k,400k,1.6M")
    ap.add_argument("--baseline-max", default="400k")
    ap.add_argument("--family", choices=("nested", "permuted", "loop"), default="nested")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--one", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--work", type=Path, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    baseline_max = _parse_size(args.baseline_max)
    if args.one is not None:
        res = run_one(args.one, args.work, args.work / "remix", args.quick, baseline_max,
                      args.family)
        print("RESULT " + json.dumps(res))
        return 0
    default = "6k,100k" if args.quick else ",".join(SIZES)
    sizes = [s.strip() for s in (args.sizes or default).split(",")]
    bad = [s for s in sizes if s not in SIZES]
    if bad:
        ap.error(f"unknown sizes {bad}; use {', '.join(SIZES)}")
    results = []
    with tempfile.TemporaryDirectory(prefix="lineup-scale-") as tmp:
        work = Path(tmp)
        for s in sizes:
            cmd = [sys.executable, __file__, "--one", str(SIZES[s]), "--work", str(work),
                   "--baseline-max", args.baseline_max, "--family", args.family]
            cmd += ["--quick"] if args.quick else []
            print(f"== {s} ...", flush=True)
            proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ))
            line = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")]
            if proc.returncode or not line:
                print(proc.stdout[-2000:], proc.stderr[-4000:], file=sys.stderr)
                return 1
            res = json.loads(line[-1][7:])
            results.append(res)
            print(table(res), "\n", flush=True)
    stamp = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    for r in results:
        r["run"] = f"{stamp}, load average {load}{', --quick' if args.quick else ''}"
    print("\n\n".join(table(r) for r in results))
    if not args.no_write:
        # sizes run now replace their earlier entries; the others are kept, so one size
        # can be re-measured without re-running the rest
        path = DOCS / "scale-bench.json"
        kept = json.loads(path.read_text()) if path.exists() else []
        now = {(args.family, r["n"]) for r in results}
        every = [r for r in kept if (r.get("family", "nested"), r["n"]) not in now] + results
        every.sort(key=lambda r: (r.get("family", "nested") != "nested", r["n"]))
        path.write_text(json.dumps(every, indent=1) + "\n")
        results = [r for r in every if r.get("family", "nested") == args.family]
        body = "\n\n".join(table(r) for r in results)
        doc = DOCS / "spectral.md"
        text = doc.read_text()
        tag = "scale" if args.family == "nested" else f"scale-{args.family}"
        a, b = f"<!-- {tag}:start -->", f"<!-- {tag}:end -->"
        if a in text and b in text:
            head, rest = text.split(a, 1)
            _, tail = rest.split(b, 1)
            doc.write_text(f"{head}{a}\n{body}\n{b}{tail}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
