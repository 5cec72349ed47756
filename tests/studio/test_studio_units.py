"""The studio's pure JavaScript helpers, run in node and checked against Python.

* ``viewer.viridis`` (the heat-map colours) against matplotlib's own viridis: the JS
  table is 21 stops of it with linear interpolation, so it must agree at the stops (to
  the 3 decimals stored) and within a small bound between them;
* ``viewer.displacement`` (|p_i - q_i| per vertex) against ``numpy.linalg.norm``;
* ``plot.lossSeries`` (the loss curve accumulated from polled job snapshots):
  duplicates dropped, sorted by iteration, restarted per content mesh, a full list wins;
* ``api.itemsOf`` (list answers), and ``Api.events`` on a fake fetch: a stream that
  stays open but silent is given up (code ``stream-idle``, so the jobs list polls
  instead of waiting forever), keep-alive comments keep one alive past the idle limit;
* ``fitreport.applySimilarity`` / ``similarityRows`` (the matrix that places a fit's
  original under the fitted mesh) against :class:`lineup.fit.frame.Similarity` itself,
  and ``fitreport.reportRows`` (the Fit panel) on a :class:`lineup.fit.quality.FitReport`;
* ``fitoptions`` (the fit options form): the axes and units it offers are the API's
  (``lineup.fit.frame`` Axis / Unit, and the page's selects list them), the landmarks
  field accepts exactly what ``POST /v1/meshes/{id}/fit`` accepts (``FitCreate`` and the
  route's vertex-index check), except where it is stricter on purpose, and the body it
  builds validates as a ``FitCreate`` (with no template when the default is picked: the
  API's own rule, the set's first member);
* ``bands`` (the bands Start line-up sends): the defaults and every slider position are
  valid ``MixWeights``, a job's weights (the API's own dumps) come back on the sliders
  exactly when the sliders can hold them and say why not otherwise, and the line-up
  form's note says "the defaults" / "your tuned bands" / "the bands of" a shown line-up;
* ``labels.separate`` (the view's labels): no two labels overlap afterwards, in a row
  of labels all on top of each other, at the top edge of the view and in random rows;
  labels that were clear do not move.

Fast (one node start, < 2 s); skips when node or node_modules/three is missing.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
SCRIPT = Path(__file__).with_name("unit.mjs")

pytestmark = pytest.mark.skipif(
    shutil.which("node") is None or not (REPO / "node_modules/three/package.json").is_file(),
    reason="node or node_modules/three missing (run `npm ci`)",
)

T = np.linspace(0.0, 1.0, 201)
rng = np.random.default_rng(7)
P = rng.normal(size=(50, 3))
Q = rng.normal(size=(50, 3))


def _similarity():  # noqa: ANN202
    from lineup.fit.frame import Similarity

    # a proper rotation (QR of a random matrix, the sign fixed to det +1) and mm -> m
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return Similarity(q, 0.001, np.array([0.25, -1.5, 3.0]))


SIM = _similarity()


def _report() -> dict:
    from lineup.fit.quality import FitReport

    return FitReport(
        chamfer=0.000657890,
        hausdorff=0.0185,
        normal_deviation_deg=7.004,
        normal_deviation_p95_deg=38.716,
        flipped_faces=0,
        degenerate_faces=2,
        prior_chamfer=0.0247,
        transform=SIM.to_dict(),
        unit="mm",
        up_axis="z",
        forward_axis="-x",
        input_vertices=7298,
        input_faces=14592,
        fit_faces=14592,
        template_vertices=6082,
        seconds={"total": 9.276},
        repair={"summary": "repaired: dropped 155 degenerate faces"},
        interior={"summary": "outer skin (visibility): set aside 960 of 13120 faces",
                  "faces": 13120, "interior_faces": 960, "interior_area_fraction": 0.0612,
                  "bodies": [{"body": "shell", "faces": 12160, "interior_faces": 0},
                             {"body": "engine", "faces": 960, "interior_faces": 960}]},
        extended_vertices=363,
        unsupported_share=0.0412,
        input_noise=0.00213,
        input_denoised=True,
        prior={"centre": "mean", "replayed": 0.99967, "ring_planes": 0.76669,
               "tyre_rings": 0.01074},
        landmarks={"axis_aligned": False, "pitch_degrees": -1.2345,
                   "axles": {"input": {"front": 1.4919, "rear": -1.4584, "radius": [0.32, 0.318]},
                             "prior": {"front": 1.4796, "rear": -1.3947, "radius": [0.35, 0.35]},
                             "moved": [0.0123, -0.06367]}},
        passed=False,
        reasons=["prior_chamfer 0.0247 of the diagonal exceeds 0.0120"],
    ).to_dict()


REPORT = _report()

#: the template's vertex count in the landmark cases (the built-in family's)
N_TEMPLATE = 6082
#: landmark field texts; the API's verdict on each is computed below, not written down
LANDMARKS = [
    "",
    "{}",
    '{"0": [1, 2, 3]}',
    '{"6081": [0.5, -1, 2e-3], "12": [0, 0, 0]}',
    '{"03": [0, 0, 0]}',
    '{"6082": [0, 0, 0]}',
    '{"-1": [0, 0, 0]}',
    '{"a": [0, 0, 0]}',
    '{"1.5": [0, 0, 0]}',
    '{"3": [1, 2]}',
    '{"3": [1, 2, 3, 4]}',
    '{"3": [1, 2, null]}',
    '{"3": {"x": 1, "y": 2, "z": 3}}',
    "[1, 2, 3]",
    "not json",
    json.dumps({str(i): [0, 0, i] for i in range(200)}),
    json.dumps({str(i): [0, 0, i] for i in range(201)}),
]
#: texts the API coerces (a numeric string, a bool, a padded key) or takes although they
#: cannot be a point (1e999 = inf): the studio refuses them with a message instead
STRICTER = [
    '{"3": [1, 2, "3"]}',
    '{"3": [true, 0, 0]}',
    '{" 3": [0, 0, 0]}',
    '{"3": [1, 2, 1e999]}',
]
FIT_OPTIONS = {"set": "builtin", "template": "sedan", "up": "z", "forward": "-x", "unit": "mm",
               "landmarks": {"12": [0.1, 0.2, 0.3]}}
FIT_PARAMS = {"template": "sedan", "up_axis": "x", "forward_axis": "auto", "unit": "cm",
              "landmarks": {"12": [0.1, 0.2, 0.3], "40": [1, 2, 3]}, "mesh_id": "m",
              "prototype_set": "builtin"}


def _job_weights() -> list:
    from lineup.spectral.weights import MixWeights

    dump = lambda **kw: MixWeights(**kw).model_dump(mode="json")  # noqa: E731
    return [
        [dump(), 100],  # the API's default: style [100, 3000), not "to the top"
        [dump(content_band=(0, 20), style_band=(20, None), style_gain=1.5), 100],
        [dump(content_band=(0, 20), style_band=(20, 60), ramp=4, style_gain=0.25), 100],
        [dump(content_band=(0, 100), style_band=(100, None)), 30],  # past the sliders' k
        [dump(content_band=(0, 20), style_band=(20, None), content_gain=2.0), 100],
        [None, 100],  # no weights recorded: the API's defaults
    ]


JOB_WEIGHTS = _job_weights()


def _clamped_results() -> list[dict]:
    """Line-up results' extra as the worker writes it (MixWeights.clamped, none: absent)."""
    from lineup.spectral.weights import MixWeights

    out = []
    for bands in ({"content_band": (0, 60), "style_band": (60, 99999)},
                  {"content_band": (0, 7000), "style_band": (100, 8000)}, {}):
        clamped = MixWeights(**bands).clamped(6082)
        out.append({"weights_clamped": clamped} if clamped else {})
    return out


CLAMPED_RESULTS = _clamped_results()


def _label_rects() -> list:
    row = lambda xs, y, w=64: [  # noqa: E731
        {"left": x, "right": x + w, "top": y, "bottom": y + 18} for x in xs]
    cases = [
        {"rects": row(range(100, 400, 40), 200), "bounds": {"top": 0}},  # all on top of each other
        {"rects": row(range(0, 600, 100), 200), "bounds": {"top": 0}},  # clear: nothing moves
        {"rects": row(range(100, 400, 30), 4), "bounds": {"top": 0}},  # at the top edge
        {"rects": row([10, 10, 10, 10], 50, w=120), "bounds": None},  # one over another
    ]
    for _ in range(40):
        n = int(rng.integers(2, 9))
        xs = rng.uniform(0, 300, n)
        ys = rng.uniform(0, 200, n)
        ws = rng.uniform(30, 140, n)
        cases.append({"rects": [
            {"left": float(x), "right": float(x + w), "top": float(y), "bottom": float(y + 17)}
            for x, y, w in zip(xs, ys, ws, strict=True)], "bounds": {"top": 0}})
    return cases


LABEL_RECTS = _label_rects()


#: (interior ranges, faces): none, the boxes appended at the end, two runs, one past the end
INTERIOR_CASES = [[None, 10], [[[8, 10]], 10], [[[0, 2], [5, 6]], 10], [[[7, 20]], 10]]


@pytest.fixture(scope="module")
def out() -> dict:
    arg = {
        "t": [*T.tolist(), -0.5, 1.5],
        "p": P.ravel().tolist(),
        "q": Q.ravel().tolist(),
        "transform": SIM.to_dict(),
        "report": REPORT,
        "landmarks": LANDMARKS + STRICTER,
        "nTemplate": N_TEMPLATE,
        "fitOptions": FIT_OPTIONS,
        "fitParams": FIT_PARAMS,
        "jobWeights": JOB_WEIGHTS,
        "clampedResults": CLAMPED_RESULTS,
        "labelRects": LABEL_RECTS,
        "interiorCases": INTERIOR_CASES,
    }
    proc = subprocess.run(
        ["node", str(SCRIPT), json.dumps(arg)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    return json.loads(proc.stdout.splitlines()[-1])


def test_viridis_matches_matplotlib(out: dict) -> None:
    import matplotlib

    ref = matplotlib.colormaps["viridis"](T)[:, :3]
    js = np.array(out["viridis"][: len(T)])
    stops = np.arange(0, len(T), 10)  # t = 0, 0.05, ..., 1: the table's own stops
    assert np.abs(js[stops] - ref[stops]).max() <= 5e-4 + 1e-12
    # between stops a chord of a smooth curve: 0.013 at most (dense check in matplotlib)
    assert np.abs(js - ref).max() < 0.015
    # outside [0, 1] the map clamps to its ends
    assert out["viridis"][-2] == out["viridis"][0]
    assert out["viridis"][-1] == out["viridis"][len(T) - 1]


def test_displacement_is_the_vertex_distance(out: dict) -> None:
    ref = np.linalg.norm(P.astype(np.float32) - Q.astype(np.float32), axis=1)
    np.testing.assert_allclose(out["displacement"], ref, rtol=1e-6, atol=1e-6)


def test_loss_series_accumulation(out: dict) -> None:
    assert out["accumulated"] == [[0, 10], [3, 6], [5, 4]]
    assert out["afterMemberSwitch"] == [[0, 7]]
    assert out["sameMember"] == [[0, 7], [1, 5]]
    # a full list replaces the samples; records without a loss are skipped
    assert out["fullList"] == [[0, 3], [1, 2]]
    assert out["noInfo"] == 0
    assert out["toSeries"] == [[0, 1], [7, 0.5]]


def test_items_of_list_answers(out: dict) -> None:
    assert out["itemsOf"] == [2, 3, 1, 0]


def test_similarity_matrix_is_the_fits_similarity(out: dict) -> None:
    ref = SIM.apply(P)
    np.testing.assert_allclose(np.reshape(out["similarity"], (-1, 3)), ref, rtol=0, atol=1e-12)
    # the row-major 4x4 handed to THREE.Matrix4.set: [[s R, t], [0, 1]] on homogeneous P
    M = np.reshape(out["similarityRows"], (4, 4))
    homog = np.c_[P, np.ones(len(P))] @ M.T
    np.testing.assert_allclose(homog[:, :3], ref, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(homog[:, 3], 1.0)


def test_interior_groups_dim_exactly_the_faces_set_aside(out: dict) -> None:
    for (ranges, n), groups in zip(INTERIOR_CASES, out["interiorGroups"], strict=True):
        # the groups tile the index buffer, material 1 exactly on the ranges' faces
        assert groups[0][0] == 0 and sum(c for _, c, _ in groups) == 3 * n
        assert all(a[0] + a[1] == b[0] for a, b in zip(groups, groups[1:], strict=False))
        dim = {f for s, c, m in groups if m == 1 for f in range(s // 3, (s + c) // 3)}
        want = {f for a, b in (ranges or []) for f in range(a, min(b, n))}
        assert dim == want


def test_report_rows(out: dict) -> None:
    rows = {key: text for key, _label, text in out["reportRows"]}
    r = REPORT
    assert rows["verdict"] == "refused (fit-quality-too-low)"
    assert rows["chamfer"] == f"{100 * r['chamfer']:.3f} %"
    assert rows["hausdorff"] == f"{100 * r['hausdorff']:.3f} %"
    assert rows["prior_chamfer"] == f"{100 * r['prior_chamfer']:.3f} %"
    assert rows["normal_deviation_deg"] == (
        f"{r['normal_deviation_deg']:.2f}° / {r['normal_deviation_p95_deg']:.2f}°"
    )
    assert rows["flipped_faces"] == "0" and rows["degenerate_faces"] == "2"
    assert rows["unit"] == "mm (scale 0.001)"
    assert rows["axes"] == "up z, forward -x"
    assert rows["translation"] == "0.250, -1.500, 3.000"
    assert rows["vertices"] == "7298 → 6082"
    assert rows["seconds"] == f"{r['seconds']['total']:.1f} s"
    assert rows["repair"] == r["repair"]["summary"]
    assert rows["interior"] == "960 of 13120 faces (6.1 % of the area); from engine 960/960"
    assert rows["extended_vertices"] == (
        "363 of 6082 vertices (no input near them, 4.1 % of the surface)")
    assert rows["replayed"] == f"{100 * r['prior']['replayed']:.1f} % of the vertices"
    assert rows["ring_planes"] == f"{100 * r['prior']['ring_planes']:.1f} % of the vertices"
    assert rows["tyre_rings"] == f"{100 * r['prior']['tyre_rings']:.1f} % of the vertices"
    assert rows["pitch_degrees"] == f"pitch {r['landmarks']['pitch_degrees']:.2f}°"
    from lineup.fit.noise import NOISE_WARN

    assert out["noiseWarn"] == NOISE_WARN  # the page's copy of the threshold
    assert rows["input_noise"] == (
        f"{100 * r['input_noise']:.3f} % (noisy, a scan? the fit is less exact above "
        f"{100 * NOISE_WARN:.3f} %, smoothed along the normals before the fit)"
    )
    assert out["cleanNoiseRow"][2] == "0.020 %"  # below the threshold: the number only
    ax = r["landmarks"]["axles"]
    assert rows["axles"] == (
        f"front axle {100 * ax['moved'][0]:.1f} cm, rear {100 * ax['moved'][1]:.1f} cm "
        f"(wheelbase {ax['input']['front'] - ax['input']['rear']:.3f} m)"
    )


def _api_landmarks(text: str) -> tuple[bool, dict | None]:
    """What ``POST /v1/meshes/{id}/fit`` does with the field's text as ``landmarks``:
    (accepted, the landmarks it fits with: None = none). Empty text sends none."""
    from pydantic import ValidationError

    from service.models import FitCreate

    if not text.strip():
        return True, None
    try:
        body = FitCreate.model_validate({"landmarks": json.loads(text)})
    except (ValueError, ValidationError):
        return False, None
    # the route's check (service/api/routes/meshes.py create_fit)
    if body.landmarks and any(not 0 <= i < N_TEMPLATE for i in body.landmarks):
        return False, None
    return True, body.landmarks or None


def test_fit_options_are_the_apis() -> None:
    """The selects of the page offer exactly the API's axes and units."""
    import re
    from typing import get_args

    from lineup.fit.frame import Axis, Unit

    html = (REPO / "service/studio/index.html").read_text()

    def values(select_id: str) -> list[str]:
        body = re.search(rf'<select id="{select_id}">(.*?)</select>', html, re.S)
        assert body, select_id
        out = []
        for attrs, text in re.findall(r"<option([^>]*)>([^<]*)</option>", body.group(1)):
            v = re.search(r'value="([^"]*)"', attrs)
            out.append(v.group(1) if v else text.strip())
        return out

    assert values("fit-up") == values("fit-forward") == list(get_args(Axis))
    assert values("fit-unit") == list(get_args(Unit))


def test_fit_option_lists_match(out: dict) -> None:
    from typing import get_args

    from lineup.fit.frame import Axis, Unit

    assert out["axes"] == list(get_args(Axis)) and out["units"] == list(get_args(Unit))


def test_landmarks_field_accepts_what_the_api_accepts(out: dict) -> None:
    js = dict(zip(LANDMARKS + STRICTER, out["landmarks"], strict=True))
    accepted = 0
    for text in LANDMARKS:
        ok, landmarks = _api_landmarks(text)
        got = js[text]
        assert (got["error"] is None) == ok, (text[:60], got)
        if ok:
            accepted += 1
            parsed = None if got["landmarks"] is None else {
                int(k): tuple(v) for k, v in got["landmarks"].items()}
            assert parsed == landmarks, text[:60]
        else:
            assert got["error"].startswith("Landmarks:"), got
    assert 0 < accepted < len(LANDMARKS)  # both verdicts are exercised
    for text in STRICTER:
        assert _api_landmarks(text)[0], f"the API takes {text}: not a stricter case"
        assert js[text]["error"], f"the studio refuses {text}"


def test_fit_body_is_a_fit_request(out: dict) -> None:
    from service.models import FitCreate

    body = FitCreate.model_validate(out["fitBody"])
    o = FIT_OPTIONS
    assert (body.prototype_set, body.template, body.up_axis, body.forward_axis, body.unit) == (
        o["set"], o["template"], o["up"], o["forward"], o["unit"])
    assert body.landmarks == {12: (0.1, 0.2, 0.3)}


def test_option_rows(out: dict) -> None:
    rows = {key: text for key, _label, text in out["optionRows"]}
    assert rows["template"] == "sedan"
    assert rows["asked"] == "up x, forward auto, unit cm, 2 landmarks"
    # the jobs list's label: only what is not the default
    assert out["optionsLabel"] == ["sedan, up x, unit cm, 2 landmarks", "compact"]


def test_event_stream_idle_watchdog(out: dict) -> None:
    assert out["idleStream"] == {"end": "stream-idle", "events": [["snapshot", "running"]]}
    assert out["keptAlive"] == {"end": "closed", "events": [["status", "succeeded"]]}


def test_report_labels_say_given_or_detected(out: dict) -> None:
    default, auto, given = out["reportLabels"]
    assert default == auto  # "auto" is what no option means
    assert (auto["unit"], auto["axes"]) == ("Unit detected", "Axes detected")
    assert (given["unit"], given["axes"]) == ("Unit (given)", "Axes (up given, forward detected)")


def test_fit_body_without_a_template_is_the_apis_default(out: dict) -> None:
    from service.models import FitCreate

    assert "template" not in out["fitBodyDefault"]
    assert FitCreate.model_validate(out["fitBodyDefault"]).template is None


def test_bands_defaults_and_jobs(out: dict) -> None:
    from lineup.spectral.weights import MixWeights

    bands = out["bands"]
    for k, w in zip([30, 100, 300], bands["defaults"], strict=True):
        MixWeights.model_validate(w)
        split = min(100, k)
        assert w == {"content_band": [0, split], "style_band": [split, None], "ramp": 0,
                     "style_gain": 1}
    got = bands["fromJob"]
    for case in got:
        MixWeights.model_validate(case["weights"])
    # back on the sliders exactly when they can hold it, else it says why
    assert [c["exact"] for c in got] == [False, True, True, False, False, False]
    assert got[0]["why"] == ["style band ends at 3000, not the top"]
    for i in (1, 2):
        want = MixWeights.model_validate(JOB_WEIGHTS[i][0])
        assert MixWeights.model_validate(got[i]["weights"]).model_dump() == want.model_dump()
    assert any("past k = 30" in why for why in got[3]["why"])
    assert got[4]["why"] == ["content gain 2"]


def test_bands_note(out: dict) -> None:
    notes = out["bands"]["notes"]
    assert [n["state"] for n in notes] == ["default", "default", "tuned", "job", "default"]
    assert notes[0]["text"] == ("Bands: the defaults (content [0, 100), style [100, top), ramp 0, "
                                "style gain 1.00).")
    assert "within the set's k = 30" in notes[1]["text"] and "content [0, 30)" in notes[1]["text"]
    assert notes[2]["text"] == ("Using your tuned bands: content [0, 20), style [20, top), ramp 0, "
                                "style gain 1.50.")
    assert notes[3]["text"].startswith(
        "Using the bands of the shown line-up (abc): content [0, 20)")
    assert out["bands"]["describe"] == "content [0, 20), style [20, 60), ramp 4, style gain 1.50"


def test_bands_past_the_spectrum_are_said(out: dict) -> None:
    # CLAMPED_RESULTS: what MixWeights.clamped puts in a line-up's result (docs/api.md)
    assert out["bands"]["clamped"] == [
        "Past the spectrum: the style band ran as [60, 6082), the top of the spectrum.",
        "Past the spectrum: the content band ran as [0, 6082), the style band ran as "
        "[100, 6082), the top of the spectrum.",
        "",
    ]


def test_labels_never_overlap(out: dict) -> None:
    cases = out["labels"]
    assert len(cases) == len(LABEL_RECTS)
    assert [c["overlapsLeft"] for c in cases] == [0] * len(cases)
    assert [c["aboveBounds"] for c in cases] == [0] * len(cases)
    assert cases[1]["dy"] == [0] * 6  # clear labels stay where they are
    assert sum(1 for d in cases[0]["dy"] if d) >= 3  # and the pile was spread


def test_seam_split_members_show_their_mesh_vertices(out: dict) -> None:
    """viewer.js spread(): mesh-order positions onto a seam-split file's vertices, as
    lineup.surface.split_seams lays them out (copies after the n mesh vertices)."""
    from lineup.surface import split_seams

    F = np.array([[0, 1, 2], [2, 1, 3]])
    uv = np.array([[[0, 0], [1, 0], [0, 1]], [[0, 1], [1, .5], [1, 1]]], np.float32)
    s = split_seams(4, F, uv)
    xyz = P[:4].astype(np.float32)
    assert s.source.tolist() == [0, 1, 2, 3, 1]
    want = xyz[[0, 1, 2, 3, 1, 2]].reshape(-1)  # the seam map the node side was given
    np.testing.assert_array_equal(np.asarray(out["spread"], np.float32), want)
    assert out["seamHead"] == [4, 3, 0]


def test_the_studio_loader_reads_meshopt_glbs_with_threes_decoder(tmp_path: Path) -> None:
    """service/studio/gltf.js: GLTFLoader + MeshoptDecoder from node_modules/three reads a
    meshopt-compressed line-up as the plain one: same members, vertex counts, and bounds
    within the quantization step (r / 131070 per member, r its bounding-cube edge).
    (Draco decodes in a Web Worker: only in a page.)"""
    from lineup.gltf import lineup_to_glb
    from lineup.gltf_compression import available
    from tests.lineup.test_gltf_compression import _members

    if not available("meshopt"):
        pytest.skip("needs the gltf-compression extra")
    members = _members()
    paths = []
    for c in ("none", "meshopt"):
        paths.append(tmp_path / f"{c}.glb")
        paths[-1].write_bytes(lineup_to_glb(members, compression=c))
    proc = subprocess.run(["node", str(SCRIPT.with_name("gltf_decode.mjs")), *map(str, paths)],
                          cwd=REPO, capture_output=True, text=True, timeout=60, check=True)
    plain, packed = (json.loads(line)["meshes"] for line in proc.stdout.splitlines())
    assert [m["vertices"] for m in packed] == [m.mesh.n_vertices for m in members]
    for a, b, m in zip(plain, packed, members, strict=True):
        step = float(np.max(np.ptp(m.mesh.vertices, axis=0))) / 131070
        np.testing.assert_allclose(b["min"], a["min"], rtol=0, atol=step + 1e-6)
        np.testing.assert_allclose(b["max"], a["max"], rtol=0, atol=step + 1e-6)


def test_a_multi_material_original_is_drawn_whole_in_face_order(tmp_path: Path) -> None:
    """service/studio/ghost.js ``originalGeometry``: the original under a fit is every
    primitive of the downloaded GLB in turn (a material run each, in face order), so the
    report's interior ranges (indices of the stored mesh's faces) dim the right faces.
    The corners of face ``f`` must be the stored mesh's ``V[F[f]]`` (float32), for all
    faces: drawing the first primitive only gave a quarter of them here."""
    import trimesh

    from lineup.gltf import mesh_to_glb, read_glb_json
    from lineup.mesh import Mesh
    from lineup.surface import Material, Surface, with_surface

    s = trimesh.creation.icosphere(2)
    V, F = np.asarray(s.vertices) * 1.7 + (0.5, -2.0, 3.0), np.asarray(s.faces)
    # four runs of two materials (A B A B), the way a CAD export lists its panels
    runs = np.repeat([0, 1, 0, 1], len(F) // 4)
    runs = np.concatenate([runs, np.full(len(F) - len(runs), 1)])
    surf = Surface(len(F), None, (Material("paint", (0.8, 0.1, 0.1, 1.0)), Material("glass")),
                   runs.astype(np.int32))
    glb = mesh_to_glb(with_surface(Mesh(V, F, "car"), surf))
    assert len(read_glb_json(glb)["meshes"][0]["primitives"]) == 4
    path = tmp_path / "original.glb"
    path.write_bytes(glb)
    proc = subprocess.run(["node", str(SCRIPT.with_name("ghost_geometry.mjs")), str(path)],
                          cwd=REPO, capture_output=True, text=True, timeout=60, check=True)
    got = json.loads(proc.stdout.splitlines()[-1])
    assert got["parts"] == 4 and got["faces"] == len(F)
    corners = np.asarray(got["corners"]).reshape(len(F), 3, 3)
    np.testing.assert_allclose(corners, V[F].astype(np.float32), rtol=0, atol=1e-6)
