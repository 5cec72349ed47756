"""Stylization with the shipped weights: loss decrease, content bound, caching, scale."""

from __future__ import annotations

import json
import math
import socket

import numpy as np
import pytest
import torch
import trimesh

from lineup.mesh import Mesh
from lineup.neural import metrics as qm
from lineup.neural.meshnet import (
    WEIGHTS_DIR,
    _load_cached,
    load_pretrained,
    model_card,
    weights_paths,
    weights_version,
)
from lineup.neural.preprocess import prepare
from lineup.neural.stylize import GramCache, StylizeParams, stylize, stylize_many
from lineup.store import LocalStore

FACES = 320  # small working meshes keep every test well under a second


def _blob(scale: float = 1.0, shift: float = 0.0) -> Mesh:
    s = trimesh.creation.icosphere(subdivisions=2)  # 320 faces
    v = np.array(s.vertices) * np.array([1.0, 0.7, 0.5])
    v = v + 0.1 * np.sin(3 * v[:, [1, 2, 0]])
    return Mesh(v * scale + shift, np.array(s.faces), "blob")


def _params(**kw: object) -> StylizeParams:
    base = {"target_faces": FACES, "style_faces": FACES, "iterations": 12, "device": "cpu"}
    base.update(kw)
    return StylizeParams(**base)


def test_model_loads_from_package_files_without_network(monkeypatch) -> None:
    def no_network(*a, **k):
        raise AssertionError("network access attempted")

    monkeypatch.setattr(socket, "socket", no_network)
    monkeypatch.setattr(socket, "create_connection", no_network)
    _load_cached.cache_clear()
    pt, js = weights_paths()
    assert pt.parent == WEIGHTS_DIR and WEIGHTS_DIR.parent.name == "neural"
    card = model_card()
    net = load_pretrained("cpu")
    assert not net.training
    assert all(not p.requires_grad for p in net.parameters())
    # the card describes this exact file and this network
    assert card["weights_sha256"][:16] == weights_version()
    assert card["weights_bytes"] == pt.stat().st_size
    assert net.cfg.num_classes == len(card["classes"]) >= 10
    assert json.loads(js.read_text())["n_parameters"] == sum(
        p.numel() for p in net.parameters())


def test_model_card_accuracies_derive_from_its_confusion_matrices() -> None:
    card = model_card()
    names = card["classes"]
    for conf_key, acc_key, per_key, n_key in (
        ("confusion_test", "test_accuracy", "per_class_test_accuracy", "n_test"),
        ("confusion_unseen", "unseen_accuracy", "per_class_unseen_accuracy", "n_unseen"),
    ):
        conf = np.array(card[conf_key])
        assert conf.shape == (len(names), len(names)) and conf.sum() == card[n_key]
        assert card[acc_key] == pytest.approx(np.trace(conf) / conf.sum())
        rows = conf.sum(1)
        # per-class accuracy = diagonal / row sum, listed only for classes in the split
        assert card[per_key] == pytest.approx(
            {n: conf[i, i] / rows[i] for i, n in enumerate(names) if rows[i]})


def test_train_meshnet_defaults_are_the_shipped_run() -> None:
    """``lineup train-meshnet`` with no flags reproduces the shipped weights: its
    defaults are the configuration the card records (the bits also need the card's
    torch version and thread count)."""
    from dataclasses import asdict

    from lineup.neural.dataset import DatasetConfig
    from lineup.neural.meshnet import MeshNetConfig
    from lineup.neural.train import TrainConfig

    card = model_card()
    tc = TrainConfig()
    assert {k: v for k, v in asdict(tc).items() if k != "model"} == card["train_config"]
    assert asdict(DatasetConfig()) == card["dataset_config"]
    shipped = MeshNetConfig.from_dict(card["config"])
    default = MeshNetConfig.from_dict({**tc.model.to_dict(), "num_classes": shipped.num_classes,
                                       "class_names": shipped.class_names})
    assert default == shipped


def test_loss_decreases() -> None:
    res = stylize(_blob(), "cube", _params(iterations=15))
    totals = [row["total"] for row in res.losses]
    assert len(totals) == 15
    assert res.metrics["total_loss_final"] < totals[0]
    assert res.metrics["style_loss_final"] < res.metrics["style_loss_initial"]
    assert 0 < res.metrics["style_loss_reduction"] <= 1


def test_no_style_no_regularizer_keeps_content_exactly() -> None:
    # M starts at C, so F(M) = F(C) and the content gradient is exactly zero
    res = stylize(_blob(), "cube", _params(style_weight=0.0, reg_weight=0.0))
    prep = prepare(_blob(), FACES)
    np.testing.assert_array_equal(res.mesh.faces, prep.faces)
    np.testing.assert_allclose(res.mesh.vertices, prep.norm.invert(prep.vertices),
                               rtol=0, atol=1e-6)
    assert res.metrics["max_vertex_displacement"] < 1e-6


def test_no_style_stays_within_the_adam_bound() -> None:
    """lambda_s = 0: only content + regularizer act.

    Bound: an Adam step moves each coordinate by at most
    ``lr (1 - beta1) / sqrt(1 - beta2)`` (Kingma & Ba 2015, Sec. 2.1, the case
    ``1 - beta1 > sqrt(1 - beta2)``), so after N steps every vertex moved at most
    ``sqrt(3) N lr 0.1 / sqrt(0.001)`` in the unit-sphere frame; the Chamfer distance
    of two meshes with the same faces is at most the largest vertex displacement
    (plus the sampling floor of the metric, measured here on the content itself).
    """
    n, lr = 10, 0.002
    res = stylize(_blob(), "icosahedron", _params(style_weight=0.0, iterations=n, lr=lr))
    prep = prepare(_blob(), FACES)
    diag = float(np.linalg.norm(np.ptp(prep.vertices, axis=0)))
    bound = math.sqrt(3) * n * lr * 0.1 / math.sqrt(0.001) / diag
    floor = qm.chamfer_hausdorff(prep.vertices, prep.faces, prep.vertices, prep.faces)[0]
    assert res.metrics["max_vertex_displacement"] <= bound
    assert res.metrics["chamfer"] <= bound + floor
    # with the style term switched on, the same run lowers the style loss
    styled = stylize(_blob(), "icosahedron", _params(iterations=n, lr=lr))
    assert styled.metrics["style_loss_final"] < styled.metrics["style_loss_initial"]


def test_result_is_in_user_scale() -> None:
    big = _blob(scale=250.0, shift=1000.0)
    res = stylize(big, "octahedron", _params(style_weight=0.0, reg_weight=0.0,
                                             iterations=2))
    np.testing.assert_allclose(res.mesh.bounds, big.bounds, rtol=0, atol=1e-3 * 250)


def test_progress_reports_every_iteration() -> None:
    seen: list[tuple[float, str, dict]] = []
    stylize(_blob(), "decahedron", _params(iterations=4),
            progress=lambda f, s, i: seen.append((f, s, i)))
    opt = [x for x in seen if x[1] == "optimize"]
    assert [x[2]["iteration"] for x in opt] == [0, 1, 2, 3]
    assert {"content", "style", "edge", "normal", "laplacian", "total"} <= set(opt[0][2])
    fractions = [x[0] for x in seen]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0


def test_style_gram_cache_memory_and_store(tmp_path) -> None:
    store = LocalStore(tmp_path)
    cache = GramCache(store)
    p = _params(iterations=1)
    a = stylize(_blob(), "cube", p, cache=cache)
    assert not a.metrics["style_gram_cached"] and cache.misses == 1
    b = stylize(_blob(), "cube", p, cache=cache)
    assert b.metrics["style_gram_cached"] and cache.hits == 1
    keys = list(store.list("neural/gram"))
    assert len(keys) == 1 and weights_version() in keys[0] and f"/{p.layer}/" in keys[0]
    # a new process (fresh LRU) over the same store hits too, and gives the same result
    fresh = GramCache(store)
    c = stylize(_blob(), "cube", p, cache=fresh)
    assert c.metrics["style_gram_cached"]
    np.testing.assert_array_equal(a.mesh.vertices, c.mesh.vertices)
    # another layer is another key
    other = "L3" if p.layer != "L3" else "L2"
    stylize(_blob(), "cube", _params(iterations=1, layer=other), cache=fresh)
    assert len(list(store.list("neural/gram"))) == 2


def test_mesh_style_and_many_contents_make_a_lineup() -> None:
    import lineup.gltf as gltf
    style = Mesh(trimesh.creation.box().vertices, trimesh.creation.box().faces, "box")
    members = stylize_many({"a": _blob(), "b": _blob(scale=2.0)}, style, _params(iterations=2))
    assert [m.name for m in members] == ["a", "b"]
    for m in members:
        assert m.source_mesh is not None and m.source_mesh.n_vertices == m.mesh.n_vertices
        assert m.extras["method"] == "neural" and "chamfer" in m.extras["metrics"]
    glb = gltf.lineup_to_glb(members)
    assert glb[:4] == b"glTF"


def test_unknown_style_is_a_user_error() -> None:
    from lineup.errors import LineupInputError

    with pytest.raises(LineupInputError) as err:
        stylize(_blob(), "dodecahedron", _params())
    assert err.value.code == "unknown-style"


def test_torch_threads_untouched() -> None:
    # stylize must not change the caller's global torch settings
    before = torch.get_num_threads()
    stylize(_blob(), "cube", _params(iterations=1))
    assert torch.get_num_threads() == before


@pytest.mark.parametrize(
    "override",
    [{"style_weight": float("inf")}, {"reg_weight": float("nan")}, {"device": "meta"},
     {"device": "cuda:x"}, {"seed": -1}, {"lr": float("inf")}, {"edge_weight": 1e300}],
)
def test_params_that_cannot_work_are_refused(override: dict) -> None:
    """Finite, bounded, devices from an allow-list (issue 9): refused when the params are
    parsed (the API does that before queueing), not deep inside the optimiser."""
    from pydantic import ValidationError

    with pytest.raises(ValidationError) as ei:
        StylizeParams.model_validate(override)
    assert next(iter(override)) in str(ei.value)


def test_allowed_devices() -> None:
    for device in ("auto", "cpu", "cuda", "cuda:1"):
        assert StylizeParams(device=device).device == device


def test_estimate_is_linear_in_iterations_faces_and_contents() -> None:
    from lineup.neural.stylize import (
        SECONDS_PER_CONTENT,
        SECONDS_PER_FACE_ITERATION,
        estimate_seconds,
    )

    one = estimate_seconds(StylizeParams(iterations=300, target_faces=2000))
    assert one == pytest.approx(SECONDS_PER_CONTENT + 300 * 2000 * SECONDS_PER_FACE_ITERATION)
    assert estimate_seconds(StylizeParams(iterations=600, target_faces=2000)) - one == (
        pytest.approx(300 * 2000 * SECONDS_PER_FACE_ITERATION))
    assert estimate_seconds(StylizeParams(), 5) == pytest.approx(5 * estimate_seconds(
        StylizeParams()))
    # the largest request is ~28 min per content on this CPU: 16 contents of it (the API's
    # maximum) are far past the production soft limit (3300 s), which the API refuses
    assert estimate_seconds(StylizeParams(iterations=5000, target_faces=20000), 16) > 3300


def test_step_seconds_is_the_median_of_the_iterations_wall_times(monkeypatch) -> None:
    """``metrics.step_seconds`` (what bench/service_step.py compares the CLI and a
    service job by) is the median of the iterations' own times, the report included:
    a fake clock that the progress callback moves by a known amount per iteration."""
    import types

    import lineup.neural.stylize as st

    clock = [0.0]
    monkeypatch.setattr(st, "time", types.SimpleNamespace(perf_counter=lambda: clock[0]))
    durations = iter([5.0, 1.0, 2.0, 9.0, 3.0])

    def progress(fraction: float, stage: str, info: dict | None = None) -> None:
        if stage == "optimize":
            clock[0] += next(durations)  # a slow report (Redis) counts in its step

    res = stylize(_blob(), "cube", _params(iterations=5), progress=progress)
    assert res.metrics["step_seconds"] == 3.0  # median of 5, 1, 2, 9, 3
    assert res.metrics["optimize_seconds"] == 20.0
