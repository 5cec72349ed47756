"""Instanced scenes count their instances before decoding, and the parse goes to the
capped child by its *estimated* memory, not its file size (issue 20, item 1)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from lineup.cars import car
from lineup.meshio import MeshLimits, estimate_load_bytes
from lineup.meshio import read as read_module
from lineup.meshio.formats import READERS
from lineup.meshio.limits import needs_isolation
from tests.lineup.meshio.helpers import instanced_glb

#: the API's thresholds (service/api/routes/meshes.py)
API_LIMITS = MeshLimits(isolate_above_bytes=4 * 2**20, isolate_estimate_above_bytes=32 * 2**20)


def test_an_instanced_glb_announces_every_instance():
    """300 nodes instancing the 6082-vertex car: 300 x 6082 = 1 824 600 vertices and
    300 x 12160 faces, counted from the JSON before any accessor is decoded."""
    c = car("gt")
    data = instanced_glb(c, 300)
    assert len(data) < 400_000
    counts = READERS["glb"].header_counts(data)
    assert counts == (300 * 6082, 300 * c.n_faces) == (1_824_600, 300 * c.n_faces)
    assert "300 node instances" in counts.note
    # a small file with a large estimated parse goes to the child; the car alone does not
    assert len(data) < API_LIMITS.isolate_above_bytes
    assert estimate_load_bytes(*counts) > API_LIMITS.isolate_estimate_above_bytes
    assert needs_isolation(data, counts, API_LIMITS)
    single = instanced_glb(c, 1)
    assert not needs_isolation(single, READERS["glb"].header_counts(single), API_LIMITS)


def test_the_estimate_not_the_file_size_sends_a_parse_to_the_child(monkeypatch):
    """load_mesh with the API's limits parses (and validates) the 40-instance GLB in
    the child: 40 x (6082 x 96 B + 12160 x 192 B) = 117 MB estimated > 32 MiB, from a
    32 KB file; two instances (5.8 MB estimated) are parsed in this process."""
    calls = []
    real = read_module.parse_isolated

    def spy(*a, **kw):
        calls.append(kw.get("validated"))
        return real(*a, **kw)

    monkeypatch.setattr(read_module, "parse_isolated", spy)
    c = car("gt")
    data = instanced_glb(c, 40)
    assert estimate_load_bytes(40 * 6082, 40 * c.n_faces) > 32 * 2**20
    mesh = read_module.load_mesh(data, "glb", limits=API_LIMITS)
    assert mesh.n_vertices == 40 * 6082 and calls == [True]
    read_module.load_mesh(instanced_glb(c, 2), "glb", limits=API_LIMITS)
    assert calls == [True]  # 2 instances: parsed here


@pytest.mark.slow
def test_the_300_instance_glb_costs_the_caller_only_its_arrays(tmp_path):
    """The 313 KB-class GLB of issue 20 took the API from 155 to 1138 MB; parsed in the
    child, the caller's peak grows by the arrays that come back (1.82 M x 24 B + 3.65 M
    x 24 B = 131 MB, read straight into their buffers) -- under 4 x the file + 200 MB."""
    path = tmp_path / "instanced.glb"
    path.write_bytes(instanced_glb(car("gt"), 300))
    script = (
        "import resource, sys\n"
        "from lineup.meshio import load_mesh, MeshLimits\n"
        "data = open(sys.argv[1], 'rb').read()\n"
        "r0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        "lim = MeshLimits(isolate_above_bytes=4 << 20, isolate_estimate_above_bytes=32 << 20)\n"
        "m = load_mesh(data, 'glb', limits=lim)\n"
        "print(m.n_vertices, (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - r0) * 1024)\n"
    )
    out = subprocess.run([sys.executable, "-c", script, str(path)], capture_output=True,
                         check=True, text=True).stdout.split()
    size = path.stat().st_size
    assert int(out[0]) == 300 * 6082
    assert int(out[1]) <= 4 * size + 200 * 2**20
