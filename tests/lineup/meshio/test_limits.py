"""Caps (lineup.meshio.limits): sizes counted from the headers before anything is built."""

from __future__ import annotations

import pytest

from lineup.errors import MeshError, MeshTooLargeError
from lineup.meshio import MeshLimits, export_mesh, load_mesh
from tests.lineup.meshio.helpers import error_code, grid


def test_vertex_and_face_caps():
    data = export_mesh(grid(12), "obj")  # 144 vertices, 242 faces
    with pytest.raises(MeshTooLargeError) as ei:
        load_mesh(data, "obj", limits=MeshLimits(max_vertices=143))
    assert error_code(ei) == "mesh-too-large" and ei.value.status == 413
    assert ei.value.extra["limit"] == 143
    with pytest.raises(MeshTooLargeError):
        load_mesh(data, "obj", limits=MeshLimits(max_faces=241))
    load_mesh(data, "obj", limits=MeshLimits(max_vertices=144, max_faces=242))


def test_over_cap_header_is_refused_before_parsing() -> None:
    """A PLY header claiming 3M vertices is a 413 naming the cap, not a parse attempt.

    The body is empty, so a parser would fail with ``unparseable-mesh``: getting
    ``mesh-too-large`` proves the check ran on the header, before any allocation.
    """
    from lineup.meshio import estimate_load_bytes

    head = (b"ply\nformat binary_little_endian 1.0\nelement vertex 3000000\n"
            b"property float x\nproperty float y\nproperty float z\n"
            b"element face 6000000\nproperty list uchar int vertex_indices\nend_header\n")
    with pytest.raises(MeshError) as ei:
        load_mesh(head, "ply")
    assert error_code(ei) == "mesh-too-large" and ei.value.status == 413
    assert "2000000" in str(ei.value) and "GB" in str(ei.value)
    assert ei.value.extra["limit"] == 2_000_000
    # 96 B per vertex + 192 B per face (see estimate_load_bytes)
    assert ei.value.extra["estimated_bytes"] == estimate_load_bytes(3_000_000, 6_000_000)
    assert estimate_load_bytes(3_000_000, 6_000_000) == 96 * 3_000_000 + 192 * 6_000_000
    # the memory budget is checked the same way
    with pytest.raises(MeshError) as ei:
        load_mesh(head, "ply", limits=MeshLimits(max_vertices=10**8, max_faces=10**8,
                                                 max_memory_bytes=10**9))
    assert error_code(ei) == "mesh-too-large" and "would need about" in str(ei.value)


@pytest.mark.parametrize(
    ("ft", "data"),
    [
        ("obj", b"v 0 0 0\n" * 11 + b"f 1 2 3\n"),
        ("off", b"OFF\n# a comment\n11 1 0\n" + b"0 0 0\n" * 11 + b"3 0 1 2\n"),
        ("ply", b"ply\nformat ascii 1.0\nelement vertex 11\nproperty float x\n"
                b"property float y\nproperty float z\nelement face 1\n"
                b"property list uchar int vertex_indices\nend_header\n"
                + b"0 0 0\n" * 11 + b"3 0 1 2\n"),
    ],
)
def test_text_headers_are_counted_before_parsing(ft, data):
    with pytest.raises(MeshTooLargeError) as ei:
        load_mesh(data, ft, limits=MeshLimits(max_vertices=10))
    assert "11 vertices" in ei.value.detail


@pytest.mark.parametrize(
    ("ft", "data"),
    [
        ("obj", b"v\t0 0 0\n" * 11 + b"f 1 2 3\n"),
        ("off", b"OFF 11 1 0 # counts\n" + b"0 0 0\n" * 11 + b"3 0 1 2\n"),
        ("stl", b"solid x\n" + b"facet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n"
                b"vertex 0 1 0\nendloop\nendfacet\n" * 4 + b"endsolid x\n"),
    ],
)
def test_every_header_count_meets_the_same_check(ft, data):
    """One check for every announced count: the message names the cap and the memory
    estimate whichever format announced it (ASCII STL: 12 corners of 4 triangles)."""
    with pytest.raises(MeshTooLargeError) as ei:
        load_mesh(data, ft, limits=MeshLimits(max_vertices=10))
    assert ei.value.detail.startswith("the mesh has ") and "would need about" in ei.value.detail
    assert ei.value.extra["limit"] == 10 and "estimated_bytes" in ei.value.extra


def test_scene_meshes_are_counted_before_parsing_too():
    """load_scene_meshes refuses an over-cap header (the memory budget included)."""
    from lineup.meshio import load_scene_meshes

    head = (b"ply\nformat binary_little_endian 1.0\nelement vertex 3000000\n"
            b"property float x\nproperty float y\nproperty float z\nend_header\n")
    with pytest.raises(MeshTooLargeError):
        load_scene_meshes(head, "ply")
    with pytest.raises(MeshTooLargeError) as ei:
        load_scene_meshes(head, "ply", limits=MeshLimits(max_vertices=10**8,
                                                         max_memory_bytes=10**8))
    assert "would need about" in ei.value.detail
