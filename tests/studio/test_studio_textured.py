"""The studio's viewer shows what a GLB wears, compressed or not (issue 23), in Chromium.

``viewer_textured.mjs`` loads GLBs into :class:`LineupViewer` (service/studio/viewer.js)
on a page served with the studio's own URLs, three.js's decoders from node_modules:
Spot with its checker texture (the paper's Figure 8) stays textured in all three
encodings, shows its 2930 mesh vertices while the file has one vertex per distinct
(v, vt) pair, and a re-mix moves the seam copies with their vertices; a meshopt line-up
shows the plain one's members and positions (within the quantization step); a member
of several materials (one primitive per run) is one member, each run in its material.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from lineup.gltf import lineup_to_glb, mesh_to_glb
from lineup.gltf_compression import available
from lineup.mesh import LineupMember, Mesh
from lineup.meshio import load_mesh
from lineup.surface import Material, split_seams, surface_of, with_surface

REPO = Path(__file__).resolve().parents[2]
SCRIPT = Path(__file__).with_name("viewer_textured.mjs")

pytestmark = [pytest.mark.browser]


def _missing() -> str | None:
    if not Path("/usr/bin/chromium").exists():
        return "/usr/bin/chromium is missing"
    if shutil.which("node") is None:
        return "node is not installed"
    for pkg in ("three", "playwright-core"):
        if not (REPO / "node_modules" / pkg / "package.json").is_file():
            return f"node_modules/{pkg} is missing: run `npm ci`"
    if not (available("meshopt") and available("draco")):
        return "needs the gltf-compression extra"
    return None


def test_textured_and_compressed_glbs_in_the_studio_viewer(tmp_path: Path) -> None:
    if (reason := _missing()) is not None:
        pytest.skip(reason)
    from tests.conftest import shared_mesh
    from tests.lineup.test_gltf_compression import _members
    from tests.lineup.test_surface import _two_material_quad_strip, checker_png

    d = tmp_path / "spot"
    d.mkdir()
    src = shared_mesh("common-3d-test-models/spot.obj")
    (d / "spot.obj").write_text("mtllib spot.mtl\nusemtl checker\n" + src.read_text())
    (d / "checker.png").write_bytes(checker_png())
    (d / "spot.mtl").write_text("newmtl checker\nKd 1 1 1\nmap_Kd checker.png\n")
    spot = load_mesh(d / "spot.obj")
    members = _members()
    files = []
    for c in ("none", "meshopt", "draco"):
        files.append(tmp_path / f"spot-{c}.glb")
        files[-1].write_bytes(mesh_to_glb(spot, compression=c))
    for c in ("none", "meshopt"):
        files.append(tmp_path / f"five-{c}.glb")
        files[-1].write_bytes(lineup_to_glb(members, compression=c))
    # several materials: one primitive per run of faces, one member in the viewer
    strip = _two_material_quad_strip()
    for c in ("none", "meshopt"):
        files.append(tmp_path / f"strip-{c}.glb")
        files[-1].write_bytes(lineup_to_glb(
            [LineupMember("strip", strip), LineupMember("plain", Mesh(strip.vertices,
                                                                      strip.faces, "p"))],
            compression=c))
    worn = surface_of(spot)
    halves = (np.arange(spot.n_faces) >= spot.n_faces // 2).astype(np.int32)
    two = with_surface(spot, replace(worn, materials=(worn.materials[0], Material("glass")),
                                     face_material=halves))
    files.append(tmp_path / "spot-two-draco.glb")
    files[-1].write_bytes(mesh_to_glb(two, compression="draco"))
    proc = subprocess.run(["node", str(SCRIPT), *map(str, files)], cwd=REPO,
                          capture_output=True, text=True, timeout=240)
    out = json.loads(proc.stdout.splitlines()[-1])
    assert "error" not in out and out["errors"] == [], out
    split = split_seams(spot.n_vertices, spot.faces, surface_of(spot).uv)
    for c in ("none", "meshopt", "draco"):
        (m,) = out[f"spot-{c}.glb"]
        assert m["textured"] and m["n"] == spot.n_vertices
        assert m["fileVertices"] == len(split.source)
        assert m["doubled"] and m["copiesFollow"]
    (m,) = out["spot-two-draco.glb"]  # two Draco primitives, one vertex set
    assert m["textured"] and m["n"] == spot.n_vertices and m["copiesFollow"]
    for c in ("none", "meshopt"):
        got = out[f"strip-{c}.glb"]
        assert [g["name"] for g in got] == ["strip", "plain"]
        assert got[0]["textured"] and got[0]["n"] == 6 and got[0]["copiesFollow"]
        assert not got[1]["textured"] and got[1]["fileVertices"] == 6
    plain, packed = out["five-none.glb"], out["five-meshopt.glb"]
    assert [m["name"] for m in packed] == [m["name"] for m in plain] == [
        m.name for m in members]
    for a, b, m in zip(plain, packed, members, strict=True):
        step = float(np.max(np.ptp(m.mesh.vertices, axis=0))) / 131070
        np.testing.assert_allclose(b["at"], a["at"], rtol=0, atol=1e-6)
        np.testing.assert_allclose(b["lo"], a["lo"], rtol=0, atol=2 * step + 1e-6)
        np.testing.assert_allclose(b["hi"], a["hi"], rtol=0, atol=2 * step + 1e-6)
