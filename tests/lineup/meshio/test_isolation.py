"""The memory-capped parse child (lineup.meshio.isolation)."""

from __future__ import annotations

import pytest

from lineup.errors import MeshError, MeshTooLargeError
from lineup.meshio import MeshLimits, load_mesh
from tests.lineup.meshio.helpers import big_obj


def test_isolated_parse_bounds_the_callers_memory(tmp_path):
    """A 20 MB OBJ parsed in the capped child: same mesh as in-process, and the caller's
    peak RSS grows by less than 4 x the file + 200 MB (the service's bound) -- in fact by
    about one copy of the file, since only the arrays come back."""
    import subprocess
    import sys

    path = tmp_path / "big.obj"
    size = big_obj(path, 250)
    script = (
        "import resource, sys\n"
        "from lineup.meshio import load_mesh, MeshLimits\n"
        "data = open(sys.argv[1], 'rb').read()\n"
        "r0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        "m = load_mesh(data, 'obj', limits=MeshLimits(isolate_above_bytes=1 << 20))\n"
        "print(m.n_vertices, m.n_faces, m.geometry_hash,"
        " (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - r0) * 1024)\n"
    )
    out = subprocess.run([sys.executable, "-c", script, str(path)], capture_output=True,
                         check=True, text=True).stdout.split()
    ref = load_mesh(path)
    assert (int(out[0]), int(out[1]), out[2]) == (ref.n_vertices, ref.n_faces, ref.geometry_hash)
    assert int(out[3]) <= 4 * size + 200 * 2**20


def test_isolated_parse_over_its_memory_budget_is_a_422(tmp_path):
    path = tmp_path / "big.obj"
    big_obj(path, 250)
    limits = MeshLimits(isolate_above_bytes=1 << 20, parse_memory_bytes=8 * 2**20)
    with pytest.raises(MeshError) as ei:
        load_mesh(path.read_bytes(), "obj", limits=limits)
    assert ei.value.code == "mesh-too-complex" and "8 MiB" in ei.value.detail
    # errors found in the child come back as themselves
    with pytest.raises(MeshTooLargeError):
        load_mesh(path.read_bytes(), "obj",
                  limits=MeshLimits(max_vertices=1000, isolate_above_bytes=1 << 20))


def test_errors_raised_in_the_child_come_back_as_themselves():
    """The child's MeshError (with its code and extras) is rebuilt in the caller: a bad
    face index found while parsing, and the glTF census refusing an instancing bomb."""
    from lineup.cars import car
    from lineup.meshio.isolation import parse_isolated
    from tests.lineup.meshio.helpers import instanced_glb

    with pytest.raises(MeshError) as ei:
        parse_isolated(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 8\n", "obj", MeshLimits(), None)
    assert ei.value.code == "face-index-out-of-range"
    with pytest.raises(MeshTooLargeError) as ei:
        parse_isolated(instanced_glb(car("gt"), 2000), "glb", MeshLimits(), None)
    assert "instanced" in ei.value.detail and ei.value.extra["limit"] == 2_000_000
