"""A band to the top on a large non-subdivision family: the level's low band + the fine
detail, against the fine-level shift-invert solve (issue 22).

The README's look for the cars -- ``method="spectral-shared"``, content ``[0, 100)``,
style ``[100, null]`` -- on the built-in family subdivided 2 or 3 times (97k / 389k
vertices) with its vertices permuted (``bench/scale.py --family permuted``: not a
detected subdivision, so it gets a decimated level). Per size, in its own process:

* the new route (``multilevel.lift``): ``mix`` of one prototype with the style car
  ``gt``, cold (no cache: the level is decimated in the process, the level's k = 100
  basis solved); then with a cache: the level built and stored once, the prototype
  set prepared (k = 100 on the level), a new style's line-up of the five prototypes
  (shared basis: no solve at all) and the same with ``method="spectral"`` (the
  style's own k = 100 on the level);
* the baseline in the same run: the same ``mix`` with ``route="exact"`` -- the fine
  mesh's own k = 100 ``eigsh`` shift-invert (what every band to the top ran before),
  up to ``--baseline-max`` vertices; a line-up by that route also solves each
  prototype (5 x this, on preparation);
* the deviation of the new route from the exact fine answer, per vertex ``|V - V_exact|``
  over the bbox diagonal: median / max / RMS, next to how far the mix moved the
  prototype (the size of the answer);
* peak RSS of the size's process.

Usage::

    python bench/band_top.py [--sizes 100k,400k] [--baseline-max 400k] [--own-max 100k]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

SIZES = {"25k": 1, "100k": 2, "400k": 3}


# the size parser and the timer of bench/scale.py (this script's sibling)
sys.path.insert(0, str(Path(__file__).resolve().parent))
from scale import _parse_size, _timed  # noqa: E402


def _family(level: int) -> tuple[dict, Any]:
    """The built-in prototypes and ``gt``, subdivided ``level`` times, vertices permuted
    (the permutation of ``bench/scale.py --family permuted``)."""
    import numpy as np

    from lineup import cars
    from lineup.mesh import Mesh
    from lineup.spectral import multilevel as ml

    protos = cars.prototype_family()
    style = cars.car("gt")
    for _ in range(level):
        protos = {k: ml.subdivide(v, name=k) for k, v in protos.items()}
        style = ml.subdivide(style, name="gt")
    perm = np.random.default_rng(13).permutation(style.n_vertices)
    inv = np.argsort(perm)

    def permuted(m: Any) -> Any:
        return Mesh(m.vertices[perm], inv[m.faces], m.name)

    return {k: permuted(v) for k, v in protos.items()}, permuted(style)


def _dev(a: Any, b: Any, diag: float) -> Any:
    import numpy as np

    return np.linalg.norm(a - b, axis=1) / diag


def _stats(d: Any) -> str:
    import numpy as np

    return f"median {np.median(d):.2e}, max {d.max():.2e}, RMS {np.sqrt(np.mean(d**2)):.2e}"


def run_one(level: int, work: Path, baseline_max: int, own_max: int) -> dict:
    import numpy as np

    from lineup.spectral import BasisCache, MixWeights
    from lineup.spectral import multilevel as ml
    from lineup.spectral.lineup import prepare_prototypes, style_lineup
    from lineup.spectral.mixing import mix
    from lineup.store import LocalStore

    rows: list[tuple[str, str, str]] = []
    protos, style = _family(level)
    name0, p0 = next(iter(protos.items()))
    n, diag = style.n_vertices, p0.diagonal
    w = MixWeights(content_band=(0, 100), style_band=(100, None))
    shared = {"method": "spectral-shared"}
    res: dict[str, Any] = {"n": n, "level": level}

    t_cold, (V_new, info) = _timed(lambda: mix(p0, style, w, return_info=True, **shared))
    lv = info["level"]
    rows.append(("new route: mix, cold (level decimated + its k=100 solved in process)",
                 f"{t_cold:.2f} s", f"route {info['route']} on the {lv['vertices']}-vertex "
                 f"{lv['kind']} level (fit error max {lv['error']['max']:.1e}, RMS "
                 f"{lv['error']['rms']:.1e}), low modes {lv['band_to_top']['low_modes']}, "
                 "high band = the fine mesh's own"))
    res["cold_s"] = t_cold
    ml._MEMO.clear()  # from here on the level comes from the cache, as in a worker
    cache = BasisCache(LocalStore(work / f"cache-{level}"))
    t_lv, lvl = _timed(lambda: ml.level_for(p0, w, n, cache))
    ml._MEMO.clear()
    rows.append(("decimated level, built once and stored", f"{t_lv:.2f} s",
                 f"{lvl.coarse.n_vertices} vertices"))
    t_prep, prep = _timed(lambda: prepare_prototypes(protos, w, cache=cache, **shared))
    rows.append(("prototype-set preparation (5 x k=100 on the level)", f"{t_prep:.2f} s",
                 f"level {prep['level_vertices']} vertices"))
    t_line, members = _timed(lambda: style_lineup(style, protos, w, cache=cache, **shared))
    rows.append(("new route: new style's line-up, 5 members (shared basis)", f"{t_line:.2f} s",
                 "prepared family: no eigensolve"))
    t_own, _ = _timed(lambda: style_lineup(style, protos, w, cache=cache))
    rows.append(("new route: new style's line-up, 5 members (own bases)", f"{t_own:.2f} s",
                 "the style's k=100 on the level"))
    res.update(level_s=t_lv, prep_s=t_prep, lineup_s=t_line, lineup_own_s=t_own)
    same = float(np.abs(members[0].mesh.vertices - V_new).max() / diag)
    res["lineup_vs_mix"] = same
    if n <= baseline_max:
        t_b, (V_ex, ex_info) = _timed(
            lambda: mix(p0, style, w, route="exact", return_info=True, **shared))
        rows.append(("baseline: mix, route exact (fine eigsh shift-invert k=100)",
                     f"{t_b:.2f} s", f"new cold / baseline = {t_cold / t_b:.3f}; a line-up "
                     f"by this route prepares 5 such solves (~{5 * t_b:.0f} s)"))
        d = _dev(V_new, V_ex, diag)
        moved = _dev(V_ex, p0.vertices, diag)
        rows.append(("deviation from the exact fine answer / diagonal", "", _stats(d)))
        rows.append(("the mix itself: exact answer - prototype / diagonal", "", _stats(moved)))
        res.update(baseline_s=t_b, dev_median=float(np.median(d)), dev_max=float(d.max()),
                   dev_rms=float(np.sqrt(np.mean(d**2))), moved_median=float(np.median(moved)))
        del V_ex
    else:
        rows.append(("baseline: mix, route exact (fine eigsh shift-invert k=100)", "not run",
                     f"n > --baseline-max {baseline_max}"))
    if n <= own_max:
        t_on, V_on = _timed(lambda: mix(p0, style, w))
        t_oe, V_oe = _timed(lambda: mix(p0, style, w, route="exact"))
        rows.append(("own bases: mix, new route vs route exact (2 fine solves)",
                     f"{t_on:.2f} / {t_oe:.2f} s", "deviation " + _stats(_dev(V_on, V_oe, diag))))
        res.update(own_s=t_on, own_exact_s=t_oe)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    rows.append(("peak RSS of this size's process", f"{rss:.2f} GB", ""))
    res["rss_gb"], res["rows"] = rss, rows
    return res


def table(res: dict) -> str:
    lines = [f"**n = {res['n']}** (built-in cars subdivided {res['level']}x, vertices "
             f"permuted){' — ' + res['run'] if res.get('run') else ''}", "",
             "| what | time / size | notes |", "|---|---:|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in res["rows"]]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="100k,400k", help="comma list of 25k,100k,400k")
    ap.add_argument("--baseline-max", default="400k")
    ap.add_argument("--own-max", default="100k")
    ap.add_argument("--one", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--work", type=Path, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    bmax, omax = _parse_size(args.baseline_max), _parse_size(args.own_max)
    if args.one is not None:
        print("RESULT " + json.dumps(run_one(args.one, args.work, bmax, omax)))
        return 0
    sizes = [s.strip() for s in args.sizes.split(",")]
    if bad := [s for s in sizes if s not in SIZES]:
        ap.error(f"unknown sizes {bad}; use {', '.join(SIZES)}")
    out = []
    with tempfile.TemporaryDirectory(prefix="lineup-bandtop-") as tmp:
        for s in sizes:
            load0 = os.getloadavg()[0]
            cmd = [sys.executable, __file__, "--one", str(SIZES[s]), "--work", tmp,
                   "--baseline-max", args.baseline_max, "--own-max", args.own_max]
            print(f"== {s} ...", flush=True)
            proc = subprocess.run(cmd, capture_output=True, text=True)
            line = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")]
            if proc.returncode or not line:
                print(proc.stdout[-2000:], proc.stderr[-4000:], file=sys.stderr)
                return 1
            res = json.loads(line[-1][7:])
            res["run"] = (time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
                          + f", load average {load0:.1f} before, {os.getloadavg()[0]:.1f} after")
            out.append(res)
            print(table(res), "\n", flush=True)
    print("\n\n".join(table(r) for r in out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
