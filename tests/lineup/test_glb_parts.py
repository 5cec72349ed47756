"""lineup.glb_parts: a member's own GLB put together from ranges of the line-up GLB is
the file write_mesh_glb writes for it, byte for byte."""

from __future__ import annotations

import io

import numpy as np
import pytest

from lineup import cars
from lineup.glb_parts import MemberPart, member_part
from lineup.gltf import plan_lineup_glb, write_mesh_glb
from lineup.mesh import LineupMember, Mesh
from lineup.surface import Material, Surface, Texture, with_surface
from tests.gltf_validator import assert_valid_glb
from tests.lineup.test_surface import checker_png


def _members(textured: bool = False) -> list[LineupMember]:
    rng = np.random.default_rng(1)
    out = []
    for i, (name, m) in enumerate(cars.prototype_family().items()):
        moved = m.with_vertices(m.vertices + rng.normal(0, 1e-3, m.vertices.shape))
        if textured and i % 2 == 0:
            moved = with_surface(moved, _paint(moved))
        out.append(LineupMember(name, moved, m, {"i": i, "weights": [1.0, 2.0]}))
    return out


def _paint(mesh: Mesh) -> Surface:
    """Two materials in interleaved runs (one textured) and UVs with seams: the member's
    file vertices are split copies, its primitives one per run."""
    n = mesh.n_faces
    uv = np.random.default_rng(2).random((n, 3, 2)).astype(np.float32)
    tex = Texture(checker_png(16, 4), "image/png", "paint")
    mats = (Material("paint", (0.8, 0.1, 0.1, 1.0), 0.6, 0.3, tex), Material("glass"))
    which = (np.arange(n) // 97) % 2
    return Surface(n, uv, mats, which, ("body", "window"), which)


def _written(planned) -> bytes:  # noqa: ANN001 - a planned GLB
    buf = io.BytesIO()
    planned.write(buf)
    return buf.getvalue()


@pytest.mark.parametrize("textured", [False, True])
@pytest.mark.parametrize("colors", [False, True])
def test_every_member_is_its_own_glb_byte_for_byte(textured, colors):
    """The worker's member file (the member renamed, its own extras) equals the part
    assembled from the line-up file -- with shared indices (members 2.. refer to the
    first one's), seam-split textured members, and displacement colours (which the
    member's own file does not carry; a textured member has no part then)."""
    members = _members(textured)
    planned = plan_lineup_glb(members, extras={"job": "j"}, displacement_colors=colors)
    lineup = _written(planned)
    for m in members:
        named = m.mesh.with_vertices(m.mesh.vertices, name=m.name)
        own = io.BytesIO()
        write_mesh_glb(own, named, extras=m.extras)
        part = member_part(planned, named, m.extras, "results/j/lineup.glb")
        if colors and len(m.mesh.faces) and textured and m.extras["i"] % 2 == 0:
            # coloured, the line-up draws a textured member as one primitive, its own
            # file one per material run: those indices are not in the line-up file
            assert part is None
            continue
        assert part is not None
        # stored and read back as the worker and the API do
        part = MemberPart.from_json(part.to_json())
        got = part.assemble(lambda at, n: lineup[at : at + n])
        assert got == own.getvalue()
        assert sum(n for _, n, _ in part.ranges) > 0.9 * (len(got) - len(part.prefix))
    assert assert_valid_glb(got)["issues"]["numErrors"] == 0


def test_a_member_whose_bytes_are_not_there_has_no_part():
    """Another mesh (not a member: other arrays), and a compressed line-up (no keyed
    views): no part, the member is written as its own file."""
    members = _members()
    planned = plan_lineup_glb(members)
    stranger = cars.car("gt").with_vertices(cars.car("gt").vertices + 1.0)
    assert member_part(planned, stranger, None, "x") is None
    from lineup.gltf_compression import available

    if available("meshopt"):
        packed = plan_lineup_glb(members, compression="meshopt")
        assert member_part(packed, members[0].mesh, None, "x") is None


def test_a_short_source_is_an_error():
    members = _members()[:1]
    planned = plan_lineup_glb(members)
    lineup = _written(planned)
    part = member_part(planned, members[0].mesh, None, "k")
    assert part is not None
    with pytest.raises(ValueError, match="expected"):
        part.assemble(lambda at, n: lineup[at : at + n // 2])
    with pytest.raises(ValueError, match="version"):
        MemberPart.from_json(b'{"version": 99}')


@pytest.mark.parametrize("kind", ["local", "memory"])
def test_read_member_glb_from_a_store(kind, tmp_path):
    """Through a store (the local one reads ranges with seek, fsspec's with a ranged
    GET): a part reads back as the member's GLB, a whole file as itself, and a part
    whose line-up GLB is gone is a KeyError (the API's 410)."""
    import uuid

    from lineup.glb_parts import PART_SUFFIX, read_member_glb
    from lineup.store import LocalStore, open_store

    store = (LocalStore(tmp_path) if kind == "local"
             else open_store(f"memory://parts-{uuid.uuid4().hex}"))
    members = _members()[:2]
    planned = plan_lineup_glb(members)
    with store.open_write("results/j/lineup.glb") as fh:
        planned.write(fh)
    m = members[1]
    part = member_part(planned, m.mesh, None, "results/j/lineup.glb")
    assert part is not None
    store.put_bytes(f"results/j/members/b{PART_SUFFIX}", part.to_json())
    own = io.BytesIO()
    write_mesh_glb(own, m.mesh)
    assert read_member_glb(store, f"results/j/members/b{PART_SUFFIX}") == own.getvalue()
    assert store.get_range("results/j/lineup.glb", 4, 4) == (2).to_bytes(4, "little")
    store.put_bytes("results/j/members/a.glb", b"whole")
    assert read_member_glb(store, "results/j/members/a.glb") == b"whole"
    store.delete("results/j/lineup.glb")
    with pytest.raises(KeyError):
        read_member_glb(store, f"results/j/members/b{PART_SUFFIX}")


def test_a_single_mesh_glb_holds_its_member_too():
    """A mix's or a fit's result GLB is one mesh with the job's extras; the member's own
    file (another name, other extras) is a part of it, byte for byte."""
    from lineup.gltf import plan_mesh_glb

    mesh = with_surface(cars.car("gt"), _paint(cars.car("gt")))
    planned = plan_mesh_glb(mesh, extras={"job_id": "j", "kind": "mix"})
    whole = _written(planned)
    named = mesh.with_vertices(mesh.vertices, name="mix")
    own = io.BytesIO()
    write_mesh_glb(own, named, extras={"route": "exact"})
    part = member_part(planned, named, {"route": "exact"}, "k")
    assert part is not None
    assert part.assemble(lambda at, n: whole[at : at + n]) == own.getvalue()
