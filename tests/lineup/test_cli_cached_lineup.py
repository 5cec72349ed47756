"""The CLI's shared-basis line-up on prepared prototypes: exact, and light (issue 22).

``lineup lineup STYLE PROTOS --method spectral-shared`` with the prototypes' bases in
the cache: route ``auto`` takes the cached exact bases (``reason: cached``) and writes
the same GLB geometry as ``--route exact`` and as the library's exact line-up of the
meshes trimesh reads; and the whole run imports neither trimesh nor scipy nor tqdm
(the plain OBJ reader, lazy imports: what the ~1 s CLI target rests on).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lineup.cli import main
from lineup.gltf import read_glb_json, read_lineup_glb
from lineup.mesh import Mesh
from lineup.meshio.formats import obj
from lineup.meshio.parse import single_mesh
from lineup.spectral import BasisCache, MixWeights, style_lineup
from lineup.spectral import mixing as mixing_mod
from lineup.store import LocalStore
from tests.conftest import REPO

#: a small shared line-up (the paper's 0:100 / 100:3000, scaled down for a test)
BANDS = ["--content-band", "0:10", "--style-band", "10:60"]
W = MixWeights(content_band=(0, 10), style_band=(10, 60))


def _argv(style: Path, protos: list[Path], route: str, out: Path, cache: Path) -> list[str]:
    return ["lineup", str(style), *map(str, protos), "--method", "spectral-shared",
            "--route", route, *BANDS, "-o", str(out), "--cache", str(cache), "-q"]


def _positions(path: Path) -> list[np.ndarray]:
    members, _ = read_lineup_glb(path.read_bytes())
    return [m.mesh.vertices for m in members]


@pytest.fixture(scope="module")
def prepared(umetani_paths: list[Path], tmp_path_factory) -> tuple[Path, list[Path], Path]:
    """Style, three prototypes and a cache holding their 60-mode bases (one exact run)."""
    style, protos = umetani_paths[0], umetani_paths[1:4]
    cache = tmp_path_factory.mktemp("cache")
    out = cache.parent / "prepare.glb"
    assert main(_argv(style, protos, "exact", out, cache)) == 0
    return style, protos, cache


def test_auto_on_cached_bases_is_the_exact_line_up(prepared, tmp_path, monkeypatch) -> None:
    style, protos, cache = prepared
    # a 50-mode style band takes the filter (the cars' 2900 of 6146 modes, scaled down)
    monkeypatch.setattr(mixing_mod, "FAST_EXACT_MAX_K", 20)

    def refuse(*a: object, **k: object) -> None:
        raise AssertionError("the filter ran although cached bases cover the band")

    monkeypatch.setattr(mixing_mod, "style_band_fast", refuse)
    auto, exact = tmp_path / "auto.glb", tmp_path / "exact.glb"
    assert main(_argv(style, protos, "auto", auto, cache)) == 0
    assert main(_argv(style, protos, "exact", exact, cache)) == 0
    node = read_glb_json(auto.read_bytes())["nodes"][0]["extras"]
    assert (node["route"], node["reason"]) == ("exact", "cached")
    for a, e in zip(_positions(auto), _positions(exact), strict=True):
        assert np.array_equal(a, e)
    # ... and the library's exact line-up of the meshes as trimesh reads them
    def trimesh_mesh(p: Path) -> Mesh:
        return Mesh(*single_mesh(obj.read(p.read_bytes(), 10**9, 10**9)), p.stem)

    members = style_lineup(trimesh_mesh(style), {p.stem: trimesh_mesh(p) for p in protos},
                           W, method="spectral-shared", route="exact",
                           cache=BasisCache(LocalStore(cache)))
    for m, a in zip(members, _positions(auto), strict=True):
        assert np.array_equal(m.mesh.vertices.astype(np.float32), a.astype(np.float32))


def test_a_cli_line_up_on_cached_bases_imports_no_trimesh_scipy_tqdm(prepared, tmp_path
                                                                      ) -> None:
    style, protos, cache = prepared
    argv = _argv(style, protos, "auto", tmp_path / "auto.glb", cache)
    code = ("import sys; from lineup_server.cli import main; "
            f"rc = main({argv!r}); "
            "print(rc, [m for m in ('trimesh', 'scipy', 'tqdm', 'torch', 'fastapi', 'celery',"
            " 'httpx') if m in sys.modules])")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=REPO, env=dict(os.environ, PYTHONPATH=str(REPO)), check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split()[0] == "0" and proc.stdout.strip().endswith("[]"), proc.stdout
    doc = read_glb_json((tmp_path / "auto.glb").read_bytes())
    assert len(doc["nodes"]) == len(protos)
    assert json.dumps(doc["scenes"][0]["extras"]["members"]) == json.dumps(
        [p.stem for p in protos])
