"""Dataset builder, Manifold40 reader, training loop and the CLI, at toy sizes."""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np
import pytest
import trimesh

from lineup.meshio import Mesh, save_mesh
from lineup.neural import cli
from lineup.neural.dataset import (
    DatasetConfig,
    MeshDataset,
    build_dataset,
    build_splits,
    load_manifold40,
    make_sample,
)
from lineup.neural.features import face_neighbors
from lineup.neural.meshnet import load_pretrained, model_card
from lineup.neural.train import TrainConfig, save_weights, train_meshnet

TOY = DatasetConfig(train_per_class=3, test_per_class=2, classes=["box", "torus", "cone"],
                    include_cars=False)


def test_sample_has_fixed_face_count_and_valid_features() -> None:
    s = trimesh.creation.icosphere(subdivisions=4)  # 5120 faces
    rng = np.random.default_rng(0)
    feat = make_sample(np.array(s.vertices), np.array(s.faces), rng, DatasetConfig())
    assert feat["centers"].shape == (500, 3) and feat["neighbors"].shape == (500, 3)
    assert np.isfinite(feat["normals"]).all()
    np.testing.assert_allclose(np.linalg.norm(feat["normals"], axis=1), 1.0, atol=1e-5)
    # corners are relative to the centre: they sum to zero per face
    np.testing.assert_allclose(feat["corners"].reshape(-1, 3, 3).sum(1), 0, atol=1e-5)
    assert np.linalg.norm(feat["centers"], axis=1).max() <= 1.0 + 0.05  # unit sphere+noise
    assert feat["neighbors"].min() >= 0 and feat["neighbors"].max() < 500


@pytest.fixture(scope="module")
def toy() -> tuple:
    return build_dataset(TOY)


def test_build_is_reproducible_and_splits_are_disjoint(toy) -> None:
    a_tr, a_te, _ = toy
    b_tr, _, _ = build_dataset(TOY)
    assert a_tr.class_names == ["box", "cone", "torus"]
    np.testing.assert_array_equal(a_tr.centers, b_tr.centers)
    np.testing.assert_array_equal(a_tr.labels, [0, 0, 0, 1, 1, 1, 2, 2, 2])
    assert len(a_te) == 6
    # train and test come from different random streams: no sample repeats
    for c in a_te.centers:
        assert not any(np.array_equal(c, t) for t in a_tr.centers)


def test_manifold40_layout_reader(tmp_path) -> None:
    shapes = {"cup": trimesh.creation.cylinder(radius=0.5, height=1.0),
              "ball": trimesh.creation.icosphere()}
    for cls, m in shapes.items():
        for split in ("train", "test"):
            d = tmp_path / cls / split
            d.mkdir(parents=True)
            save_mesh(Mesh(np.array(m.vertices), np.array(m.faces), cls), d / f"{cls}_1.obj")
    train, test = load_manifold40(tmp_path)
    assert train.class_names == ["ball", "cup"]
    assert train.centers.shape == (2, 500, 3) and len(test) == 2
    assert train.labels.tolist() == [0, 1]


def test_training_writes_a_loadable_model_card(tmp_path, toy) -> None:
    train, test, notes = toy
    cfg = TrainConfig(epochs=2, batch_size=4, threads=1)
    # the unseen split of two of the three classes (the cone is left out of it)
    cone = train.class_names.index("cone")
    _, _, unseen, _ = build_splits(dataclasses.replace(TOY, unseen_per_class=2))
    keep = unseen.labels != cone
    unseen = MeshDataset(unseen.centers[keep], unseen.corners[keep], unseen.normals[keep],
                         unseen.neighbors[keep], unseen.labels[keep], unseen.class_names)
    model, report = train_meshnet(train, test, cfg, unseen=unseen)
    assert len(report.history) == 2 and 0.0 <= report.test_accuracy <= 1.0
    assert sum(map(sum, report.confusion)) == len(test)
    # unseen accuracy: the confusion matrix's trace over its total; a class absent from
    # the split has no per-class entry (not a 0 %)
    cu = np.array(report.confusion_unseen)
    assert cu.sum() == report.n_unseen == 4
    assert report.unseen_accuracy == pytest.approx(np.trace(cu) / 4)
    assert sorted(report.per_class_unseen_accuracy) == ["box", "torus"]
    pt, js = save_weights(model, report, tmp_path, train_cfg=cfg, dataset_cfg=TOY,
                          dataset_notes=notes)
    card = model_card(tmp_path)
    assert card["classes"] == ["box", "cone", "torus"] and card["seed"] == 0
    assert card["n_unseen"] == 4 and card["unseen_accuracy"] == report.unseen_accuracy
    assert card["dataset_config"]["rotation"] == TOY.rotation
    net = load_pretrained("cpu", weights_dir=tmp_path)
    # the reloaded network predicts exactly what the trained one does
    from lineup.neural.train import predict

    np.testing.assert_array_equal(predict(net, test), predict(model, test))
    # same seed -> same weights (determinism of the whole loop)
    model2, _ = train_meshnet(train, test, cfg)
    for (k, a), b in zip(model.state_dict().items(), model2.state_dict().values(),
                         strict=True):
        assert np.array_equal(a.numpy(), b.numpy()), k


def test_cli_stylize_writes_mesh_and_loss_curve(tmp_path, capsys) -> None:
    s = trimesh.creation.icosphere(subdivisions=2)
    src = tmp_path / "ball.obj"
    save_mesh(Mesh(np.array(s.vertices) * [2, 1, 1], np.array(s.faces), "ball"), src)
    out = tmp_path / "ball_cube.obj"
    rc = cli.main(["stylize", str(src), "-o", str(out), "--style", "cube",
                   "--iterations", "3", "--layer", "L2", "--style-weight", "0.02",
                   "--target-faces", "320", "--device", "cpu"])
    assert rc == 0 and out.is_file()
    curve = json.loads((tmp_path / "ball_cube.losses.json").read_text())
    assert [r["iteration"] for r in curve["losses"]] == [0, 1, 2]
    assert curve["params"]["layer"] == "L2" and curve["params"]["style_weight"] == 0.02
    assert (tmp_path / "ball_cube.losses.png").read_bytes()[:4] == b"\x89PNG"
    assert "chamfer" in capsys.readouterr().out


def test_cli_stylizes_a_builtin_car_on_its_own_vertices(tmp_path) -> None:
    from lineup import cars
    from lineup.meshio import load_mesh

    sedan = cars.car("sedan")
    for method, extra in (("cubic", ["--iterations", "2"]),
                          ("neural", ["--iterations", "2", "--target-faces", "400",
                                      "--device", "cpu", "--preset", "paper"])):
        out = tmp_path / f"sedan-{method}.ply"
        rc = cli.main(["stylize", "sedan", "-o", str(out), "--method", method, "--no-plot",
                       *extra])
        assert rc == 0
        got = load_mesh(out)
        assert got.n_vertices == sedan.n_vertices == cars.N_VERTICES
        np.testing.assert_array_equal(got.faces, sedan.faces)
        curve = json.loads((tmp_path / f"sedan-{method}.losses.json").read_text())
        assert curve["method"] == method and curve["metrics"]["output_faces"] == sedan.n_faces
        assert len(curve["losses"]) == 2
    assert curve["params"]["preset"] == "paper" and curve["params"]["style_weight"] == 0.01


def test_cli_unknown_content_name_is_a_clean_error(tmp_path, capsys) -> None:
    rc = cli.main(["stylize", "hovercraft", "-o", str(tmp_path / "o.obj")])
    assert rc == 2 and "built-in car" in capsys.readouterr().err


def test_cli_bad_style_path_is_a_clean_error(tmp_path, capsys) -> None:
    s = trimesh.creation.icosphere(subdivisions=1)
    src = tmp_path / "b.obj"
    save_mesh(Mesh(np.array(s.vertices), np.array(s.faces), "b"), src)
    rc = cli.main(["stylize", str(src), "-o", str(tmp_path / "o.obj"), "--style",
                   str(tmp_path / "missing.obj")])
    assert rc == 2 and "not-found" in capsys.readouterr().err


def test_add_parser_plugs_into_a_main_cli() -> None:
    parser = argparse.ArgumentParser(prog="lineup")
    cli.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["stylize", "x.obj", "-o", "y.glb", "--style", "icosahedron",
                              "--iterations", "5", "--layer", "L4", "--style-weight", "0.1"])
    assert (args.style, args.iterations, args.layer, args.style_weight) == (
        "icosahedron", 5, "L4", 0.1)
    assert callable(args.func)
    t = parser.parse_args(["train-meshnet", "--epochs", "3"])
    assert t.epochs == 3 and t.func is cli._cmd_train
    from lineup.neural.meshnet import LAYERS

    assert cli.LAYERS == LAYERS


def test_neighbours_of_decimated_dataset_mesh_are_symmetric() -> None:
    # on a closed manifold mesh, "g is across an edge of f" is symmetric
    s = trimesh.creation.torus(1.0, 0.3)
    nb = face_neighbors(np.array(s.faces))
    for f in range(0, len(nb), 37):
        for g in nb[f]:
            assert f in nb[g]


def test_octahedral_rotations_are_the_24_cube_rotations() -> None:
    from lineup.neural.dataset import octahedral_rotation

    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(500):
        R = octahedral_rotation(rng)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=0)
        assert np.linalg.det(R) == pytest.approx(1.0)
        # a signed permutation: each row and column has one +-1
        assert sorted(np.abs(R).sum(0)) == [1, 1, 1] and set(np.abs(R).ravel()) == {0.0, 1.0}
        seen.add(tuple(R.ravel()))
    # |O| = 24 (the rotation group of the cube); 500 draws miss one with p < 1e-8
    assert len(seen) == 24


def _fingerprint(v: np.ndarray) -> float:
    return round(float(np.abs(np.asarray(v, float)).sum()), 6)


def test_unseen_split_only_holds_heldout_instances(tmp_path, monkeypatch) -> None:
    from lineup.neural import dataset as ds

    # a fake shared-data folder: the quadruped files as distinct small meshes
    for k, rel in enumerate(p for paths in ds.FILE_CLASSES["quadruped"].values()
                            for p in paths):
        m = trimesh.creation.icosphere(subdivisions=2)
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        save_mesh(Mesh(np.array(m.vertices) * [1 + 0.1 * k, 1, 1], np.array(m.faces), "q"),
                  path)
    cfg = DatasetConfig(train_per_class=4, test_per_class=3, unseen_per_class=4,
                        classes=["quadruped", "box"], include_cars=False)
    sources, _ = ds.available_sources(cfg, tmp_path)
    q = sources["quadruped"]
    assert sorted({n for n, _ in q.train}) == ["camel", "cow"]
    assert sorted({n for n, _ in q.heldout}) == ["elephant", "spot"]
    held = {_fingerprint(v) for _, (v, _) in q.heldout}
    trained = {_fingerprint(v) for _, (v, _) in q.train}
    assert not held & trained

    used: list[float] = []
    real = ds.make_sample

    def spy(v, f, rng, c):
        used.append(_fingerprint(v))
        return real(v, f, rng, c)

    monkeypatch.setattr(ds, "make_sample", spy)
    tr, te, un, _ = ds.build_splits(cfg, data_dir=tmp_path)
    assert tr.class_names == ["box", "quadruped"]
    assert un.labels.tolist() == [0] * 4 + [1] * 4
    box_tr, q_tr, box_te, q_te, box_un, q_un = (
        used[0:4], used[4:8], used[8:11], used[11:14], used[14:18], used[18:22])
    assert set(q_tr) <= trained and set(q_te) <= trained and set(q_un) <= held
    # generated classes: the test split re-deforms the training instances; the unseen
    # split draws new ones
    assert box_te == box_tr[:3] and not set(box_un) & set(box_tr)
