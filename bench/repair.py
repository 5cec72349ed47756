"""Benchmark of the input stage (issue 19): messy meshes, today's check vs the repair.

Every case is built from a clean mesh (:mod:`lineup.meshio.messy`, :mod:`lineup.cars`,
the Umetani cars in ``../shared/data`` where present), so its repair has a known
answer from the construction, checked in the ``known answer`` column. Per case, in
one run:

``before``    what the validation of main before this stage answered
              (``validate(as_is=True)``: the degenerate- and duplicate-face refusals)
``after``     what the input stage answers (:func:`lineup.meshio.repair_mesh`): accepted
              (with its counts) or refused, with the code
``s``         seconds of the repair (median of 3 runs)

``--fit`` also fits the decimated Umetani cars (each onto the next car's connectivity):
the fit's verdict, Chamfer / Hausdorff and the repair its report carries.

Usage::

    python bench/repair.py [--fit] [--json docs/repair-bench.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from lineup import cars  # noqa: E402
from lineup.errors import MeshError  # noqa: E402
from lineup.mesh import Mesh  # noqa: E402
from lineup.meshio import load_mesh, messy, validate  # noqa: E402
from lineup.meshio.repair import repair_mesh  # noqa: E402

SHARED = Path(os.environ.get("LINEUP_SHARED_DIR", REPO.parent / "shared")).resolve()
UMETANI = SHARED / "data" / "umetani_cars_xuyanwen2012"


def _same_faces_by_position(out: Mesh, src: Mesh) -> bool:
    """The repaired mesh is the source (as float32 where it went through STL): the same
    vertex positions and the same oriented triangles."""
    key = {tuple(v): i for i, v in enumerate(src.vertices.astype(np.float32).tolist())}
    try:
        to_src = np.array([key[tuple(v)] for v in out.vertices.astype(np.float32).tolist()])
    except KeyError:
        return False
    if out.n_vertices != src.n_vertices:
        return False

    def canon(F: np.ndarray) -> set[tuple[int, ...]]:
        k = np.argmin(F, axis=1)
        r = np.arange(len(F))
        return {tuple(x) for x in np.stack([F[r, k], F[r, (k + 1) % 3],
                                            F[r, (k + 2) % 3]], 1).tolist()}

    return canon(to_src[out.faces]) == canon(src.faces)


def cases() -> list[tuple[str, Callable[[], Mesh], Callable[[Mesh, Any], str]]]:
    """``(name, build, check)``: ``check(repaired, report)`` says the known answer."""
    sedan = cars.car("sedan")
    out: list[tuple[str, Callable[[], Mesh], Callable[[Mesh, Any], str]]] = []

    def same_as(src: Mesh) -> Callable[[Mesh, Any], str]:
        return lambda m, r: "= source" if _same_faces_by_position(m, src) else "DIFFERS"

    out.append(("built-in sedan, clean", lambda: sedan,
                lambda m, r: "untouched" if m is sedan else "CHANGED"))
    out.append(("sedan as STL soup", lambda: messy.stl_soup(sedan), same_as(sedan)))
    out.append(("sedan, 30 % faces flipped", lambda: messy.flipped(sedan, 0.3)[0],
                lambda m, r: "= source faces" if np.array_equal(m.faces, sedan.faces)
                else "DIFFERS"))
    out.append(("sedan, 8 panels, 3 inwards", lambda: messy.panels(sedan)[0], same_as(sedan)))
    out.append(("sedan + 50 duplicate faces", lambda: messy.with_duplicates(sedan),
                lambda m, r: "= source faces" if np.array_equal(m.faces, sedan.faces)
                else "DIFFERS"))
    out.append(("sedan + 100 unreferenced vertices", lambda: messy.with_unreferenced(sedan),
                lambda m, r: "= source" if np.array_equal(m.vertices, sedan.vertices)
                and np.array_equal(m.faces, sedan.faces) else "DIFFERS"))
    for red in (0.45, 0.6):
        out.append((f"suv subdivided, decimated {red:.0%}",
                    lambda red=red: messy.decimated(cars.car("suv"), red), _no_degenerate))
    umetani = sorted(UMETANI.glob("*.obj"))[:3]
    for p in umetani:
        out.append((f"Umetani {p.stem[:6]} subdivided, decimated 45 %",
                    lambda p=p: messy.decimated(load_mesh(p), 0.45), _no_degenerate))
    if umetani:
        u0 = load_mesh(umetani[0])
        out.append((f"Umetani {umetani[0].stem[:6]} as STL soup",
                    lambda: messy.stl_soup(u0), same_as(u0)))
    out.append(("cloud of 500 disconnected triangles", lambda: messy.triangle_cloud(500),
                lambda m, r: f"{r.components_after} components (reported)"))
    return out


def _no_degenerate(m: Mesh, r: Any) -> str:
    F = m.faces
    a, b, c = (m.vertices[F[:, i]] for i in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    bad = int((area <= 1e-14 * m.diagonal**2).sum())
    return "0 zero-area faces" if bad == 0 else f"{bad} ZERO-AREA LEFT"


def _before(m: Mesh) -> str:
    try:
        validate(m.vertices, m.faces, as_is=True)
        return "accepted"
    except MeshError as e:
        return f"refused [{e.code}]"


def run_case(name: str, build: Callable[[], Mesh], check: Callable[[Mesh, Any], str]
             ) -> dict[str, Any]:
    mesh = build()
    row: dict[str, Any] = {"case": name, "faces": mesh.n_faces, "vertices": mesh.n_vertices,
                           "before": _before(mesh)}
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        out, rep = repair_mesh(mesh)
        times.append(time.perf_counter() - t0)
    row.update({"after": "accepted", "seconds": round(statistics.median(times), 3),
                **rep.model_dump(exclude={"summary", "seconds", "tolerance",
                                          "tolerance_relative", "applied"}),
                "known_answer": check(out, rep)})
    return row


def refusals() -> list[dict[str, Any]]:
    """What stays refused: before and after alike."""
    rows = []
    sedan = cars.car("sedan")
    bad = {
        "sedan with a NaN vertex": lambda: load_mesh(messy.with_nan(sedan), "obj"),
        "all faces collinear": lambda: repair_mesh(Mesh(
            np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0.0]]),
            np.array([[0, 1, 2], [1, 2, 3]])))[0],
    }
    for name, fn in bad.items():
        try:
            fn()
            after = "accepted"
        except MeshError as e:
            after = f"refused [{e.code}]"
        rows.append({"case": name, "after": after})
    return rows


def fits(n: int = 3) -> list[dict[str, Any]]:
    """``--fit``: the decimated Umetani cars fitted onto the next car's connectivity
    (prior: all six cars but the input, as in ``bench/fit.py``), through the input stage;
    before this stage ``load_mesh`` refused each of them (``degenerate-faces``)."""
    from lineup.errors import FitQualityError
    from lineup.fit import fit_mesh

    paths = sorted(UMETANI.glob("*.obj"))[:6]
    family = [load_mesh(p) for p in paths]
    rows = []
    for i in range(min(n, len(family))):
        src = messy.decimated(family[i], 0.45)
        template = family[(i + 1) % len(family)]
        prior = [m for j, m in enumerate(family) if j != i]
        t0 = time.perf_counter()
        try:
            rep = fit_mesh(src, template, prior).report
            verdict = "passed"
        except FitQualityError as e:
            rep, verdict = None, f"fit-quality-too-low: {e}"
        row = {"case": f"Umetani {i} decimated 45 % -> {(i + 1) % len(family)}",
               "before": _before(src), "after": verdict,
               "seconds": round(time.perf_counter() - t0, 1)}
        if rep is not None:
            row.update({"chamfer_pct": round(100 * rep.chamfer, 3),
                        "hausdorff_pct": round(100 * rep.hausdorff, 2),
                        "flipped": rep.flipped_faces, "degenerate": rep.degenerate_faces,
                        "repair": rep.repair["summary"]})
        rows.append(row)
        print(row, flush=True)
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    head = ("| case | faces | before | after | s | welded | degenerate | sliver (flipped / "
            "dropped) | duplicate | unreferenced | flipped | components | watertight | "
            "known answer |\n|---|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---|---|---|")
    lines = [head]
    for r in rows:
        lines.append(
            f"| {r['case']} | {r['faces']} | {r['before']} | {r['after']} | {r['seconds']:.3f} "
            f"| {r['welded_vertices']} | {r['degenerate_faces']} | {r['sliver_faces']} "
            f"({r['sliver_edge_flips']} / {r['dropped_sliver_faces']}) | "
            f"{r['duplicate_faces']} | {r['unreferenced_vertices']} | {r['flipped_faces']} | "
            f"{r['components_before']} -> {r['components_after']} | "
            f"{str(r['watertight_before']).lower()} -> {str(r['watertight_after']).lower()} "
            f"| {r['known_answer']} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--fit", action="store_true",
                    help="also fit the decimated Umetani cars (about 20-40 s each)")
    args = ap.parse_args(argv)
    rows = [run_case(*c) for c in cases()]
    print(table(rows))
    refused = refusals()
    for r in refused:
        print(f"- {r['case']}: {r['after']}")
    fitted = fits() if args.fit else []
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "refusals": refused, "fits": fitted},
                                        indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
