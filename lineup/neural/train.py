"""Train MeshNet on the generated dataset (or Manifold40) and write the weights.

Recipe of the MeshNet reference: AdamW, cosine learning-rate schedule, cross-entropy,
random face masking before pooling, dropout. Shorter (20 epochs, not 250), narrower
(the ``wide`` preset of :data:`~lineup.neural.meshnet.WIDTHS`) and less regularised (mask 0.5,
dropout 0.3 instead of 0.95 / 0.5, which under-fitted in 18 epochs) so that it runs
in minutes on a shared 2-core CPU.

Reproducibility: one ``seed`` drives the dataset, the initial weights, the batch
order and the face masks (``torch.manual_seed`` + a dedicated ``Generator``);
``torch.use_deterministic_algorithms`` is on. Bit-identical results additionally
need the same torch version and thread count (float reductions are summed in a
thread-dependent order); the model card records both.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..progress import DetailedProgress
from .dataset import DatasetConfig, MeshDataset
from .features import FaceInput
from .meshnet import MeshNet, MeshNetConfig, count_parameters


@dataclass
class TrainConfig:
    """Optimisation settings (reference values in comments)."""

    epochs: int = 20  # reference: 250
    batch_size: int = 32  # reference: 128
    lr: float = 3e-3  # reference: 6e-4 at batch 128 over 250 epochs
    weight_decay: float = 5e-4  # reference
    seed: int = 0
    # one thread: on the shared 2-core CI box two intra-op threads wait on each other
    # and a batch took ~3x longer than with one (measured 00:35 UTC, load ~7)
    threads: int = 1
    # the shipped weights' widths (issue 11c; "small" = the 167 k-parameter 11a network)
    model: MeshNetConfig = field(default_factory=lambda: MeshNetConfig.preset("wide"))


@dataclass
class TrainReport:
    """What the model card records."""

    class_names: list[str]
    test_accuracy: float
    train_accuracy: float
    per_class_accuracy: dict[str, float]
    epochs: int
    train_seconds: float
    n_parameters: int
    n_train: int
    n_test: int
    seed: int
    torch_version: str
    threads: int
    history: list[dict] = field(default_factory=list)
    confusion: list[list[int]] = field(default_factory=list)
    #: the unseen-instance split (``None`` when none was given or it is empty)
    unseen_accuracy: float | None = None
    per_class_unseen_accuracy: dict[str, float] = field(default_factory=dict)
    n_unseen: int = 0
    confusion_unseen: list[list[int]] = field(default_factory=list)


def _batch(ds: MeshDataset, idx: np.ndarray, device: torch.device) -> tuple[FaceInput,
                                                                             torch.Tensor]:
    def t(a: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(a[idx].transpose(0, 2, 1))).to(device)

    x = FaceInput(
        t(ds.centers), t(ds.corners), t(ds.normals),
        torch.from_numpy(ds.neighbors[idx]).to(device),
    )
    return x, torch.from_numpy(ds.labels[idx]).to(device)


@torch.no_grad()
def predict(model: MeshNet, ds: MeshDataset, batch_size: int = 64,
            device: torch.device | None = None) -> np.ndarray:
    """Predicted class of every sample (eval mode: all faces, no dropout)."""
    device = device or next(model.parameters()).device
    model.eval()
    out = []
    for s in range(0, len(ds), batch_size):
        x, _ = _batch(ds, np.arange(s, min(s + batch_size, len(ds))), device)
        out.append(model(x).argmax(1).cpu().numpy())
    return np.concatenate(out) if out else np.zeros(0, np.int64)


def evaluate(
    model: MeshNet, ds: MeshDataset, names: list[str]
) -> tuple[float, dict[str, float], np.ndarray]:
    """``(accuracy, accuracy per class, confusion matrix)`` of ``model`` on ``ds``.

    ``confusion[i, j]`` counts samples of class ``i`` predicted as ``j``; classes
    absent from ``ds`` (no held-out instance) are left out of the per-class
    accuracies, not reported as 0 %.
    """
    pred = predict(model, ds)
    conf = np.zeros((len(names), len(names)), dtype=int)
    np.add.at(conf, (ds.labels, pred), 1)
    per_class = {n: float(conf[i, i] / conf[i].sum()) for i, n in enumerate(names)
                 if conf[i].sum()}
    return float((pred == ds.labels).mean()), per_class, conf


def _epoch(
    model: MeshNet,
    train: MeshDataset,
    perm: np.ndarray,
    batch_size: int,
    opt: torch.optim.Optimizer,
    sched: torch.optim.lr_scheduler.LRScheduler,
    loss_fn: nn.Module,
    dev: torch.device,
    step: int,
    report: tuple[DetailedProgress | None, int, int],
) -> tuple[int, float, int]:
    """One pass over ``train`` in the order ``perm``; ``(step, summed loss, correct)``.

    ``step`` counts optimiser steps over the whole run; ``report`` is ``(progress,
    total steps, epoch)``: ``progress`` hears of every batch. A last batch of one
    sample is skipped: batch norm needs two.
    """
    progress, total, epoch = report
    running, correct = 0.0, 0
    for b in range(int(np.ceil(len(train) / batch_size))):
        idx = perm[b * batch_size : (b + 1) * batch_size]
        if len(idx) < 2:  # batch norm needs two samples
            continue
        x, y = _batch(train, idx, dev)
        logits = model(x)
        loss = loss_fn(logits, y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        step += 1
        running += loss.item() * len(idx)
        correct += int((logits.argmax(1) == y).sum())
        if progress is not None:
            progress(step / total, "train", {"epoch": epoch + 1, "loss": loss.item()})
    return step, running, correct


def train_meshnet(
    train: MeshDataset,
    test: MeshDataset,
    cfg: TrainConfig | None = None,
    *,
    progress: DetailedProgress | None = None,
    device: str = "cpu",
    unseen: MeshDataset | None = None,
) -> tuple[MeshNet, TrainReport]:
    """Train a classifier and evaluate it on ``test`` (and, at the end, on ``unseen``:
    the held-out instances of :func:`~lineup.neural.dataset.build_splits`).

    ``progress(fraction, stage, info)`` is called after every batch with the epoch,
    the running loss and (after each epoch) the test accuracy.
    """
    cfg = cfg or TrainConfig()
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    torch.use_deterministic_algorithms(True)
    dev = torch.device(device)
    mcfg = MeshNetConfig.from_dict(
        {**cfg.model.to_dict(), "num_classes": len(train.class_names),
         "class_names": list(train.class_names)}
    )
    model = MeshNet(mcfg).to(dev)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = int(np.ceil(len(train) / cfg.batch_size))
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.epochs * steps_per_epoch)
    loss_fn = nn.CrossEntropyLoss()
    order_rng = np.random.default_rng(cfg.seed)
    history: list[dict] = []
    t0 = time.perf_counter()
    total = cfg.epochs * steps_per_epoch
    step = 0
    for epoch in range(cfg.epochs):
        model.train()
        perm = order_rng.permutation(len(train))
        step, running, correct = _epoch(model, train, perm, cfg.batch_size, opt, sched,
                                        loss_fn, dev, step, (progress, total, epoch))
        test_acc = float((predict(model, test) == test.labels).mean()) if len(test) else 0.0
        history.append({"epoch": epoch + 1, "loss": running / len(train),
                        "train_acc_masked": correct / len(train), "test_acc": test_acc,
                        "seconds": time.perf_counter() - t0})
        if progress is not None:
            progress(step / total, "epoch", history[-1])
    train_seconds = time.perf_counter() - t0
    names = list(train.class_names)
    test_acc, per_class, conf = evaluate(model, test, names)
    unseen_acc, unseen_per_class, unseen_conf = None, {}, np.zeros((0, 0), int)
    if unseen is not None and len(unseen):
        unseen_acc, unseen_per_class, unseen_conf = evaluate(model, unseen, names)
    train_acc = float((predict(model, train) == train.labels).mean())
    report = TrainReport(
        class_names=names,
        test_accuracy=test_acc,
        train_accuracy=train_acc,
        per_class_accuracy=per_class,
        epochs=cfg.epochs,
        train_seconds=train_seconds,
        n_parameters=count_parameters(model),
        n_train=len(train),
        n_test=len(test),
        seed=cfg.seed,
        torch_version=torch.__version__,
        threads=cfg.threads,
        history=history,
        confusion=conf.tolist(),
        unseen_accuracy=unseen_acc,
        per_class_unseen_accuracy=unseen_per_class,
        n_unseen=len(unseen) if unseen is not None else 0,
        confusion_unseen=unseen_conf.tolist(),
    )
    model.eval()
    return model, report


def save_weights(
    model: MeshNet,
    report: TrainReport,
    out_dir: Path,
    *,
    train_cfg: TrainConfig,
    dataset_cfg: DatasetConfig | None,
    dataset_notes: list[str] | None = None,
) -> tuple[Path, Path]:
    """Write ``meshnet.pt`` (state dict, float32) and ``meshnet.json`` (model card)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    pt = out_dir / "meshnet.pt"
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    torch.save(state, pt)
    digest = hashlib.sha256(pt.read_bytes()).hexdigest()
    card = {
        "model": "MeshNet (Feng et al. 2019), Lineup re-implementation",
        "config": model.cfg.to_dict(),
        "classes": report.class_names,
        "test_accuracy": report.test_accuracy,
        "train_accuracy": report.train_accuracy,
        "per_class_test_accuracy": report.per_class_accuracy,
        "confusion_test": report.confusion,
        "unseen_accuracy": report.unseen_accuracy,
        "per_class_unseen_accuracy": report.per_class_unseen_accuracy,
        "confusion_unseen": report.confusion_unseen,
        "n_train": report.n_train,
        "n_test": report.n_test,
        "n_unseen": report.n_unseen,
        "epochs": report.epochs,
        "train_seconds": round(report.train_seconds, 1),
        "n_parameters": report.n_parameters,
        "weights_bytes": pt.stat().st_size,
        "weights_sha256": digest,
        "seed": report.seed,
        "torch_version": report.torch_version,
        "threads": report.threads,
        "train_config": {k: v for k, v in asdict(train_cfg).items() if k != "model"},
        "dataset_config": asdict(dataset_cfg) if dataset_cfg else None,
        "dataset_notes": dataset_notes or [],
        "history": report.history,
    }
    js = out_dir / "meshnet.json"
    js.write_text(json.dumps(card, indent=1))
    return pt, js
