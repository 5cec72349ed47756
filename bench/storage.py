"""Cached bases memory-mapped vs decoded, preview re-mix at 100k, GLB writer memory
(issue 13: "memory-mapped bases so preview stays fast; GLB members written without
copies").

Three measurements, all in one run (ratios are what to read; the machine is shared):

1. **A basis hit** (``BasisCache.get``) of the bases a 100k preview reads -- the
   6082-vertex level of the built-in cars subdivided twice, content k = 100 and style
   k = 3000 (70 MiB of float32) -- memory-mapped (``LocalStore``, the default) vs decoded
   into memory (``BasisCache(mmap=False)``, what every hit did before): load time
   (median of 7, warm page cache) and, each mode in fresh processes, the resident
   memory after the hit and after the first re-mix (anonymous = process heap; file =
   mapped page cache, shared between processes and reclaimable).
2. **A preview re-mix per member at 100k** (``Remixer`` on those bases, paper bands,
   prolongated to the 97282-vertex mesh): the first preview of a pair (hit +
   projections + one mix: what ``POST /v1/preview`` costs cold) and slider moves
   (median of 11) -- the style band's lower edge (95..105: a new pass over the band's
   eigenvectors) and the style gain alone (the Remixer's gain-1 parts are reused),
   mapped vs decoded.
3. **The GLB writer** on members of 389122 vertices (the cars subdivided 3 times):
   ``tracemalloc`` peak of ``lineup_to_glb`` (bytes) and ``write_lineup_glb`` (to a
   file), 1 and 5 members, against the file size -- and the same for the writer of
   ``--glb-baseline`` (default ``107226a``, the writer before it was streamed), in
   the same run.

The bases of (1)-(2) have the real shapes, mass and cache keys, but **synthetic
eigenvector values** (seeded Gaussian): load, mapping and re-mix costs depend on the
shapes only, and the dense k = 3000 solve they replace takes ~3 min on this machine
(``bench/scale.py`` runs the real one). Equality of the mapped and decoded mixes is
checked bit for bit.

Usage::

    python bench/storage.py [--no-write] [--skip-glb] [--glb-baseline REV]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

DOCS = REPO / "docs"
MARK_A, MARK_B = "<!-- storage:start -->", "<!-- storage:end -->"


def _rss_mb() -> dict[str, float]:
    """Current resident memory, anonymous and file-backed (Linux /proc)."""
    out = {}
    for line in Path("/proc/self/status").read_text().splitlines():
        key, _, val = line.partition(":")
        if key in ("VmRSS", "RssAnon", "RssFile"):
            out[key] = float(val.split()[0]) / 1024.0
    return out


def _family(levels: int) -> tuple[Any, Any, Any]:
    """(content, style, Level) of the built-in cars subdivided ``levels`` times."""
    from lineup import cars
    from lineup.spectral import MixWeights
    from lineup.spectral import multilevel as ml

    content, style = cars.car("sedan"), cars.car("gt")
    for _ in range(levels):
        content, style = ml.subdivide(content, "sedan"), ml.subdivide(style, "gt")
    level = ml.level_for(style, MixWeights(), style.n_vertices)
    return content, style, level


def _synthetic_basis(mesh: Any, k: int, seed: int) -> Any:
    """A basis of ``mesh``'s real shape, mass and cache key, random eigenvectors."""
    import numpy as np

    from lineup.spectral.basis import Basis, basis_key
    from lineup.spectral.laplacian import operator

    op = operator(mesh, "cotangent", "voronoi")
    rng = np.random.default_rng(seed)
    E = rng.standard_normal((mesh.n_vertices, k), dtype=np.float32) / np.sqrt(op.mass.sum())
    return Basis(
        eigenvalues=np.sort(rng.uniform(0.0, 1e4, k)),
        eigenvectors=E,
        mass=op.mass,
        laplacian="cotangent",
        mass_kind="voronoi",
        key=basis_key(mesh, k, "cotangent", "voronoi"),
        n=mesh.n_vertices,
        n_modes=mesh.n_vertices,
        topology_id=mesh.topology_id,
        solver="synthetic",
    )


def prepare(cache_dir: Path) -> None:
    """Store the two synthetic bases of the 100k preview's coarse level."""
    from lineup.spectral import BasisCache
    from lineup.store import LocalStore

    content, style, level = _family(2)
    cache = BasisCache(LocalStore(cache_dir))
    cache.put(_synthetic_basis(level.restrict(content), 100, 1))
    cache.put(_synthetic_basis(level.restrict(style), 3000, 2))


def one_mode(cache_dir: Path, mmap: bool) -> dict[str, Any]:
    """Hit, first preview and slider moves in this (fresh) process."""
    import numpy as np

    from lineup.spectral import BasisCache, MixWeights, Remixer
    from lineup.spectral.cache import is_mapped
    from lineup.store import LocalStore

    content, style, level = _family(2)
    cl, sl = level.restrict(content), level.restrict(style)
    cache = BasisCache(LocalStore(cache_dir), mmap=mmap)
    rss0 = _rss_mb()
    # the first preview of a pair, cold in this process: two hits, the projections
    # (they read every page of both bases) and one mix
    t0 = time.perf_counter()
    bc, bs = cache.get(cl, 100), cache.get(sl, 3000)
    t_hit = time.perf_counter() - t0
    assert bc is not None and bs is not None and is_mapped(bs) == mmap
    rss_hit = _rss_mb()
    r = Remixer(bc, cl.vertices, bs, sl.vertices, prolongation=level.P)
    V = r.mix(MixWeights())
    t_first = time.perf_counter() - t0
    rss_mix = _rss_mb()
    # slider moves: the style gain alone (the Remixer reuses its gain-1 parts) and the
    # style band's lower edge (a new reconstruction over the band's eigenvectors)
    gain_moves, band_moves = [], []
    for i in range(11):
        t1 = time.perf_counter()
        r.mix(MixWeights(content_band=(0, 100), style_band=(95 + i, 3000)))
        band_moves.append(time.perf_counter() - t1)
    r.mix(MixWeights())  # the paper's bands, then only the gain moves
    for g in np.linspace(0.5, 1.5, 11):
        t1 = time.perf_counter()
        V = r.mix(MixWeights(style_gain=float(g)))
        gain_moves.append(time.perf_counter() - t1)
    # hit latency alone, repeated (each call opens / maps or reads the file anew)
    hits = []
    for _ in range(7):
        t1 = time.perf_counter()
        cache.get(sl, 3000)
        hits.append(time.perf_counter() - t1)
    return {
        "mmap": mmap,
        "n": int(V.shape[0]),
        "level_n": cl.n_vertices,
        "hit_first_s": t_hit,
        "hit_style_median_s": statistics.median(hits),
        "first_preview_s": t_first,
        "remix_median_s": statistics.median(band_moves),
        "gain_median_s": statistics.median(gain_moves),
        "rss_before": rss0,
        "rss_after_hit": rss_hit,
        "rss_after_mix": rss_mix,
        "digest": float(np.asarray(V, dtype=np.float64).sum()),
        "V_head": [float(x) for x in np.asarray(V).ravel()[:64]],
        "style_basis_mb": bs.eigenvectors.nbytes / 2**20,
    }


def glb_peaks() -> list[dict[str, Any]]:
    """tracemalloc peaks of the GLB writer on 389k-vertex members."""
    from lineup import gltf
    from lineup.mesh import LineupMember

    content, style, _ = _family(3)
    rows = []
    for count in (1, 5):
        members = [
            LineupMember(f"m{i}", style.with_vertices(style.vertices, name=f"m{i}"), content, {})
            for i in range(count)
        ]
        for m in members:  # cached properties computed outside the measurement
            _ = m.mesh.geometry_hash, m.mesh.topology_id
        _ = content.geometry_hash
        for how in ("bytes", "stream"):
            if how == "stream" and not hasattr(gltf, "write_lineup_glb"):
                continue
            tracemalloc.start()
            t0 = time.perf_counter()
            if how == "bytes":
                size = len(gltf.lineup_to_glb(members))
            else:
                with tempfile.TemporaryFile() as fh:
                    size = gltf.write_lineup_glb(fh, members)
            dt = time.perf_counter() - t0
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
            rows.append(
                {
                    "members": count,
                    "n": style.n_vertices,
                    "how": how,
                    "size": size,
                    "peak": peak,
                    "seconds": dt,
                }
            )
    return rows


def _fmt_rss(r: dict[str, float]) -> str:
    return f"{r.get('RssAnon', 0):.0f} anon + {r.get('RssFile', 0):.0f} file MB"


def report(
    modes: dict[bool, dict[str, Any]],
    glb: list[dict[str, Any]],
    stamp: str,
    baseline: str | None = None,
) -> str:
    m, d = modes[True], modes[False]
    lines = [
        f"Run {stamp}.",
        "",
        f"**Basis hit and preview at n = {m['n']}** (bases of the {m['level_n']}-vertex "
        f"level: content k = 100, style k = 3000 = {m['style_basis_mb']:.0f} MB float32; "
        "each mode in two fresh processes, in the order mapped, decoded, decoded, mapped; "
        "times: the better of the two, memory: the first; MB = MiB)",
        "",
        "| what | mapped (default) | decoded (`mmap=False`) | decoded / mapped |",
        "|---|---:|---:|---:|",
    ]

    def row(label: str, key: str, scale: float = 1e3, unit: str = "ms") -> None:
        a, b = m[key] * scale, d[key] * scale
        lines.append(f"| {label} | {a:.2f} {unit} | {b:.2f} {unit} | {b / a:.1f} |")

    row("first hit of both bases (cold in the process, warm page cache)", "hit_first_s")
    row("a hit of the k = 3000 style basis (median of 7)", "hit_style_median_s")
    row("first preview of the pair (hits + projections + one mix)", "first_preview_s")
    row("re-mix per member, band edge moved (median of 11)", "remix_median_s")
    row("re-mix per member, style gain moved (median of 11)", "gain_median_s")
    for label, key in (
        ("resident after the hits", "rss_after_hit"),
        ("resident after the first mix", "rss_after_mix"),
    ):
        da = {k: m[key][k] - m["rss_before"][k] for k in m[key]}
        db = {k: d[key][k] - d["rss_before"][k] for k in d[key]}
        lines.append(f"| {label} (growth) | {_fmt_rss(da)} | {_fmt_rss(db)} | |")
    same = (
        "bit-identical"
        if m["V_head"] == d["V_head"] and m["digest"] == d["digest"]
        else ("DIFFERENT")
    )
    lines.append(f"| mapped vs decoded mix | | | {same} |")
    if glb:
        lines += [
            "",
            f"**GLB writer** (`tracemalloc` peak; members of {glb[0]['n']} vertices)",
            "",
            "| members | how | file | peak | peak / file | time |",
            "|---:|---|---:|---:|---:|---:|",
        ]
        for g in glb:
            how = "`lineup_to_glb` (bytes)" if g["how"] == "bytes" else "`write_lineup_glb` (file)"
            if g.get("before"):
                how = f"before (`{baseline}`): `lineup_to_glb`"
            lines.append(
                f"| {g['members']} | {how} | {g['size'] / 2**20:.1f} MB | "
                f"{g['peak'] / 2**20:.1f} MB | {g['peak'] / g['size']:.2f} | "
                f"{g['seconds']:.2f} s |"
            )
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--skip-glb", action="store_true")
    ap.add_argument(
        "--glb-baseline",
        default="107226a",
        metavar="REV",
        help="git revision whose GLB writer is measured too (the writer before "
        "it was streamed; '' to skip)",
    )
    ap.add_argument("--one", choices=("prepare", "mmap", "decode", "glb"), help=argparse.SUPPRESS)
    ap.add_argument("--dir", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        if args.one == "prepare":
            prepare(args.dir)
            res: Any = {}
        elif args.one == "glb":
            res = glb_peaks()
        else:
            res = one_mode(args.dir, args.one == "mmap")
        print("RESULT " + json.dumps(res))
        return 0

    def sub(what: str, d: Path, script: str = __file__) -> Any:
        proc = subprocess.run(
            [sys.executable, script, "--one", what, "--dir", str(d)], capture_output=True, text=True
        )
        line = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")]
        if proc.returncode or not line:
            print(proc.stdout[-2000:], proc.stderr[-4000:], file=sys.stderr)
            raise SystemExit(1)
        return json.loads(line[-1][7:])

    with tempfile.TemporaryDirectory(prefix="lineup-storage-") as tmp:
        d = Path(tmp)
        sub("prepare", d)
        # two processes per mode, in the order mapped, decoded, decoded, mapped (the
        # machine's load drifts); each time the better of the two, RSS of the first
        runs = [sub(w, d) for w in ("mmap", "decode", "decode", "mmap")]
        modes = {}
        for first, second in ((runs[0], runs[3]), (runs[1], runs[2])):
            best = dict(first)
            for key in (
                "hit_first_s",
                "hit_style_median_s",
                "first_preview_s",
                "remix_median_s",
                "gain_median_s",
            ):
                best[key] = min(first[key], second[key])
            modes[first["mmap"]] = best
        glb = [] if args.skip_glb else sub("glb", d)
        if glb and args.glb_baseline:
            # the same measurement on the library of another revision (this script is
            # copied next to it, so it imports that revision's lineup)
            old = d / "baseline"
            (old / "bench").mkdir(parents=True)
            tar = subprocess.run(
                ["git", "-C", str(REPO), "archive", args.glb_baseline, "lineup"],
                capture_output=True,
                check=True,
            ).stdout
            subprocess.run(["tar", "-x", "-C", str(old)], input=tar, check=True)
            (old / "bench" / "storage.py").write_text(Path(__file__).read_text())
            before = sub("glb", d, str(old / "bench" / "storage.py"))
            glb = [{**g, "before": True} for g in before] + glb
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    stamp = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()) + f", load average {load}"
    text = report(modes, glb, stamp, args.glb_baseline)
    print(text)
    if not args.no_write:
        doc = DOCS / "spectral.md"
        body = doc.read_text()
        if MARK_A in body and MARK_B in body:
            head, rest = body.split(MARK_A, 1)
            _, tail = rest.split(MARK_B, 1)
            doc.write_text(f"{head}{MARK_A}\n{text}\n{MARK_B}{tail}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
