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


def test_ingest_runs_finish_in_the_child_and_returns_only_its_value():
    """A file the estimate sends to the child is finished there (another process saw
    the mesh, the same mesh as here); a small file, or finish_in_child=False, here."""
    import os

    from lineup.cars import car
    from lineup.meshio import ingest_mesh
    from tests.lineup.meshio.helpers import finish_where, instanced_glb

    limits = MeshLimits(isolate_estimate_above_bytes=32 * 2**20)
    data = instanced_glb(car("gt"), 40)
    ref = load_mesh(data, "glb")
    want = (ref.n_vertices, ref.n_faces, ref.geometry_hash)
    *got, pid = ingest_mesh(data, "glb", finish=finish_where, limits=limits)
    assert tuple(got) == want and pid != os.getpid()
    *got, pid = ingest_mesh(data, "glb", finish=finish_where, limits=limits,
                            finish_in_child=False)
    assert tuple(got) == want and pid == os.getpid()
    small = instanced_glb(car("gt"), 1)
    assert ingest_mesh(small, "glb", finish=finish_where, limits=limits)[3] == os.getpid()


def test_what_finish_raises_in_the_child_comes_back_as_what_it_is():
    """A MeshError (the file's fault) as itself, with its extras; anything else (a store
    that failed) as IsolatedFinishError, never as the file's mesh-too-complex."""
    from lineup.cars import car
    from lineup.meshio import ingest_mesh
    from lineup.meshio.isolation import IsolatedFinishError
    from tests.lineup.meshio.helpers import finish_failing, finish_refusing, instanced_glb

    limits = MeshLimits(isolate_estimate_above_bytes=32 * 2**20)
    data = instanced_glb(car("gt"), 40)
    with pytest.raises(MeshError) as ei:
        ingest_mesh(data, "glb", finish=finish_refusing, limits=limits)
    assert ei.value.code == "degenerate-faces" and ei.value.extra["faces"] == 40 * 12160
    with pytest.raises(IsolatedFinishError, match="OSError: the store is read-only"):
        ingest_mesh(data, "glb", finish=finish_failing, limits=limits)
