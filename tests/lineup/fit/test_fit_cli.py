"""``lineup fit`` and ``--fit auto|never`` of ``lineup mix`` through the real CLI entry."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from lineup import cars
from lineup.cli import main
from lineup.fit import synthetic
from lineup.mesh import Mesh
from lineup.meshio import load_mesh, save_mesh


@pytest.fixture(scope="module")
def rally_mm(tmp_path_factory: pytest.TempPathFactory) -> Path:
    c = synthetic.remesh(cars.car("rally"), "subdivide,decimate:0.3,shuffle,zup_mm")
    return save_mesh(c.mesh, tmp_path_factory.mktemp("fit") / "rally-mm.obj")


@pytest.mark.slow
def test_fit_writes_the_template_connectivity_and_the_report(
    rally_mm: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, rep = tmp_path / "fitted.obj", tmp_path / "report.json"
    rc = main(["fit", str(rally_mm), "-o", str(out), "--template", "sedan",
               "--prototype-set", "builtin", "--report", str(rep), "-q"])
    assert rc == 0
    fitted = load_mesh(out)
    assert fitted.topology_id == cars.CAR_TOPOLOGY_ID
    printed = json.loads(capsys.readouterr().out)
    saved = json.loads(rep.read_text())
    assert printed["unit"] == saved["unit"] == "mm"
    assert saved["up_axis"] == "z" and saved["passed"] is True
    # the car keeps its own length (the rally car is the compact's 3.95 m body)
    assert np.ptp(fitted.vertices[:, 2]) == pytest.approx(np.ptp(cars.car("rally").vertices[:, 2]),
                                                          rel=0.01)


@pytest.mark.slow
def test_fit_refuses_a_ball(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    s = trimesh.creation.icosphere(3, radius=2.0)
    ball = save_mesh(Mesh(s.vertices, s.faces, "ball"), tmp_path / "ball.obj")
    rc = main(["fit", str(ball), "-o", str(tmp_path / "x.obj"), "-q"])
    assert rc == 2
    assert "[fit-quality-too-low]" in capsys.readouterr().err
    assert not (tmp_path / "x.obj").exists()


@pytest.mark.slow
def test_mix_fits_a_foreign_style_unless_told_never(
    rally_mm: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    base = ["mix", "sedan", str(rally_mm), "--content-band", "0:30", "--style-band", "30:",
            "--no-cache", "-q"]
    assert main([*base, "-o", str(tmp_path / "never.obj"), "--fit", "never"]) == 2
    assert "[topology-mismatch]" in capsys.readouterr().err
    assert main([*base, "-o", str(tmp_path / "auto.obj")]) == 0
    mixed = load_mesh(tmp_path / "auto.obj")
    assert mixed.topology_id == cars.CAR_TOPOLOGY_ID


def test_fit_without_a_template_takes_the_sets_first_member(
    rally_mm: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The README's `lineup fit my-car.stl -o my-car.obj`: the template is the prototype
    set's first member (compact for builtin), the rule of POST /v1/meshes/{id}/fit
    (``body.template or`` the set's first member) and the studio's "compact (default)"."""
    import lineup.fit.cli as fit_cli

    seen: dict[str, object] = {}

    class StopError(Exception):
        pass

    def fake_run_fit(style, template, prototypes, params, quiet, bar):  # noqa: ANN001, ANN202
        seen.update(template=template.name, prototypes=[p.name for p in prototypes])
        raise StopError

    monkeypatch.setattr(fit_cli, "run_fit", fake_run_fit)
    with pytest.raises(StopError):
        main(["fit", str(rally_mm), "-o", str(tmp_path / "out.obj"), "-q"])
    assert seen["template"] == cars.PROTOTYPE_NAMES[0] == "compact"
    assert seen["prototypes"] == list(cars.PROTOTYPE_NAMES)
