"""CAD bounds (issue 20, item 7): the amplification floor on the tolerance, the parse
child's CPU-time limit and the bound on concurrent tessellations.

Known answers: a sphere of radius 50 meshed at relative tolerance t makes about
2.9 / t triangles (doubly curved: ~1 / d, measured 29 084 at 1e-4); its ~2.1 KB STEP
file has a triangle budget of max(50 000, 20 x bytes) = 50 000, so 1e-4 passes and
1e-5 (~290k triangles, 145k vertices in issue 20) is refused from the probe.
"""

from __future__ import annotations

import threading

import pytest

from lineup.cad import (
    MIN_TRIANGLE_BUDGET,
    TRIANGLES_PER_FILE_BYTE,
    CadParams,
    tessellate,
    triangle_budget,
)
from lineup.errors import CadBusyError, MeshError
from lineup.meshio import MeshLimits, isolation

pytest.importorskip("OCP")
from tests import cad_shapes  # noqa: E402 - needs OCP


@pytest.fixture(scope="module")
def sphere_step() -> bytes:
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeSphere

    return cad_shapes.step_bytes(BRepPrimAPI_MakeSphere(50.0).Shape())


def test_the_budget_grows_with_the_file() -> None:
    assert triangle_budget(2133) == MIN_TRIANGLE_BUDGET == 50_000
    assert triangle_budget(10**6) == TRIANGLES_PER_FILE_BYTE * 10**6


@pytest.mark.slow
def test_a_tiny_sphere_cannot_ask_for_a_fine_tessellation(sphere_step: bytes) -> None:
    assert len(sphere_step) < 4096
    v, f, rep = tessellate(sphere_step, "step", CadParams(relative_tolerance=1e-4))
    assert len(f) <= triangle_budget(len(sphere_step))
    with pytest.raises(MeshError) as ei:
        tessellate(sphere_step, "step", CadParams(relative_tolerance=1e-5))
    err = ei.value
    assert err.code == "cad-tolerance-too-fine"
    assert err.extra["triangle_budget"] == 50_000
    # the suggested floor: 1e-5 x (estimate / budget), the estimate ~2.9e5 triangles
    assert 4e-5 < err.extra["relative_limit"] < 8e-5
    # ... and it is enough: the floor's tessellation fits the budget
    _, f2, _ = tessellate(sphere_step, "step",
                          CadParams(relative_tolerance=err.extra["relative_limit"] * 1.01))
    assert len(f2) <= 50_000


def test_cad_parse_past_its_cpu_time_is_refused(sphere_step: bytes) -> None:
    """RLIMIT_CPU in the child: meshing at 6e-5 takes seconds of CPU; with a limit of
    0.01 s (1 s after rounding) the child gets SIGXCPU and the caller a 422."""
    limits = MeshLimits(isolate_cad=True, cad_cpu_seconds=0.01)
    with pytest.raises(MeshError) as ei:
        isolation.parse_isolated(sphere_step, "step", limits,
                                 CadParams(relative_tolerance=6e-5))
    assert ei.value.code == "mesh-too-complex" and "CPU time" in ei.value.detail


def test_cad_parses_wait_for_a_slot_then_say_busy(sphere_step: bytes, monkeypatch) -> None:
    monkeypatch.setattr(isolation, "CAD_SLOT_WAIT", 0.2)
    limits = MeshLimits(isolate_cad=True, cad_concurrency=1)
    entered, release = threading.Event(), threading.Event()

    def hold() -> None:
        with isolation._cad_slot(1):
            entered.set()
            release.wait(30)

    t = threading.Thread(target=hold)
    t.start()
    try:
        assert entered.wait(10)
        with pytest.raises(CadBusyError) as ei:
            isolation.parse_isolated(sphere_step, "step", limits, CadParams())
        assert ei.value.status == 503 and ei.value.extra["retry_after_seconds"] == 5
    finally:
        release.set()
        t.join()
    v, f, _ = isolation.parse_isolated(sphere_step, "step", limits, CadParams())
    assert len(f) > 0  # the slot is free again
