"""File type detection (lineup.meshio.sniff): random, empty, binary-in-text and truncated files."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from lineup.errors import MeshError
from lineup.meshio import export_mesh, load_mesh
from tests.lineup.meshio.helpers import error_code, grid, tetra


@pytest.mark.parametrize("fmt", ["obj", "ply", "stl", "off", "glb", "gltf"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_bytes(fmt, seed):
    data = np.random.default_rng(seed).bytes(3000)
    with pytest.raises(MeshError) as ei:
        load_mesh(data, fmt)
    assert error_code(ei) == "unparseable-mesh"


def test_binary_inside_obj():
    """Valid-looking text followed by binary garbage (NUL bytes) is refused."""
    good = export_mesh(tetra(), "obj")
    with pytest.raises(MeshError) as ei:
        load_mesh(good + b"\x00\x01\x02" * 50, "obj")
    assert error_code(ei) == "unparseable-mesh"
    # a Latin-1 comment is still text
    latin = b"# mod\xe8le\n" + good
    assert load_mesh(latin, "obj").n_faces == 4


def test_truncated_glb():
    glb = export_mesh(grid(), "glb")
    cut = glb[:-64]
    with pytest.raises(MeshError) as ei:
        load_mesh(cut, "glb")
    assert error_code(ei) == "unparseable-mesh" and "truncated" in str(ei.value)
    # header patched to the cut length: the chunk itself is short now
    patched = cut[:8] + struct.pack("<I", len(cut)) + cut[12:]
    with pytest.raises(MeshError) as ei:
        load_mesh(patched, "glb")
    assert error_code(ei) == "unparseable-mesh"


def test_file_type_from_the_type_or_the_name():
    from lineup.meshio.sniff import file_type

    assert file_type("car.OBJ", None) == "obj"
    assert file_type("car.obj", ".PLY") == "ply"  # the given type wins
    assert file_type(None, "glb") == "glb"
    with pytest.raises(MeshError) as ei:
        file_type("car.fbx", None)
    assert error_code(ei) == "unsupported-format" and "obj" in ei.value.detail
    with pytest.raises(MeshError):
        file_type(None, None)


def test_binary_is_told_from_text():
    from lineup.meshio.sniff import looks_binary

    assert looks_binary(b"v 0 0 0\x00")
    assert looks_binary(b"v 0 0 0\n" * 10 + b"\x01\x02")  # 2 of 82 bytes: > 1 %
    assert not looks_binary(b"v 0 0 0\n" * 100 + b"\x01")  # 1 of 801 bytes
    assert not looks_binary(b"# mod\xe8le\tcar\r\nv 0 0 0\n")  # Latin-1, tabs, CRLF


def test_cad_is_recognised_by_content_whatever_the_name():
    from lineup.meshio.sniff import is_cad

    step = b"ISO-10303-21;\nHEADER;\n"
    assert is_cad(step, "obj") and is_cad(b"anything", "step")
    assert not is_cad(b"v 0 0 0\n", "obj")
