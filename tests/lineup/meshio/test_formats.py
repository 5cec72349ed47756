"""The per-format readers and writers (lineup.meshio.formats) and their dispatch tables."""

from __future__ import annotations

import numpy as np
import pytest

from lineup.errors import MeshError
from lineup.meshio import export_mesh, load_mesh
from tests.lineup.meshio.helpers import assert_user_terms, error_code, glb_bytes, grid, tetra


def test_stl_round_trip_geometry():
    """STL has no shared vertices: three per triangle, in face order."""
    mesh = tetra()
    back = load_mesh(export_mesh(mesh, "stl"), "stl")
    assert back.n_faces == 4 and back.n_vertices == 12
    np.testing.assert_allclose(back.vertices[back.faces], mesh.vertices[mesh.faces], atol=1e-6)


@pytest.mark.parametrize("ft", ["obj", "off", "ply", "glb", "stl"])
def test_parse_failures_never_show_library_exceptions(ft):
    junk = {"obj": b"v 1 2\nf 1 2 x\n", "off": b"OFF\n3 1 0\n0 0\n",
            "ply": b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\nq\n",
            "glb": glb_bytes({"asset": {"version": "2.0"}, "meshes": 5}),
            "stl": b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0\nendsolid\n"}[ft]
    with pytest.raises(MeshError) as ei:
        load_mesh(junk, ft)
    assert_user_terms(ei.value)


def test_truncated_binary_ply_header_is_refused_before_parsing():
    data = (b"ply\nformat binary_little_endian 1.0\nelement vertex 100000\n"
            b"property float x\nproperty float y\nproperty float z\nend_header\n" + b"\0" * 64)
    with pytest.raises(MeshError) as ei:
        load_mesh(data, "ply")
    assert ei.value.code == "unparseable-mesh" and "truncated PLY" in ei.value.detail


def test_dispatch_tables_cover_every_file_type():
    """Every mesh type we read has a reader, CAD aside; every type we write a writer."""
    from lineup.cad import CAD_EXTENSIONS
    from lineup.meshio import READ_FORMATS, WRITE_FORMATS
    from lineup.meshio.formats import READERS, WRITERS

    assert set(READ_FORMATS) == set(READERS) | set(CAD_EXTENSIONS)
    assert WRITE_FORMATS == tuple(WRITERS) == ("obj", "ply", "off", "stl", "glb")


@pytest.mark.parametrize("fmt", ["obj", "ply", "off", "stl"])
def test_header_counts_are_what_the_reader_builds(fmt):
    """The counts checked against the caps before parsing are the built mesh's sizes
    (STL: three corners per triangle, none shared)."""
    from lineup.meshio.formats import READERS

    data = export_mesh(grid(7), fmt)
    mesh = load_mesh(data, fmt)
    assert READERS[fmt].header_counts(data) == (mesh.n_vertices, mesh.n_faces)


def test_header_counts_of_text_variants():
    """Tab-separated OBJ lines, an ASCII STL and an OFF whose counts line carries a
    comment are counted too (one counter per format, for every caller)."""
    from lineup.meshio.formats import READERS

    assert READERS["obj"].header_counts(b"v\t0 0 0\nv 1 0 0\nv\t0 1 0\nf\t1 2 3\n") == (3, 1)
    stl = tetra().to_trimesh().export(file_type="stl_ascii").encode()
    assert READERS["stl"].header_counts(stl) == (12, 4)
    assert READERS["off"].header_counts(b"OFF 4 2 0 # counts\n") == (4, 2)
    assert READERS["glb"].header_counts(export_mesh(tetra(), "glb")) == (4, 4)  # the census
    with pytest.raises(MeshError) as ei:
        READERS["off"].header_counts(b"OFF\n# no counts\n")
    assert error_code(ei) == "unparseable-mesh"
