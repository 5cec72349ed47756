"""The per-format readers and writers (lineup.meshio.formats) and their dispatch tables."""

from __future__ import annotations

import numpy as np
import pytest

from lineup.errors import MeshError
from lineup.meshio import export_mesh, load_mesh
from tests.lineup.meshio.helpers import assert_user_terms, glb_bytes, tetra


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
