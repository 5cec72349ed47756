"""The numpy reader of plain OBJ files gives trimesh's arrays, bit for bit (issue 22).

Every OBJ in ``shared/data`` and generated cases: a file the plain reader takes must
give exactly trimesh's ``(vertices, faces)``; every other file must be left to trimesh
(``None``) and read as before -- UVs and materials included.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lineup.meshio import load_mesh
from lineup.meshio.formats import obj
from lineup.meshio.formats.obj_plain import parse_plain_obj
from lineup.meshio.parse import single_mesh
from tests.conftest import DATA, REPO, UMETANI_DIR


def trimesh_arrays(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """What the OBJ reader built before the plain path: trimesh's object, flattened."""
    return single_mesh(obj.read(data, 10**9, 10**9))


def assert_same(got: tuple[np.ndarray, np.ndarray], want: tuple[np.ndarray, np.ndarray]
                ) -> None:
    (V, F), (V0, F0) = got, want
    assert V.dtype == V0.dtype == np.float64 and F.dtype == F0.dtype == np.int64
    assert V.shape == V0.shape and F.shape == F0.shape
    # bit for bit: the sign of a zero and every last digit
    assert np.array_equal(V.view(np.uint64), V0.view(np.uint64))
    assert np.array_equal(F, F0)


SHARED_OBJS = sorted(DATA.rglob("*.obj")) if DATA.is_dir() else []


@pytest.mark.parametrize("path", SHARED_OBJS, ids=[p.name for p in SHARED_OBJS])
def test_every_shared_obj_is_trimesh_s_result_or_left_to_trimesh(path: Path) -> None:
    data = path.read_bytes()
    got = parse_plain_obj(data)
    if got is not None:
        assert_same(got, trimesh_arrays(data))


def test_the_umetani_cars_take_the_plain_path(umetani_paths: list[Path]) -> None:
    for path in umetani_paths:
        assert parse_plain_obj(path.read_bytes()) is not None, path.name
    assert (UMETANI_DIR / umetani_paths[0].name).is_file()


V4 = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 -0.0\nv 0.5 0.5 1e-3\n"

#: files the plain reader must read, as trimesh does
PLAIN = {
    "triangles": V4 + "f 1 2 3\nf 1 3 4\nf 1 2 5\n",
    "quads": V4 + "f 1 2 3 4\nf 2 3 5 1\n",
    "comments, blank lines, smoothing": "# header\n\n" + V4 + "s 1\n# faces\nf 1 2 3\n\n"
                                         "f 1 3 4\ns off\n",
    "crlf": (V4 + "f 1 2 3\nf 1 3 4\n").replace("\n", "\r\n"),
    "no final newline": V4 + "f 1 2 3\nf 1 3 4",
    "v after f": "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\nv 0 1 0\nf 1 3 4\n",
    "exponents and signs": "v 1e-19 -2.5E+3 +0.125\nv -6.63038e-19 1 .5\nv 3 4. -0\n"
                           "f 1 2 3\n",
    "many spaces": "v  0   0 0\nv 1 0  0 \nv 1 1 0\nf  1 2   3 \n",
}

#: files the plain reader must leave to trimesh (None), with what makes them not plain
NOT_PLAIN = {
    "polygons": V4 + "f 1 2 3 4 5\n",
    "triangles and quads": V4 + "f 1 2 3\nf 1 2 3 4\n",
    "negative indices": V4 + "f -5 -4 -3\n",
    "zero index": V4 + "f 0 1 2\n",
    "v/vt": V4 + "vt 0 0\nvt 1 0\nvt 1 1\nf 1/1 2/2 3/3\n",
    "v//vn": V4 + "vn 0 0 1\nf 1//1 2//1 3//1\n",
    "v/vt/vn": V4 + "vt 0 0\nvn 0 0 1\nf 1/1/1 2/1/1 3/1/1\n",
    "usemtl": V4 + "usemtl red\nf 1 2 3\n",
    "a material word in a comment": V4 + "# usemtl red\nf 1 2 3\n",
    "objects": "o a\n" + V4 + "f 1 2 3\ng b\nf 1 3 4\n",
    "vertex colours": "v 0 0 0 1 0 0\nv 1 0 0 0 1 0\nv 1 1 0 0 0 1\nf 1 2 3\n",
    "a tab": "v\t0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\n",
    "leading blank": " v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\n",
    "trailing comment": V4 + "f 1 2 3 # a face\n",
    "continuation": V4 + "f 1 2 \\\n3\n",
    "index past the end": V4 + "f 1 2 9\n",
    "a non-number": V4.replace("1e-3", "1x3") + "f 1 2 3\n",
    "nan": V4.replace("1e-3", "nan") + "f 1 2 3\n",
    "no faces": V4,
    "non-ascii": "# caf\u00e9\n" + V4 + "f 1 2 3\n",
    "lone cr": V4 + "f 1 2 3\rf 1 3 4\n",
    # 259 = 3 modulo 256: the per-line counts are bytes, the exact total catches it
    "259 numbers on a line": V4 + "v " + " ".join(["1"] * 259) + "\nf 1 2 3\n",
    "a face of 260 corners": V4 + "f " + " ".join(["1"] * 260) + "\n",
}


@pytest.mark.parametrize("name", PLAIN)
def test_plain_files_are_trimesh_s_arrays(name: str) -> None:
    data = PLAIN[name].encode()
    got = parse_plain_obj(data)
    assert got is not None
    assert_same(got, trimesh_arrays(data))


@pytest.mark.parametrize("name", NOT_PLAIN)
def test_other_files_are_left_to_trimesh(name: str) -> None:
    assert parse_plain_obj(NOT_PLAIN[name].encode("utf-8")) is None


def test_quads_are_split_as_trimesh_splits_them() -> None:
    V, F = parse_plain_obj(PLAIN["quads"].encode())
    # every quad's (0, 1, 2), then every quad's (2, 3, 0)
    assert F.tolist() == [[0, 1, 2], [1, 2, 4], [2, 3, 0], [4, 0, 1]]


def test_load_mesh_reads_a_plain_file_as_trimesh_did(tmp_path: Path) -> None:
    path = tmp_path / "quads.obj"
    path.write_text(PLAIN["quads"])
    mesh = load_mesh(path)
    assert_same((mesh.vertices, mesh.faces), trimesh_arrays(path.read_bytes()))


def test_uvs_and_materials_still_come_through_trimesh_s_path(tmp_path: Path) -> None:
    path = tmp_path / "uv.obj"
    path.write_text("mtllib uv.mtl\n" + V4 + "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
                    "usemtl red\nf 1/1 2/2 3/3\nf 1/1 3/3 4/4\n")
    (tmp_path / "uv.mtl").write_text("newmtl red\nKd 1 0 0\n")
    mesh = load_mesh(path)
    surface = mesh.metadata["surface"]
    assert surface.uv is not None and surface.uv.shape == (2, 3, 2)
    assert [m.name for m in surface.materials] == ["red"]
    assert mesh.faces.tolist() == [[0, 1, 2], [0, 2, 3]]


def test_reading_plain_objs_imports_no_trimesh(umetani_paths: list[Path]) -> None:
    """The point of the plain path: a CLI run over plain OBJs never pays trimesh's
    ~0.8 s of imports (scipy.spatial, networkx)."""
    code = ("import sys; from lineup.meshio import load_mesh; "
            f"[load_mesh(p) for p in {[str(p) for p in umetani_paths[:2]]!r}]; "
            "print([m for m in ('trimesh', 'scipy') if m in sys.modules])")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=REPO, env=dict(os.environ, PYTHONPATH=str(REPO)), check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_the_plain_parse_stays_below_the_load_estimate() -> None:
    """The isolated parse's memory cap is sized by ``estimate_load_bytes`` (trimesh's
    parse and validation): the plain reader's peak stays below it, a few times the file."""
    import tracemalloc

    from lineup import cars
    from lineup.meshio import export_mesh
    from lineup.meshio.limits import estimate_load_bytes
    from lineup.spectral import multilevel

    mesh = multilevel.subdivide(multilevel.subdivide(cars.car("sedan")))
    data = export_mesh(mesh, "obj")
    tracemalloc.start()
    try:
        got = parse_plain_obj(data)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert got is not None and np.array_equal(got[1], mesh.faces)
    assert peak < estimate_load_bytes(mesh.n_vertices, mesh.n_faces)
    assert peak < 5 * len(data)
