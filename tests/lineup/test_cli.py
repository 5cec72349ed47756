"""The ``lineup`` console script, end to end (small bands keep the eigensolves cheap)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lineup import cars
from lineup.cli import build_parser, main, parse_band
from lineup.errors import BandError
from lineup.meshio import load_mesh, load_scene_meshes, save_mesh
from tests.gltf_validator import validate_files, validator_missing_reason

REPO = Path(__file__).resolve().parents[2]
FAST = ["--content-band", "0:20", "--style-band", "20:"]  # k = 20 bases, complement route


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(autouse=True)
def _env(cache_dir, monkeypatch):
    monkeypatch.setenv("LINEUP_CACHE_DIR", str(cache_dir))


def _valid(*paths: Path) -> None:
    if validator_missing_reason() is None:
        for rep in validate_files(paths):
            assert rep["issues"]["numErrors"] == 0, rep["issues"]["messages"]


def test_parse_band():
    assert parse_band("0:100") == (0, 100)
    assert parse_band("100:") == (100, None)
    assert parse_band(":50") == (0, 50)
    for bad in ("100", "a:b", "1:2:3"):
        with pytest.raises(BandError):
            parse_band(bad)


def test_cars_export(tmp_path, capsys):
    assert main(["cars", "-o", str(tmp_path), "--format", "ply", "-q"]) == 0
    files = sorted(tmp_path.glob("*.ply"))
    assert {f.stem for f in files} == set(cars.PROTOTYPE_NAMES + cars.STYLE_NAMES)
    for f in files:
        m = load_mesh(f)
        assert m.topology_id == cars.CAR_TOPOLOGY_ID
        np.testing.assert_array_equal(m.vertices, cars.car(f.stem).vertices.astype(np.float32))


def test_basis_writes_npz_and_uses_the_cache(tmp_path, capsys, cache_dir):
    from lineup.spectral.cache import decode_basis

    out = tmp_path / "b.npz"
    assert main(["basis", "sedan", "-k", "12", "-o", str(out), "-q"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["k"] == 12 and summary["n_vertices"] == cars.N_VERTICES
    assert abs(summary["eigenvalues_first"][0]) < 1e-8  # the constant mode
    basis = decode_basis(out.read_bytes())
    assert basis.eigenvectors.shape == (cars.N_VERTICES, 12)
    assert any(cache_dir.rglob("bases/*.npy"))  # LINEUP_CACHE_DIR was used (mapped layout)
    assert main(["basis", "sedan", "-k", "12", "-q"]) == 0
    assert json.loads(capsys.readouterr().out)["cache"]["hits"] == 1


def test_mix_matches_the_library_and_keeps_order(tmp_path, capsys):
    from lineup.spectral.mixing import mix

    out = tmp_path / "sedan-gt.obj"
    assert main(["mix", "sedan", "gt", "-o", str(out), *FAST, "-q"]) == 0
    got = load_mesh(out)
    assert np.array_equal(got.faces, cars.template_faces())
    expect = mix(cars.car("sedan"), cars.car("gt"), {"content_band": (0, 20),
                                                     "style_band": (20, None)})
    np.testing.assert_allclose(got.vertices, expect, atol=1e-6 * cars.car("sedan").diagonal)
    # a mesh mixed with itself through complementary bands is itself (file inputs too)
    src = save_mesh(cars.car("van"), tmp_path / "van.ply")
    same = tmp_path / "same.off"
    assert main(["mix", str(src), str(src), "-o", str(same), *FAST, "-q"]) == 0
    np.testing.assert_allclose(load_mesh(same).vertices, load_mesh(src).vertices, atol=1e-6)


def test_mix_method_and_its_deprecated_basis_alias(tmp_path, capsys):
    from lineup.spectral.mixing import mix

    via_method = tmp_path / "method.obj"
    assert main(["mix", "sedan", "gt", "-o", str(via_method), *FAST, "-q",
                 "--method", "spectral-shared"]) == 0
    assert "deprecated" not in capsys.readouterr().err
    via_basis = tmp_path / "basis.obj"
    assert main(["mix", "sedan", "gt", "-o", str(via_basis), *FAST, "-q",
                 "--basis", "shared"]) == 0
    err = capsys.readouterr().err
    assert err.count("warning: --basis is deprecated; use --method spectral-shared") == 1
    assert via_method.read_bytes() == via_basis.read_bytes()
    expect = mix(cars.car("sedan"), cars.car("gt"), {"content_band": (0, 20),
                                                     "style_band": (20, None)}, basis="shared")
    # the CLI projects through its cache's float32 bases: the style's whole geometry goes
    # through E^T M (not only a difference, as in the own-basis test above), so float32
    # rounding (~6e-8 relative) summed over 6k vertices reaches ~1e-6 of the diagonal
    np.testing.assert_allclose(load_mesh(via_method).vertices, expect,
                               atol=1e-5 * cars.car("sedan").diagonal)


def test_lineup_builtin_family_glb(tmp_path):
    out = tmp_path / "family.glb"
    png = tmp_path / "family.png"
    rc = main(["lineup", "gt", "-o", str(out), *FAST, "--colors", "--png", str(png),
               "--export-dir", str(tmp_path / "members"), "-q"])
    assert rc == 0
    members = load_scene_meshes(out)
    assert set(members) == set(cars.PROTOTYPE_NAMES)
    for name, m in members.items():  # each member in its prototype's vertex order
        assert np.array_equal(m.faces, cars.template_faces())
        assert np.abs(m.vertices - cars.car(name).vertices).max() < 0.3
    from lineup.gltf import read_glb_json

    doc = read_glb_json(out.read_bytes())
    assert [n["name"] for n in doc["nodes"]] == list(cars.PROTOTYPE_NAMES)
    ex = doc["nodes"][0]["extras"]
    assert ex["method"] == "spectral" and ex["style"]["name"] == "gt"
    assert ex["prototype"]["name"] == "compact"
    assert ex["weights"]["style_band"] == [20, None]
    assert doc["scenes"][0]["extras"]["style"]["name"] == "gt"
    assert "COLOR_0" in doc["meshes"][0]["primitives"][0]["attributes"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    exported = sorted((tmp_path / "members").glob("*.obj"))
    assert len(exported) == 5
    _valid(out)


def test_lineup_named_prototypes_and_mean(tmp_path):
    a = save_mesh(cars.car("sedan"), tmp_path / "a.obj")
    b = save_mesh(cars.car("suv"), tmp_path / "b.obj")
    out = tmp_path / "two.glb"
    assert main(["lineup", "rally", str(a), str(b), "-o", str(out), "--method", "mean",
                 "-q"]) == 0
    members = load_scene_meshes(out)
    assert set(members) == {"a", "b"}
    expect = 0.5 * (load_mesh(a).vertices + cars.car("rally").vertices)  # the paper's mean
    np.testing.assert_allclose(members["a"].vertices, expect, atol=1e-5)
    _valid(out)


def test_demo_writes_glb_and_pngs(tmp_path, capsys):
    assert main(["demo", "-o", str(tmp_path), "--style", "rally", *FAST]) == 0
    summary = json.loads(capsys.readouterr().out)
    for f in ("lineup.glb", "lineup.png", "lineup-displacement.png", "prototypes.png"):
        assert (tmp_path / f).stat().st_size > 1000
    assert summary["style"] == "rally" and summary["prototypes"] == list(cars.PROTOTYPE_NAMES)
    _valid(tmp_path / "lineup.glb")


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["mix", "sedan", "nope.obj", "-o", "x.obj"], "[not-found]"),
        (["mix", "sedan", "gt", "-o", "x.obj", "--style-band", "abc"], "[invalid-band]"),
        (["mix", "sedan", "gt", "-o", "x.obj", "--style-band", "9000:"], "[invalid-band]"),
        (["lineup", "notacar", "-o", "x.glb"], "[not-found]"),
        (["basis", "sedan.fbx"], "[unsupported-format]"),
    ],
)
def test_user_errors_exit_2_without_traceback(argv, needle, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("lineup: error:") and needle in err and "Traceback" not in err


def test_topology_mismatch_exit_2(tmp_path, capsys):
    from lineup.mesh import Mesh

    tet = Mesh(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]),
               np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]), "tet")
    path = save_mesh(tet, tmp_path / "tet.obj")
    out = str(tmp_path / "x.obj")
    assert main(["mix", "sedan", str(path), "-o", out, "--fit", "never"]) == 2
    assert "[topology-mismatch]" in capsys.readouterr().err
    # --fit auto (the default) tries to fit the sedan onto the tetrahedron and refuses
    assert main(["mix", "sedan", str(path), "-o", out, "-q"]) == 2
    assert "[fit-quality-too-low]" in capsys.readouterr().err


def test_console_script_of_the_library_imports_no_server(tmp_path):
    """``python -m lineup.cli`` (the library's own commands) runs; building its parser
    imports neither fastapi nor celery nor torch (the neural commands are registered
    lazily), and it has no server commands: those are the composition root's."""
    code = (
        "import sys, lineup.cli as c; c.build_parser(); "
        "bad = [m for m in ('fastapi', 'celery', 'torch', 'redis') if m in sys.modules]; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=REPO, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    proc = subprocess.run([sys.executable, "-m", "lineup.cli", "mix", "sedan", "missing.obj",
                           "-o", "x.obj"], capture_output=True, text=True, cwd=REPO,
                          env=dict(os.environ, LINEUP_CACHE_DIR=str(tmp_path)),
                          check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "lineup: error:" in proc.stderr
    text = build_parser().format_help()
    for sub in ("basis", "mix", "lineup", "demo", "cars", "fit", "stylize"):
        assert sub in text
    assert not {"api", "worker", "serve"} & set(build_parser()._subparsers._group_actions[0]
                                                .choices)


#: (command line without the flag, old flag, new flag, value, namespace attribute)
RENAMED = [
    (["mix", "a", "b", "-o", "x"], "--solver", "--route", "fast", "route"),
    (["mix", "a", "b", "-o", "x"], "--tolerance", "--route-tolerance", "0.01",
     "route_tolerance"),
    (["mix", "a", "b", "-o", "x"], "--gain", "--style-gain", "1.5", "style_gain"),
    (["lineup", "a", "-o", "x"], "--solver", "--route", "exact", "route"),
    (["lineup", "a", "-o", "x"], "--tolerance", "--route-tolerance", "0.01",
     "route_tolerance"),
    (["lineup", "a", "-o", "x"], "--gain", "--style-gain", "2", "style_gain"),
    (["lineup", "a", "-o", "x"], "--export-format", "--format", "ply", "format"),
    (["demo"], "--solver", "--route", "fast", "route"),
    (["basis", "a"], "--solver", "--eigensolver", "dense", "eigensolver"),
    (["fit", "a", "-o", "x"], "--up", "--up-axis", "z", "up_axis"),
    (["fit", "a", "-o", "x"], "--forward", "--forward-axis", "x", "forward_axis"),
    # registering stylize imports torch (lineup.neural.styles): a few seconds
    (["stylize", "a", "-o", "x"], "--faces", "--target-faces", "400", "target_faces"),
]


@pytest.mark.parametrize(("base", "old", "new", "value", "dest"), RENAMED,
                         ids=[f"{r[0][0]}{r[1]}" for r in RENAMED])
def test_renamed_flags_keep_their_old_spelling_with_a_warning(base, old, new, value, dest,
                                                              capsys):
    parser = build_parser(base[0])
    via_new = parser.parse_args([*base, new, value])
    assert "deprecated" not in capsys.readouterr().err
    via_old = parser.parse_args([*base, old, value])
    err = capsys.readouterr().err
    assert err.count(f"warning: {old} is deprecated; use {new}") == 1, err
    assert getattr(via_old, dest) == getattr(via_new, dest) != getattr(
        parser.parse_args(base), dest)
    # the help names only the new spelling (docs/glossary.md)
    sub = parser._subparsers._group_actions[0].choices[base[0]]
    text = sub.format_help()
    assert new in text and f"{old} " not in text and f"{old}\n" not in text


def test_lineup_prototype_set_folder_builtin_and_the_format(tmp_path, capsys):
    folder = tmp_path / "set"
    folder.mkdir()
    for name in ("sedan", "van"):
        save_mesh(cars.car(name), folder / f"{name}.obj")
    out = tmp_path / "set.glb"
    assert main(["lineup", "rally", "--prototype-set", str(folder), "-o", str(out),
                 "--method", "mean", "--export-dir", str(tmp_path / "m"), "--format", "ply",
                 "-q"]) == 0
    assert set(load_scene_meshes(out)) == {"sedan", "van"}
    assert sorted(p.name for p in (tmp_path / "m").iterdir()) == ["sedan.ply", "van.ply"]
    assert main(["lineup", "rally", "--prototype-set", "builtin", "-o", str(out),
                 "--method", "mean", "-q"]) == 0
    assert set(load_scene_meshes(out)) == set(cars.PROTOTYPE_NAMES)
    capsys.readouterr()
    assert main(["lineup", "rally", "sedan", "--prototype-set", "builtin", "-o", str(out),
                 "-q"]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(["lineup", "rally", "--prototype-set", str(tmp_path / "nope"), "-o",
                 str(out), "-q"]) == 2
    assert "[not-found]" in capsys.readouterr().err


def _face_coloured_cube():
    """A unit cube with 4 own vertices per face; the +z (front) face red, others blue."""
    from lineup.mesh import Mesh

    V, F, C = [], [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            u, v = [a for a in range(3) if a != axis]
            quad = []
            for du, dv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = np.zeros(3)
                p[axis], p[u], p[v] = sign, du, dv
                quad.append(p)
            base = len(V)
            V += quad
            tri = [[0, 1, 2], [0, 2, 3]]
            # orient outward: flip when the quad's normal points inward
            n = np.cross(quad[1] - quad[0], quad[2] - quad[0])
            if n[axis] * sign < 0:
                tri = [[0, 2, 1], [0, 3, 2]]
            F += [[base + i for i in t] for t in tri]
            C += [[1.0, 0, 0] if (axis == 2 and sign > 0) else [0, 0, 1.0]] * 4
    return Mesh(np.array(V), np.array(F), "cube"), np.array(C)


def test_render_camera_culling_and_colours(tmp_path):
    """Known answer: looking at the front (+z) the middle of the picture is the red
    face; from behind it is blue (back faces culled, far faces drawn first)."""
    import io

    from PIL import Image

    from lineup.render import RenderItem, render_items

    cube, colours = _face_coloured_cube()
    for view, red_expected in (((0.0, 0.0), True), ((180.0, 0.0), False)):
        png = render_items([RenderItem(cube, colors=colours)], tmp_path / "c.png",
                           views=(view,), panel_inches=3, dpi=60)
        img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
        h, w, _ = img.shape
        r, _, b = img[h // 2, w // 2]
        assert (r > b + 50) if red_expected else (b > r + 50), (view, r, b)
    assert (tmp_path / "c.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("suffix", [".usdz", ".step"])
def test_lineup_writes_usdz_and_step_by_the_output_suffix(tmp_path, suffix):
    """``-o x.usdz`` / ``-o x.step``: the same members (mean method: derived positions),
    one prim / one tessellated body per member."""
    a = save_mesh(cars.car("sedan"), tmp_path / "a.obj")
    b = save_mesh(cars.car("suv"), tmp_path / "b.obj")
    out = tmp_path / f"two{suffix}"
    if suffix == ".usdz":
        pytest.importorskip("pxr")
    else:
        pytest.importorskip("OCP")
    assert main(["lineup", "rally", str(a), str(b), "-o", str(out), "--method", "mean",
                 "-q"]) == 0
    expect = 0.5 * (load_mesh(a).vertices + cars.car("rally").vertices)
    if suffix == ".usdz":
        from pxr import Usd, UsdGeom

        from tests.usd_checker import assert_compliant

        assert_compliant(out.read_bytes(), ".usdz")
        stage = Usd.Stage.Open(str(out))
        prims = [p for p in stage.GetDefaultPrim().GetChildren() if p.GetName() != "Materials"]
        assert [p.GetName() for p in prims] == ["a", "b"]
        pts = np.asarray(UsdGeom.Mesh(prims[0].GetChild("geom")).GetPointsAttr().Get())
        np.testing.assert_allclose(pts, expect, atol=1e-5)
    else:
        from lineup.step import read_step_triangulations

        (Va, Fa), (Vb, _) = read_step_triangulations(out.read_bytes())
        assert len(Fa) == cars.car("sedan").n_faces
        # placed at its row slot: the shape is the member's, moved
        np.testing.assert_allclose(Va - Va.mean(0), expect - expect.mean(0), atol=1e-5)
