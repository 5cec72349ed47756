"""Benchmark of the fit (issue 10): our fit vs trimesh's NRICPs and closest points.

Cases: Umetani car A re-meshed (subdivided, decimated to ~7k vertices, vertex order
shuffled, turned Z-up, scaled to mm; optionally the quads re-triangulated, split into
components, holed and noisy) fitted onto car B's connectivity, B = the next car, the
prior = the other cars (never A); the built-in style cars re-meshed the same way onto
the sedan with the five prototypes as the prior. The truth is A's own vertices.

Every method gets the same rigid alignment (ours: detected; on these axis-aligned
inputs it equals the true inverse transform, which the table checks) and starts from
the template B as placed:

``ours``       :func:`lineup.fit.fit_mesh`
``amberg``     ``trimesh.registration.nricp_amberg(B, input)`` (defaults)
``sumner``     ``trimesh.registration.nricp_sumner(B, input)`` (defaults)
``closest``    every template vertex moved to its closest input surface point

Columns (fractions of the bbox diagonal, in %): correspondence error mean / p95
against the truth; Chamfer fitted <-> input; inverted faces (normal more than 90
degrees from the input surface's normals at the closest points of the face centre and
of all three corners: a triangle facing into the car; the truth's own count is in the
case column), collapsed faces (< 5 % of the true face's area) and flipped against the
truth (normal more than 90 degrees from the true mesh's own face); seconds; and style
fidelity = Chamfer(mix(B, fitted), mix(B, truth)) / Chamfer(B, mix(B, truth)) for the
paper's spectral mix (own bases, bands [0, 100) / [100, 3000), fast route): 0 = the
style fully carried, 1 = none of it.

``--messy`` runs issue 19's CAD-like cases instead (:data:`CAD`, :data:`CAD_HOLES`,
:data:`CAD_SOUP`, :data:`CAD_TILTED`: panels with gaps, two facing inwards, interior
parts and inner walls, holes, an STL soup, mm, inches or m, Z, X or Y up, 8 degrees
off level); the Chamfer column is then to the
*outer* surface (the input without the interior it was given), and the last columns
say what the fit set aside,
and which share of the known interior faces it set aside and of the outer faces it
kept. ``--outer`` picks the outer-skin method (``lineup.fit.outer``) to compare them.
With ``--styles`` the built-in style cars join them made the same way, as they are and
deformed outside the family, wheels and all (``--umetani none``: those alone).

``--outside`` runs issue 19's cases outside the family and without wheels
(:func:`outside_cases`): held-out Umetani cars deformed smoothly before the re-mesh
(:data:`OUTSIDE`: longer with a blend, roof lower, nose narrower; the truth is the
deformed car's own vertices) with the shape descriptors that put them outside the
prior's range, and built-in cars less their tyre and rim faces (the template's part
labels) with the error measured on the body vertices, the wheel vertices' error
apart, and how many body vertices landed on the true wheels / wheel vertices on the
true body. Every row of ``ours`` says how many template vertices the fit placed by
extension (``extended``, the report's ``extended_vertices``: no input near them;
printed where it is not 0).

``--large`` adds the timing/memory case: A subdivided twice (~98k vertices, ~197k
faces) fitted in a fresh process, with its peak resident memory. ``--no-cage`` runs
``ours`` without the cage prior (``lineup.fit.pipeline.CAGE_PRIOR = False``), the
route before it, for before/after tables on one machine; ``--fitted-corners`` the cage
with its corners fitted by ICP (``CAGE_CORNERS = False``) instead of read off the input;
``--no-lines`` the read-off cage without the final move along the vertex lines
(``CAGE_LINES = False``); ``--feature-slide`` the feature slide after the line step
(``FEATURE_SLIDE = True``, :mod:`lineup.fit.features`; measured, off); ``--no-replay``,
``--no-rings``, ``--no-tyres`` and ``--no-axles`` turn off the replay of the family's
construction, the planar rings, the rings stood on the tyres (:mod:`lineup.fit.tyres`)
and the wheelbase matched to the tyres (:mod:`lineup.fit.axles`).
``--noisy 0.001,0.002,0.003`` fits the held-out Umetani cars with Gaussian noise along
the normals (a scan's: sigma a fraction of the diagonal, added after the re-mesh);
``--no-denoise`` fits them raw (:mod:`lineup.fit.noise`); ``--coarse 0.2,0.5`` the
held-out cars decimated straight to those fractions of their vertices, clean and with
``--noisy``'s levels (an input coarser than the template is never smoothed); ``--scan``
the held-out cars without their underside (a scanner's view; ``corr_mean_seen`` /
``corr_p95_seen``: the error on the vertices the input shows). Every row also has the
Chamfer to the *true* mesh (``chamfer_truth``), which a noisy input does not show.

Usage::

    python bench/fit.py --quick            # 1 Umetani + 1 built-in case
    python bench/fit.py --messy --methods ours [--outer visibility] [--umetani 0,3]
        [--styles gt,offroad]      # + built-in cars as CAD-like exports, wheels and all
    python bench/fit.py --outside --methods ours [--umetani 0,3] [--styles gt]
    python bench/fit.py --noisy 0.002,0.003 --methods ours [--no-denoise]
    python bench/fit.py --coarse 0.2,0.5,0.8 [--noisy 0.0015] --methods ours
    python bench/fit.py --scan [--noisy 0.0015] --methods ours
    python bench/fit.py [--large] [--no-cage] [--fitted-corners] [--no-lines]
        [--no-replay] [--no-rings] [--no-tyres] [--no-axles] [--json docs/fit-bench.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from lineup import cars  # noqa: E402
from lineup.fit import fit_mesh, pipeline, synthetic  # noqa: E402
from lineup.fit.outer import outer_skin  # noqa: E402
from lineup.fit.quality import surface_distances  # noqa: E402
from lineup.fit.surface import Surface, face_normals  # noqa: E402
from lineup.mesh import Mesh, vertex_normals  # noqa: E402
from lineup.meshio import load_mesh  # noqa: E402
from lineup.meshio.repair import repair_with_maps  # noqa: E402
from lineup.spectral.mixing import mix  # noqa: E402

SHARED = Path(os.environ.get("LINEUP_SHARED_DIR", REPO.parent / "shared"))
UMETANI = SHARED / "data" / "umetani_cars_xuyanwen2012"
RECIPE = "subdivide,decimate:0.3,shuffle,zup_mm"
HARD = "split,holes,noise:0.0005,shuffle,zup_mm"
#: issue 19's CAD-like export: panels with gaps (two facing inwards), decimated to
#: ~30k triangles, seats, bench, engine block, dashboard and inner side walls inside
CAD = "subdivide,subdivide,gaps,decimate:0.15,interior,shuffle,zup_mm"
#: the same with holes, in inches, X up
CAD_HOLES = "subdivide,subdivide,gaps,holes:4,decimate:0.15,interior,shuffle,xup_inch"
#: the same as an STL triangle soup, Y up facing -z, in metres
CAD_SOUP = "subdivide,subdivide,gaps,decimate:0.15,interior,soup,shuffle,back_m"
#: the same, Z up in mm, tilted 8 degrees off level (a scan on an uneven floor)
CAD_TILTED = "subdivide,subdivide,gaps,decimate:0.15,interior,shuffle,zup_mm,tilt:8"
#: the same, pitched 6 degrees about its lateral axis alone (a car on a ramp: its mirror
#: plane stays level), Z up in mm
CAD_PITCHED = "subdivide,subdivide,gaps,decimate:0.15,interior,pitch:6,shuffle,zup_mm"
#: issue 19's car outside the family: 15 % longer (blended), roof 10 % lower, front
#: third tapered to 80 % width, all at once (before the re-mesh, on the truth too);
#: the Umetani cars' front is their -z end (hood, sloped windscreen), so -z is tapered
OUTSIDE = "longer:0.15,lower:0.10,taper_minus_z:0.2"
#: the same for the built-in cars, whose front is their +z end; ``--outside`` fits each
#: built-in style car deformed by it, and by each of its three parts alone
OUTSIDE_BUILTIN = "longer:0.15,lower:0.10,taper_plus_z:0.2"
OUTER_METHODS = ("shrinkwrap", "visibility", "winding", "largest", "none")
METHODS = ("ours", "amberg", "sumner", "closest")


def umetani() -> list[Mesh]:
    paths = sorted(UMETANI.glob("*.obj"))
    if len(paths) < 3:
        sys.exit(f"Umetani cars not found in {UMETANI} (set LINEUP_SHARED_DIR)")
    return [load_mesh(p) for p in paths]


def messy_cases(picks: list[int] | None, styles: list[str] | None = None
                ) -> list[tuple[str, synthetic.Case, Mesh, list[Mesh]]]:
    """Issue 19's CAD-like cases (``--messy``): every pick with :data:`CAD`, the first
    two with :data:`CAD_HOLES` too, the first with :data:`CAD_SOUP`, the last with
    :data:`CAD_TILTED` and :data:`CAD_PITCHED`; and each of ``styles`` (built-in style
    cars, none by default) with :data:`CAD` and :data:`CAD_HOLES` onto the sedan, as it
    is and deformed outside the family (:data:`OUTSIDE_BUILTIN`): wheels and all, the
    tyres cut by the panel gaps."""
    ms = umetani() if picks != [] else []
    picks = picks if picks is not None else list(range(len(ms)))
    out = []
    fam = cars.prototype_family()
    for name in [s for s in styles or [] if s != "none"]:
        for deform, what in (("", ""), (OUTSIDE_BUILTIN + ",", " outside")):
            for recipe, how in ((CAD, "cad"), (CAD_HOLES, "cad+holes,inch,x-up")):
                out.append((f"builtin {how}{what} {name}->sedan",
                            synthetic.remesh(cars.car(name), deform + recipe),
                            fam["sedan"], list(fam.values())))
    for k, a in enumerate(picks):
        b = (a + 1) % len(ms)
        prior = [m for i, m in enumerate(ms) if i != a]
        out.append((f"cad {a}->{b}", synthetic.remesh(ms[a], CAD), ms[b], prior))
        if k < 2:
            out.append((f"cad+holes,inch,x-up {a}->{b}", synthetic.remesh(ms[a], CAD_HOLES),
                        ms[b], prior))
        if k == 0:
            out.append((f"cad as STL soup,m,-z {a}->{b}", synthetic.remesh(ms[a], CAD_SOUP),
                        ms[b], prior))
        if k == len(picks) - 1:
            out.append((f"cad tilted 8 deg {a}->{b}", synthetic.remesh(ms[a], CAD_TILTED),
                        ms[b], prior))
            out.append((f"cad pitched 6 deg {a}->{b}", synthetic.remesh(ms[a], CAD_PITCHED),
                        ms[b], prior))
    return out


def noisy_cases(picks: list[int] | None, levels: list[float]
                ) -> list[tuple[str, synthetic.Case, Mesh, list[Mesh]]]:
    """The held-out Umetani cars re-meshed as usual with Gaussian noise along the normals
    (``--noisy``): ``sigma`` of each of ``levels``, a fraction of the diagonal."""
    ms = umetani()
    out = []
    for a in picks if picks is not None else range(len(ms)):
        b = (a + 1) % len(ms)
        prior = [m for i, m in enumerate(ms) if i != a]
        for s in levels:
            recipe = f"subdivide,decimate:0.3,noise:{s},shuffle,zup_mm"
            out.append((f"umetani {a}->{b} noise {100 * s:g} %",
                        synthetic.remesh(ms[a], recipe), ms[b], prior))
    return out


def coarse_cases(picks: list[int] | None, fractions: list[float], levels: list[float]
                 ) -> list[tuple[str, synthetic.Case, Mesh, list[Mesh]]]:
    """The held-out Umetani cars decimated straight from their own 6 146 vertices to
    each of ``fractions`` of them (``--coarse``: an input as coarse as the template or
    coarser), clean and with each Gaussian noise of ``levels`` (``--noisy``)."""
    ms = umetani()
    out = []
    for a in picks if picks is not None else range(len(ms)):
        b = (a + 1) % len(ms)
        prior = [m for i, m in enumerate(ms) if i != a]
        for f in fractions:
            for s in [0.0, *levels]:
                noise = f",noise:{s}" if s else ""
                out.append((f"umetani {a}->{b} decimated to {100 * f:g} %"
                            + (f" noise {100 * s:g} %" if s else ""),
                            synthetic.remesh(ms[a], f"decimate:{f}{noise},shuffle,zup_mm"),
                            ms[b], prior))
    return out


def scan_cases(picks: list[int] | None, levels: list[float]
               ) -> list[tuple[str, synthetic.Case, Mesh, list[Mesh]]]:
    """The held-out Umetani cars as a scanner walked round them sees them
    (``--scan``): re-meshed as the bench's cars, the underside dropped
    (:func:`lineup.fit.synthetic.no_underside`), clean and with each Gaussian noise of
    ``levels`` (``--noisy``)."""
    ms = umetani()
    out = []
    for a in picks if picks is not None else range(len(ms)):
        b = (a + 1) % len(ms)
        prior = [m for i, m in enumerate(ms) if i != a]
        for s in [0.0, *levels]:
            noise = f"noise:{s}," if s else ""
            out.append((f"umetani {a}->{b} without its underside"
                        + (f" noise {100 * s:g} %" if s else ""),
                        synthetic.remesh(ms[a], f"subdivide,decimate:0.3,{noise}no_underside,"
                                         "shuffle,zup_mm"), ms[b], prior))
    return out


def descriptors(V: np.ndarray) -> dict[str, float]:
    """Shape numbers of a Umetani car (y up, length along z, front at -z): length /
    height, width / length, nose width (front 10 % of the length) / mid width."""
    lo, hi = V.min(axis=0), V.max(axis=0)
    ext = hi - lo
    t = (V[:, 2] - lo[2]) / ext[2]

    def width(a: float, b: float) -> float:
        sel = (t >= a) & (t < b)
        return float(np.ptp(V[sel, 0])) if sel.any() else 0.0

    return {"L/H": float(ext[2] / ext[1]), "W/L": float(ext[0] / ext[2]),
            "nose": width(0.0, 0.1) / width(0.45, 0.55)}


Row = tuple[str, synthetic.Case, Mesh, list[Mesh], np.ndarray | None]


def outside_cases(picks: list[int] | None, styles: list[str] | None, deform: str = OUTSIDE,
                  baseline: bool = True) -> list[Row]:
    """Issue 19's held-out cars outside the family (:data:`OUTSIDE`), each with its
    undeformed baseline in the same run, and built-in cars without wheels (their
    tyre and rim faces removed; the 5th element: the member's body-vertex mask)."""
    ms = umetani()
    out: list[Row] = []
    for a in picks if picks is not None else [0, 3]:
        b = (a + 1) % len(ms)
        prior = [m for i, m in enumerate(ms) if i != a]
        deformed = synthetic.remesh(ms[a], deform, name=f"car {a} deformed")
        rng = {k: (min(d[k] for d in map(descriptors, (m.vertices for m in prior))),
                   max(d[k] for d in map(descriptors, (m.vertices for m in prior))))
               for k in descriptors(ms[a].vertices)}
        print(f"car {a}: own {_fmt(descriptors(ms[a].vertices))}; deformed "
              f"{_fmt(descriptors(deformed.truth))}; prior's range "
              + ", ".join(f"{k} {lo:.3f}-{hi:.3f}" for k, (lo, hi) in rng.items()),
              flush=True)
        if baseline:
            out.append((f"umetani {a}->{b} (baseline)", synthetic.remesh(ms[a], RECIPE),
                        ms[b], prior, None))
        what = "outside" if deform == OUTSIDE else deform
        out.append((f"umetani {a}->{b} {what}", synthetic.remesh(deformed, RECIPE), ms[b],
                    prior, None))
    fam = cars.prototype_family()
    for name in [s for s in styles or ["gt", "offroad"] if s != "none"]:
        member = cars.car(name)
        labels = cars.part_labels(name)
        wheel = np.isin(labels, (cars.PART_TYRE, cars.PART_RIM))
        whole = synthetic.remesh(member, "", name=f"{name} without wheels")
        bare = synthetic.without_faces(whole, wheel[member.faces].any(axis=1))
        out.append((f"builtin {name}->sedan (baseline)", synthetic.remesh(member, RECIPE),
                    fam["sedan"], list(fam.values()), ~wheel))
        out.append((f"builtin {name}->sedan no wheels", synthetic.remesh(bare, RECIPE),
                    fam["sedan"], list(fam.values()), ~wheel))
        for deform in [OUTSIDE_BUILTIN, *OUTSIDE_BUILTIN.split(",")]:
            what = "outside" if deform == OUTSIDE_BUILTIN else deform
            out.append((f"builtin {name}->sedan {what}",
                        synthetic.remesh(member, f"{deform},{RECIPE}"), fam["sedan"],
                        list(fam.values()), None))
    return out


def _fmt(d: dict[str, float]) -> str:
    return ", ".join(f"{k} {v:.3f}" for k, v in d.items())


def cases(
    quick: bool, picks: list[int] | None = None, styles: list[str] | None = None
) -> list[tuple[str, synthetic.Case, Mesh, list[Mesh]]]:
    """``(label, case, template, prior)``."""
    ms = umetani()
    out = []
    picks = picks if picks is not None else [0] if quick else list(range(len(ms)))
    for a in picks:
        b = (a + 1) % len(ms)
        prior = [m for i, m in enumerate(ms) if i != a]
        out.append((f"umetani {a}->{b}", synthetic.remesh(ms[a], RECIPE), ms[b], prior))
    if not quick:
        quads = synthetic.read_obj_quads(str(sorted(UMETANI.glob("*.obj"))[2]))
        base = synthetic.Case(
            "c2", np.array(ms[2].vertices), np.array(ms[2].faces), np.array(ms[2].vertices)
        )
        hard = synthetic.flip_quads(base, quads)
        for step in HARD.split(","):
            op, _, arg = step.partition(":")
            hard = (
                synthetic.OPERATORS[op](hard, float(arg)) if arg else synthetic.OPERATORS[op](hard)
            )
        out.append(
            (
                "umetani 2->3 quads+split+holes+noise",
                hard,
                ms[3],
                [m for i, m in enumerate(ms) if i != 2],
            )
        )
    fam = cars.prototype_family()
    for name in [s for s in styles or (["gt"] if quick else list(cars.STYLE_NAMES)) if s != "none"]:
        out.append(
            (
                f"builtin {name}->sedan",
                synthetic.remesh(cars.car(name), RECIPE),
                fam["sedan"],
                list(fam.values()),
            )
        )
    return out


def run_method(method: str, template: Mesh, inp: Mesh) -> np.ndarray:
    """Fitted vertices (template connectivity) for a baseline; input already aligned."""
    src = template.to_trimesh()
    tgt = trimesh.Trimesh(inp.vertices, inp.faces, process=False)
    if method == "amberg":
        return np.asarray(trimesh.registration.nricp_amberg(src, tgt))
    if method == "sumner":
        return np.asarray(trimesh.registration.nricp_sumner(src, tgt))
    if method == "closest":
        _, C, _ = Surface(inp.vertices, inp.faces).closest(template.vertices)
        return C
    raise ValueError(method)


def chamfer_meshes(A: np.ndarray, B: np.ndarray, F: np.ndarray) -> float:
    return surface_distances(A, F, Surface(B, F), count=20_000)["chamfer"]


def style_fidelity(content: Mesh, fitted: np.ndarray, truth: np.ndarray) -> float:
    w = {"content_band": (0, 100), "style_band": (100, 3000)}
    m_true = mix(content, content.with_vertices(truth), w, route="fast")
    m_fit = mix(content, content.with_vertices(fitted), w, route="fast")
    return chamfer_meshes(m_fit, m_true, content.faces) / chamfer_meshes(
        content.vertices, m_true, content.faces
    )


def evaluate(
    label: str, case: synthetic.Case, template: Mesh, prior: list[Mesh], methods: tuple[str, ...],
    body: np.ndarray | None = None,
) -> list[dict]:
    """The table's rows for one case; ``body`` (a vertex mask): the correspondence
    error on those vertices only, and the wheel columns (:func:`wheel_columns`)."""
    t0 = time.perf_counter()
    ours = fit_mesh(case.mesh, template, prior, {"check_quality": False})
    t_ours = time.perf_counter() - t0
    sim = ours.similarity
    truth = sim.apply(case.truth)
    diag = float(np.linalg.norm(np.ptp(truth, axis=0)))
    aligned = Mesh(sim.apply(case.vertices), case.faces, "input")
    # the truth's outer surface: the input without the interior parts it was given
    skin = case.faces if case.interior is None else case.faces[~case.interior]
    full = Surface(aligned.vertices, skin)
    outer = outer_columns(case, ours.report.interior)
    # which way is out: the member's own surface where the case kept it (an input
    # with panels facing inwards has them the wrong way round itself)
    messy = case.interior is not None or "bodies" in case.metadata or body is not None
    normals = Surface(truth, case.shell_faces) if messy else full
    n_true, a_true = face_normals(truth, template.faces)
    n_surf = vertex_normals(truth, template.faces)[template.faces].mean(axis=1)
    truth_folds = int((np.einsum("ij,ij->i", n_true, n_surf) < 0).sum())

    def inverted(X: np.ndarray) -> int:
        # against the input's normal at the closest points of the face centre *and* of
        # its three corners: a triangle cutting a sharp edge has its centre's closest
        # point on the other side of the edge, but not all of them
        F = template.faces
        n, _ = face_normals(X, F)
        _, _, n_c = normals.closest(X[F].mean(axis=1))
        _, _, n_v = normals.closest(X)
        against = np.einsum("ij,ij->i", n, n_c) < 0
        for k in range(3):
            against &= np.einsum("ij,ij->i", n, n_v[F[:, k]]) < 0
        return int(against.sum())

    label = f"{label} (truth inv. {inverted(truth)})"
    # the true vertices the input shows (within 1 % of it): all but a missing part's
    seen = full.closest(truth)[0] < 0.01 * diag
    rows = []
    for method in methods:
        if method == "ours":
            X, secs = ours.mesh.vertices, t_ours
        else:
            t0 = time.perf_counter()
            X = run_method(method, template, aligned)
            secs = time.perf_counter() - t0
        e = e_all = np.linalg.norm(X - truth, axis=1) / diag
        wheels = {} if body is None else wheel_columns(X, truth, e, body, template.faces, diag)
        if body is not None:
            e = e[body]
        n, a = face_normals(X, template.faces)
        against_face = np.einsum("ij,ij->i", n, n_true) < 0
        against_surface = np.einsum("ij,ij->i", n, n_surf) < 0
        rows.append(
            {
                "case": label,
                "method": method,
                "input_vertices": len(case.vertices),
                "corr_mean": float(e.mean()),
                "corr_p95": float(np.percentile(e, 95)),
                "chamfer": surface_distances(X, template.faces, full, 20_000)["chamfer"],
                # to the true mesh: a noisy input's surface is not the car's
                "chamfer_truth": chamfer_meshes(X, truth, template.faces),
                **outer,
                **wheels,
                "flipped": inverted(X),
                # the fit report's own counts (against the prior: untangle's guarantee)
                **({"report_flipped": ours.report.flipped_faces,
                    "report_degenerate": ours.report.degenerate_faces,
                    "extended": ours.report.extended_vertices,
                    "replayed": ours.report.prior.get("replayed"),
                    "centre": ours.report.prior.get("centre"),
                    "ring_planes": ours.report.prior.get("ring_planes"),
                    "tyre_rings": ours.report.prior.get("tyre_rings"),
                    "axles_moved": (ours.report.landmarks.get("axles") or {}).get("moved"),
                    "input_noise": ours.report.input_noise,
                    "input_denoised": ours.report.input_denoised,
                    "unsupported_share": ours.report.unsupported_share,
                    "passed": ours.report.passed}
                   if method == "ours" else {}),
                # where a part is missing (a scan's underside), the error on the rest
                **({"corr_mean_seen": float(e_all[seen].mean()),
                    "corr_p95_seen": float(np.percentile(e_all[seen], 95))}
                   if not seen.all() else {}),
                "collapsed": int((a < 0.05 * a_true).sum()),
                # the plainest count: faces whose normal is more than 90 degrees from the
                # true mesh's own face (a fold a vertex 1-2 % off makes, even where the
                # surface tests above see nothing wrong)
                "flipped_vs_truth": int(against_face.sum()),
                # against the true *surface* (the mean of the true vertex normals at the
                # face's corners): where the true mesh folds -- its own face against its
                # own vertex normals (truth_folds) -- a fit that reproduces the fold is
                # against the surface, one that does not is against the face; against
                # both, a face is wrong by either reading
                "flipped_vs_truth_surface": int(against_surface.sum()),
                "flipped_vs_truth_both": int((against_face & against_surface).sum()),
                "truth_folds": truth_folds,
                "seconds": secs,
                "fidelity": style_fidelity(template, X, truth),
                "stages": ours.report.seconds,
                "unit": ours.report.unit,
                "up": ours.report.up_axis,
                "forward": ours.report.forward_axis,
            }
        )
        print(_row(rows[-1]), flush=True)
    return rows


def wheel_columns(X: np.ndarray, truth: np.ndarray, e: np.ndarray, body: np.ndarray,
                  F: np.ndarray, diag: float) -> dict:
    """Did the fit turn body into wheel or wheel into body? The truth's faces are body
    or wheel (all three corners of the part); a body vertex that landed nearer the
    true wheel surface than the true body surface is body turned wheel, a wheel vertex
    nearer the true body than its wheel by more than 1 % of the diagonal is wheel
    turned body; and the wheel vertices' own correspondence error."""
    wheel_f = (~body)[F].all(axis=1)
    d_body = Surface(truth, F[~wheel_f]).closest(X)[0]
    d_wheel = Surface(truth, F[wheel_f]).closest(X)[0]
    return {"wheel_vertices": int((~body).sum()),
            "body_to_wheel": int((body & (d_wheel < d_body)).sum()),
            "wheel_to_body": int((~body & (d_body + 0.01 * diag < d_wheel)).sum()),
            "wheel_mean": float(e[~body].mean()),
            "wheel_p95": float(np.percentile(e[~body], 95))}


def outer_columns(case: synthetic.Case, interior: dict) -> dict:
    """What the fit set aside (its report) and, where the case knows its interior
    faces, the share of them set aside and of the outer faces kept (the outer-skin
    stage run again on the repaired input, with the repair's face map)."""
    cols = {"set_aside": interior.get("interior_faces", 0),
            "set_aside_area": interior.get("interior_area_fraction", 0.0),
            "outer_method": interior.get("method", "")}
    if case.interior is None:
        return cols
    repaired, _, _, fmap = repair_with_maps(case.mesh)
    truth = case.interior[fmap]
    skin = outer_skin(repaired.vertices, repaired.faces, pipeline.OUTER_METHOD)
    cols["interior_set_aside"] = float((~skin.outer[truth]).mean())
    cols["outer_kept"] = float(skin.outer[~truth].mean())
    return cols


def _row(r: dict) -> str:
    extra = (f" {100 * r['interior_set_aside']:5.1f} | {100 * r['outer_kept']:5.1f} |"
             if "interior_set_aside" in r else "  - | - |")
    if r.get("extended"):
        extra += f" extended: {r['extended']} |"
    if "flipped_vs_truth_surface" in r:
        extra += (f" vs truth's surface: {r['flipped_vs_truth_surface']}, against face and "
                  f"surface: {r['flipped_vs_truth_both']} (the truth's own folds "
                  f"{r['truth_folds']}) |")
    if "wheel_vertices" in r:
        extra += (f" wheels: {r['body_to_wheel']} body->wheel, {r['wheel_to_body']} of "
                  f"{r['wheel_vertices']} wheel->body, wheel error "
                  f"{100 * r['wheel_mean']:.2f} / {100 * r['wheel_p95']:.2f} % |")
    return (
        f"| {r['case']:<48} | {r['method']:<7} | {100 * r['corr_mean']:6.2f} | "
        f"{100 * r['corr_p95']:6.2f} | {100 * r['chamfer']:6.3f} | {r['flipped']:5d} | "
        f"{r['collapsed']:5d} | {r['flipped_vs_truth']:5d} | {r['seconds']:6.1f} | "
        f"{r['fidelity']:5.2f} | "
        f"{r['set_aside']:5d} ({100 * r['set_aside_area']:4.1f} %) |" + extra
    )


HEADER = (
    "| case | method | corr mean % | corr p95 % | Chamfer to outer % | inverted | "
    "collapsed | vs truth | s | style fidelity | set aside (area) | interior set aside % | "
    "outer kept % |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
)


def summary(rows: list[dict]) -> str:
    lines = [
        "",
        "| method | corr mean % | corr p95 % | Chamfer % | inverted + collapsed | s | fidelity |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for m in METHODS:
        sel = [r for r in rows if r["method"] == m]
        if not sel:
            continue
        lines.append(
            f"| {m} | {100 * np.mean([r['corr_mean'] for r in sel]):.2f} | "
            f"{100 * np.mean([r['corr_p95'] for r in sel]):.2f} | "
            f"{100 * np.mean([r['chamfer'] for r in sel]):.3f} | "
            f"{sum(r['flipped'] + r['collapsed'] for r in sel)} | "
            f"{np.mean([r['seconds'] for r in sel]):.1f} | "
            f"{np.mean([r['fidelity'] for r in sel]):.2f} |"
        )
    return "\n".join(lines)


_LARGE = """
import json, resource, sys, time
sys.path.insert(0, {repo!r})
import numpy as np
import lineup.fit.pipeline
from lineup.fit import fit_mesh, synthetic
from lineup.meshio import load_mesh
import glob
lineup.fit.pipeline.CAGE_PRIOR = {cage!r}
lineup.fit.pipeline.CAGE_CORNERS = {corners!r}
lineup.fit.pipeline.CAGE_LINES = {lines!r}
lineup.fit.pipeline.FEATURE_SLIDE = {features!r}
lineup.fit.pipeline.REPLAY = {replay!r}
ms = [load_mesh(p) for p in sorted(glob.glob({umetani!r} + '/*.obj'))]
case = synthetic.remesh(ms[0], 'subdivide,subdivide,shuffle,zup_mm')
t0 = time.perf_counter()
r = fit_mesh(case.mesh, ms[1], ms[1:], {{'check_quality': False}})
dt = time.perf_counter() - t0
truth = r.similarity.apply(case.truth)
e = np.linalg.norm(r.mesh.vertices - truth, axis=1) / np.linalg.norm(np.ptp(truth, axis=0))
print(json.dumps({{'vertices': len(case.vertices), 'faces': len(case.faces), 'seconds': dt,
                  'stages': r.report.seconds, 'corr_mean': float(e.mean()),
                  'peak_rss_mb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}}))
"""


def large_case() -> dict:
    code = _LARGE.format(
        repo=str(REPO),
        umetani=str(UMETANI),
        cage=pipeline.CAGE_PRIOR,
        corners=pipeline.CAGE_CORNERS,
        lines=pipeline.CAGE_LINES,
        features=pipeline.FEATURE_SLIDE,
        replay=pipeline.REPLAY,
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="one Umetani and one built-in case")
    ap.add_argument("--large", action="store_true", help="also the ~100k-vertex case")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--umetani", default=None,
                    help="car indices, e.g. 0,2,4 (default all; none: no Umetani case)")
    ap.add_argument("--styles", default=None, help="built-in style cars (default all)")
    ap.add_argument("--json", type=Path, default=None, help="write all rows as JSON")
    ap.add_argument("--no-cage", action="store_true", help="ours without the cage prior")
    ap.add_argument(
        "--fitted-corners",
        action="store_true",
        help="the cage's corners fitted by ICP, not read off the input",
    )
    ap.add_argument(
        "--no-lines", action="store_true", help="no final move along the vertex lines"
    )
    ap.add_argument("--line-blend", type=float, default=pipeline.LINE_BLEND,
                    help="the share of the projected fit kept in the line step")
    ap.add_argument("--feature-slide", action="store_true",
                    help="the feature slide after the line step (lineup.fit.features; off)")
    ap.add_argument("--no-replay", action="store_true",
                    help="no replay of the family's construction (lineup.fit.replay)")
    ap.add_argument("--no-rings", action="store_true",
                    help="no planar rings on a ring family (lineup.fit.rings)")
    ap.add_argument("--no-tyres", action="store_true",
                    help="no rings stood on the tyres on a ring family (lineup.fit.tyres)")
    ap.add_argument("--no-axles", action="store_true",
                    help="no wheelbase matched to the tyres (lineup.fit.axles)")
    ap.add_argument("--messy", action="store_true",
                    help="issue 19's CAD-like cases (panels, gaps, interior, holes, units)")
    ap.add_argument("--outside", action="store_true",
                    help="issue 19's deformed held-out cars and cars without wheels")
    ap.add_argument("--deform", default=OUTSIDE,
                    help="--outside's deformation recipe (default: all three at once)")
    ap.add_argument("--noisy", default=None,
                    help="noise levels, e.g. 0.001,0.002 (fractions of the diagonal)")
    ap.add_argument("--coarse", default=None,
                    help="Umetani cars decimated straight to these fractions of their "
                         "vertices, e.g. 0.2,0.5 (clean, and with --noisy's levels)")
    ap.add_argument("--scan", action="store_true",
                    help="Umetani cars without their underside, as a scan sees them "
                         "(clean, and with --noisy's levels)")
    ap.add_argument("--extend-at-prior", action="store_true",
                    help="unsupported vertices at the prior's places, not by the spline "
                         "of their surroundings' displacement (lineup.fit.extend)")
    ap.add_argument("--no-denoise", action="store_true",
                    help="noisy inputs fitted raw (lineup.fit.noise)")
    ap.add_argument("--no-baseline", action="store_true",
                    help="--outside without the undeformed cars")
    ap.add_argument("--outer", default=pipeline.OUTER_METHOD, choices=OUTER_METHODS,
                    help="how the outer skin is found (lineup.fit.outer)")
    args = ap.parse_args()
    pipeline.OUTER_METHOD = args.outer
    pipeline.CAGE_PRIOR = not args.no_cage
    pipeline.CAGE_CORNERS = not args.fitted_corners
    pipeline.CAGE_LINES = not args.no_lines
    pipeline.LINE_BLEND = args.line_blend
    pipeline.FEATURE_SLIDE = args.feature_slide
    pipeline.REPLAY = not args.no_replay
    pipeline.RING_PLANES = not args.no_rings
    pipeline.TYRE_RINGS = not args.no_tyres
    pipeline.WHEELBASE = not args.no_axles
    pipeline.DENOISE = not args.no_denoise
    pipeline.EXTEND_AT_PRIOR = args.extend_at_prior
    methods = tuple(args.methods.split(","))
    print(HEADER)
    rows = []
    picks = ([] if args.umetani == "none" else [int(x) for x in args.umetani.split(",")]
             ) if args.umetani else None
    styles = args.styles.split(",") if args.styles else None
    if args.outside:
        todo = outside_cases(picks, styles, args.deform, not args.no_baseline)
    elif args.scan:
        levels = [float(x) for x in args.noisy.split(",")] if args.noisy else []
        todo = [(*c, None) for c in scan_cases(picks, levels)]
    elif args.coarse:
        levels = [float(x) for x in args.noisy.split(",")] if args.noisy else []
        todo = [(*c, None) for c in coarse_cases(
            picks, [float(x) for x in args.coarse.split(",")], levels)]
    elif args.noisy:
        todo = [(*c, None) for c in noisy_cases(picks, [float(x) for x in
                                                        args.noisy.split(",")])]
    else:
        todo = [(*c, None) for c in (messy_cases(picks, styles) if args.messy
                                     else cases(args.quick, picks, styles))]
    for label, case, template, prior, body in todo:
        rows += evaluate(label, case, template, prior, methods, body)
    print(summary(rows))
    result: dict = {
        "rows": rows,
        "cage_prior": pipeline.CAGE_PRIOR,
        "cage_corners": "support points" if pipeline.CAGE_CORNERS else "fitted",
        "cage_lines": pipeline.CAGE_LINES,
        "feature_slide": pipeline.FEATURE_SLIDE,
        "replay": pipeline.REPLAY,
        "extend_at_prior": pipeline.EXTEND_AT_PRIOR,
        "ring_planes": pipeline.RING_PLANES,
        "tyre_rings": pipeline.TYRE_RINGS,
        "wheelbase": pipeline.WHEELBASE,
        "outer_method": pipeline.OUTER_METHOD,
    }
    if args.large:
        big = large_case()
        result["large"] = big
        print(
            f"\nlarge input: {big['vertices']} vertices / {big['faces']} faces -> "
            f"{big['seconds']:.1f} s, peak RSS {big['peak_rss_mb']:.0f} MB, correspondence "
            f"mean {100 * big['corr_mean']:.2f} %; stages {big['stages']}"
        )
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
