"""MeshNet (Feng, You, Zhao, Gao & Ji, AAAI 2019), written for Lineup.

The architecture follows the paper and the layer layout of the MIT-licensed reference
implementation (iMoonLab/MeshNet); the code is ours. Every layer is a per-face
``1x1`` convolution over the face axis, so the network accepts any face count and is
equivariant to face order up to the max-pooling, which makes the pooled output
invariant:

``spatial descriptor``  MLP(centre) -> ``L1`` (``spatial`` channels)
``structural descriptor``
    face rotate convolution: mean over the three cyclic corner pairs of
    MLP(corner_i, corner_{i+1}), then a fusion MLP -> ``frc_out`` channels (invariant
    to the cyclic order of the corners);
    face kernel correlation: for ``K`` learnt kernels of 4 unit vectors ``w_kj``
    (spherical angles ``alpha, beta``) and the 4 normals ``p_i`` of the face and its
    three neighbours, ``sum_ij exp(-|p_i - w_kj|^2 / (2 sigma^2)) / 16``;
    MLP([frc, fkc, normal]) -> ``L2`` (``structural`` channels)
``mesh convolution 1``  combination: MLP([spatial, structural]) -> spatial';
    aggregation: max_j MLP([s_f, s_{n_j(f)}]) over the three neighbours, then an MLP
    -> structural'.  ``L3`` = [spatial', structural'].
``mesh convolution 2``  the same on L3 -> ``L4``.
``fusion``  MLP([L4]) ; ``concat`` MLP([spatial1, spatial2, fusion]);
    max-pool over faces; a 3-layer classifier with dropout.

Widths: :meth:`MeshNetConfig.reference` gives the reference sizes (64 / 131 / 256 /
512 / 1024 channels, about 4.3 M parameters); the shipped weights use the narrower
``wide`` preset (:data:`WIDTHS`, 657 k parameters; the :class:`MeshNetConfig`
defaults are the 167 k ``small`` network of issue 11a) because training has to fit
in under an hour on a shared 2-core CPU -- see ``docs/neural.md``.

During training the reference keeps a random 5 % of the faces (``mask_ratio`` 0.95)
*after* the concat MLP; since fusion and concat are per-face, we drop the faces
*before* them, which gives the same output for far less work (only the batch-norm
statistics of those two layers see the subset instead of all faces). The shipped
model keeps 50 % (``mask_ratio`` 0.5) and uses dropout 0.3: with the reference's
0.95 / 0.5 our short schedule under-fitted.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import torch
from torch import nn

from .features import FaceInput

Layer = Literal["L1", "L2", "L3", "L4"]
LAYERS: tuple[str, ...] = ("L1", "L2", "L3", "L4")


@dataclass
class MeshNetConfig:
    """Channel widths and training switches of :class:`MeshNet`."""

    num_classes: int = 10
    spatial: int = 32
    frc_hidden: int = 16
    frc_out: int = 32
    num_kernel: int = 32
    sigma: float = 0.2
    structural: int = 67
    conv1: tuple[int, int] = (64, 64)
    conv2: tuple[int, int] = (128, 128)
    fusion: int = 128
    concat: int = 128
    classifier: tuple[int, int] = (128, 64)
    # the reference trains 250 epochs with dropout 0.5 and 95 % face masking; in our
    # 20-epoch budget that under-fitted (47.5 % vs 72 % test accuracy, docs/neural.md)
    dropout: float = 0.3
    mask_ratio: float = 0.5
    class_names: list[str] = field(default_factory=list)

    @classmethod
    def reference(cls, num_classes: int = 40) -> MeshNetConfig:
        """The widths of the reference implementation (Manifold40 model)."""
        return cls(
            num_classes=num_classes,
            spatial=64,
            frc_hidden=32,
            frc_out=64,
            num_kernel=64,
            structural=131,
            conv1=(256, 256),
            conv2=(512, 512),
            fusion=1024,
            concat=1024,
            classifier=(512, 256),
            dropout=0.5,
            mask_ratio=0.95,
        )

    @classmethod
    def preset(cls, name: str, num_classes: int = 10) -> MeshNetConfig:
        """Named widths (:data:`WIDTHS`): ``small`` (167 k parameters, the issue-11
        weights), ``wide`` (657 k, about half the reference's per-face widths)."""
        if name == "reference":
            return cls.reference(num_classes)
        if name not in WIDTHS:
            raise ValueError(f"unknown widths {name!r}; choose from {sorted(WIDTHS)}")
        return cls(num_classes=num_classes, **WIDTHS[name])

    def to_dict(self) -> dict:
        d = asdict(self)
        d["conv1"], d["conv2"], d["classifier"] = (
            list(self.conv1),
            list(self.conv2),
            list(self.classifier),
        )
        return d

    @classmethod
    def from_dict(cls, d: dict) -> MeshNetConfig:
        d = dict(d)
        for k in ("conv1", "conv2", "classifier"):
            if k in d:
                d[k] = tuple(d[k])
        return cls(**d)

    def layer_channels(self) -> dict[str, int]:
        """Channel count of each exposed feature layer."""
        return {
            "L1": self.spatial,
            "L2": self.structural,
            "L3": self.conv1[0] + self.conv1[1],
            "L4": self.conv2[0] + self.conv2[1],
        }


#: named channel widths for :meth:`MeshNetConfig.preset` (``reference`` is the paper's)
WIDTHS: dict[str, dict] = {
    "small": {},  # the dataclass defaults
    "wide": {"spatial": 64, "frc_hidden": 32, "frc_out": 64, "num_kernel": 64,
             "structural": 131, "conv1": (128, 128), "conv2": (256, 256), "fusion": 256,
             "concat": 256, "classifier": (256, 128)},
}


class Pointwise1d(nn.Conv1d):
    """A 1x1 ``Conv1d`` evaluated as a matrix product.

    Same parameters (and state-dict layout) as ``nn.Conv1d(cin, cout, 1)``; on the CPU
    the oneDNN convolution path is ~3.5x slower than ``W @ x`` for these narrow layers
    (measured forward + backward on 2000 faces).
    """

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__(cin, cout, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.matmul(self.weight[:, :, 0], x) + self.bias[:, None]


class Pointwise2d(nn.Conv2d):
    """A 1x1 ``Conv2d`` as an einsum over the channel axis (see :class:`Pointwise1d`)."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__(cin, cout, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        w = self.weight[:, :, 0, 0]
        return torch.einsum("oc,bcmk->bomk", w, x) + self.bias[:, None, None]


def _mlp1d(*channels: int) -> nn.Sequential:
    """``Conv1d(1x1) -> BatchNorm -> ReLU`` for each consecutive channel pair."""
    layers: list[nn.Module] = []
    for cin, cout in zip(channels[:-1], channels[1:], strict=True):
        layers += [Pointwise1d(cin, cout), nn.BatchNorm1d(cout), nn.ReLU()]
    return nn.Sequential(*layers)


def gather_neighbors(fea: torch.Tensor, neighbors: torch.Tensor) -> torch.Tensor:
    """``(B, C, m)`` features of the three neighbours -> ``(B, C, m, 3)``."""
    B, C, m = fea.shape
    idx = neighbors.reshape(B, 1, m * 3).expand(B, C, m * 3)
    return torch.gather(fea, 2, idx).reshape(B, C, m, 3)


class FaceRotateConvolution(nn.Module):
    """Mean of an MLP over the three cyclic corner pairs, then a fusion MLP."""

    def __init__(self, hidden: int, out: int) -> None:
        super().__init__()
        self.rotate_mlp = _mlp1d(6, hidden, hidden)
        self.fusion_mlp = _mlp1d(hidden, out, out)

    def forward(self, corners: torch.Tensor) -> torch.Tensor:
        pairs = (
            corners[:, 0:6],
            corners[:, 3:9],
            torch.cat([corners[:, 6:9], corners[:, 0:3]], 1),
        )
        fea = sum(self.rotate_mlp(p) for p in pairs) / 3.0
        return self.fusion_mlp(fea)


class FaceKernelCorrelation(nn.Module):
    """Gaussian correlation of the 4 local normals with ``K`` learnt 4-vector kernels."""

    def __init__(self, num_kernel: int, sigma: float) -> None:
        super().__init__()
        self.num_kernel = num_kernel
        self.sigma = sigma
        # kernel points on the unit sphere by their spherical angles, as in the paper
        self.weight_alpha = nn.Parameter(torch.rand(num_kernel, 4) * math.pi)
        self.weight_beta = nn.Parameter(torch.rand(num_kernel, 4) * 2 * math.pi)
        self.bn = nn.BatchNorm1d(num_kernel)
        self.relu = nn.ReLU()

    def kernel_points(self) -> torch.Tensor:
        """``(K, 4, 3)`` unit vectors."""
        sa = torch.sin(self.weight_alpha)
        return torch.stack(
            [
                sa * torch.cos(self.weight_beta),
                sa * torch.sin(self.weight_beta),
                torch.cos(self.weight_alpha),
            ],
            dim=-1,
        )

    def forward(self, normals: torch.Tensor, neighbors: torch.Tensor) -> torch.Tensor:
        nb = gather_neighbors(normals, neighbors)  # (B, 3, m, 3)
        pts = torch.cat([normals.unsqueeze(3), nb], 3).permute(0, 2, 3, 1)  # (B, m, 4, 3)
        B, m = pts.shape[:2]
        K = self.num_kernel
        inv_s2 = 1.0 / self.sigma**2
        # exp(-|p - w|^2 / 2s^2) with |p - w|^2 = |p|^2 + 1 - 2 p.w (|w| = 1)
        #   = exp([p, -(|p|^2 + 1)/2] . [w/s^2, 1/s^2]):
        # one matrix product of 4-vectors gives every exponent of the (B*m*4, 4*K)
        # block, and _exp_sum takes the exponentials and the sum over the 4 x 4 point
        # pairs in one pass with a one-pass backward. Spelt as neg/div/sub/mul/exp/sum
        # over that 16K-value-per-face block, these were ~60 % of a stylization step
        # on the CPU; now ~30 % (same values to 1e-15 in float64, tests).
        flat = pts.reshape(B * m * 4, 3)
        half_sq = (flat * flat).sum(-1, keepdim=True).add(1.0).mul(-0.5)
        lhs = torch.cat([flat, half_sq], 1)  # (B*m*4, 4)
        # rows ordered (kernel point j, kernel k), so the pair sum is over the middle
        # axis of (B*m, 16, K)
        w = self.kernel_points().transpose(0, 1).reshape(4 * K, 3)
        rhs = torch.cat([w, torch.ones_like(w[:, :1])], 1) * inv_s2  # (4*K, 4)
        logits = (lhs @ rhs.t()).reshape(B * m, 16, K)
        fea = _exp_sum(logits).reshape(B, m, K) / 16.0
        return self.relu(self.bn(fea.transpose(1, 2)))


class _ExpSum(torch.autograd.Function):
    """``exp(x).sum(1)`` for ``x`` of shape ``(N, P, K)``, keeping ``exp(x)`` for backward.

    Autograd's own chain (exp, then sum) materialises the expanded gradient of the sum
    (a full ``(N, P, K)`` copy) before multiplying it by ``exp(x)``; here the backward
    is one broadcast product ``g[:, None, :] * exp(x)``.
    """

    @staticmethod
    def forward(ctx: object, x: torch.Tensor) -> torch.Tensor:
        e = torch.exp(x)
        ctx.save_for_backward(e)  # type: ignore[attr-defined]
        return e.sum(1)

    @staticmethod
    def backward(ctx: object, grad: torch.Tensor) -> torch.Tensor:
        (e,) = ctx.saved_tensors  # type: ignore[attr-defined]
        return e * grad.unsqueeze(1)


def _exp_sum(x: torch.Tensor) -> torch.Tensor:
    return _ExpSum.apply(x)  # type: ignore[no-any-return]


class SpatialDescriptor(nn.Module):
    """MLP of the face centre."""

    def __init__(self, out: int) -> None:
        super().__init__()
        self.spatial_mlp = _mlp1d(3, out, out)

    def forward(self, centers: torch.Tensor) -> torch.Tensor:
        return self.spatial_mlp(centers)


class StructuralDescriptor(nn.Module):
    """Face rotate convolution + face kernel correlation + normal, fused by an MLP."""

    def __init__(self, cfg: MeshNetConfig) -> None:
        super().__init__()
        self.frc = FaceRotateConvolution(cfg.frc_hidden, cfg.frc_out)
        self.fkc = FaceKernelCorrelation(cfg.num_kernel, cfg.sigma)
        self.structural_mlp = _mlp1d(
            cfg.frc_out + cfg.num_kernel + 3, cfg.structural, cfg.structural
        )

    def forward(
        self, corners: torch.Tensor, normals: torch.Tensor, neighbors: torch.Tensor
    ) -> torch.Tensor:
        a = self.frc(corners)
        b = self.fkc(normals, neighbors)
        return self.structural_mlp(torch.cat([a, b, normals], 1))


class MeshConvolution(nn.Module):
    """Combination (spatial <- [spatial, structural]) and concat-max aggregation."""

    def __init__(
        self, spatial_in: int, structural_in: int, spatial_out: int, structural_out: int
    ) -> None:
        super().__init__()
        self.combination_mlp = _mlp1d(spatial_in + structural_in, spatial_out)
        self.concat_mlp = nn.Sequential(
            Pointwise2d(2 * structural_in, structural_in),
            nn.BatchNorm2d(structural_in),
            nn.ReLU(),
        )
        self.aggregation_mlp = _mlp1d(structural_in, structural_out)

    def forward(
        self, spatial: torch.Tensor, structural: torch.Tensor, neighbors: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        spatial = self.combination_mlp(torch.cat([spatial, structural], 1))
        nb = gather_neighbors(structural, neighbors)  # (B, C, m, 3)
        own = structural.unsqueeze(3).expand_as(nb)
        agg = self.concat_mlp(torch.cat([own, nb], 1)).max(dim=3).values
        return spatial, self.aggregation_mlp(agg)


class MeshNet(nn.Module):
    """MeshNet classifier with the intermediate layers L1..L4 exposed.

    ``forward(x)`` returns class logits ``(B, num_classes)``;
    ``features(x, layers)`` returns ``{layer: (B, C, m)}`` computing only as far as the
    deepest requested layer.
    """

    def __init__(self, cfg: MeshNetConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.spatial_descriptor = SpatialDescriptor(cfg.spatial)
        self.structural_descriptor = StructuralDescriptor(cfg)
        self.mesh_conv1 = MeshConvolution(cfg.spatial, cfg.structural, *cfg.conv1)
        self.mesh_conv2 = MeshConvolution(*cfg.conv1, *cfg.conv2)
        self.fusion_mlp = _mlp1d(sum(cfg.conv2), cfg.fusion)
        self.concat_mlp = _mlp1d(cfg.conv1[0] + cfg.conv2[0] + cfg.fusion, cfg.concat)
        h1, h2 = cfg.classifier
        self.classifier = nn.Sequential(
            nn.Linear(cfg.concat, h1),
            nn.ReLU(),
            nn.Dropout(cfg.dropout),
            nn.Linear(h1, h2),
            nn.ReLU(),
            nn.Dropout(cfg.dropout),
            nn.Linear(h2, cfg.num_classes),
        )

    def features(
        self, x: FaceInput, layers: tuple[str, ...] | list[str] = LAYERS
    ) -> dict[str, torch.Tensor]:
        """Per-face features of the requested layers, each ``(B, C, m)``."""
        unknown = set(layers) - set(LAYERS)
        if unknown:
            raise ValueError(f"unknown layers {sorted(unknown)}; choose from {LAYERS}")
        depth = max(LAYERS.index(layer) for layer in layers)
        out: dict[str, torch.Tensor] = {}
        s0 = self.spatial_descriptor(x.centers)
        out["L1"] = s0
        if depth >= 1 or "L2" in layers:
            t0 = self.structural_descriptor(x.corners, x.normals, x.neighbors)
            out["L2"] = t0
        if depth >= 2:
            s1, t1 = self.mesh_conv1(s0, t0, x.neighbors)
            out["L3"] = torch.cat([s1, t1], 1)
        if depth >= 3:
            s2, t2 = self.mesh_conv2(s1, t1, x.neighbors)
            out["L4"] = torch.cat([s2, t2], 1)
        return {k: out[k] for k in layers}

    def forward(self, x: FaceInput) -> torch.Tensor:
        s0 = self.spatial_descriptor(x.centers)
        t0 = self.structural_descriptor(x.corners, x.normals, x.neighbors)
        s1, t1 = self.mesh_conv1(s0, t0, x.neighbors)
        s2, t2 = self.mesh_conv2(s1, t1, x.neighbors)
        if self.training and self.cfg.mask_ratio > 0:
            m = s1.shape[2]
            keep = max(1, int(m * (1.0 - self.cfg.mask_ratio)))
            idx = torch.randperm(m, device=s1.device)[:keep]
            s1, s2, t2 = s1[:, :, idx], s2[:, :, idx], t2[:, :, idx]
        s3 = self.fusion_mlp(torch.cat([s2, t2], 1))
        fea = self.concat_mlp(torch.cat([s1, s2, s3], 1))
        pooled = fea.max(dim=2).values
        return self.classifier(pooled)


def count_parameters(model: nn.Module) -> int:
    """Number of trainable scalars."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


# ------------------------------------------------------------------ shipped weights

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"


def weights_paths(weights_dir: Path | None = None) -> tuple[Path, Path]:
    """``(meshnet.pt, meshnet.json)`` inside the package (or ``weights_dir``)."""
    d = Path(weights_dir) if weights_dir is not None else WEIGHTS_DIR
    return d / "meshnet.pt", d / "meshnet.json"


def model_card(weights_dir: Path | None = None) -> dict:
    """The model card JSON written by training."""
    _, js = weights_paths(weights_dir)
    if not js.is_file():
        raise FileNotFoundError(f"no MeshNet model card at {js}; run `lineup train-meshnet`")
    return json.loads(js.read_text())


def weights_version(weights_dir: Path | None = None) -> str:
    """First 16 hex digits of the weights file's SHA-256 (part of every cache key)."""
    pt, _ = weights_paths(weights_dir)
    return hashlib.sha256(pt.read_bytes()).hexdigest()[:16]


@functools.lru_cache(maxsize=4)
def _load_cached(weights_dir: str, device: str) -> MeshNet:
    pt, _ = weights_paths(Path(weights_dir))
    card = model_card(Path(weights_dir))
    model = MeshNet(MeshNetConfig.from_dict(card["config"]))
    # weights_only: a state dict of tensors, never pickled code
    state = torch.load(pt, map_location=device, weights_only=True)
    model.load_state_dict(state)
    model.to(device).eval()
    for p in model.parameters():
        p.requires_grad_(False)
    return model


def load_pretrained(device: str | torch.device = "cpu",
                    weights_dir: Path | None = None) -> MeshNet:
    """The shipped MeshNet in eval mode with frozen parameters (cached per device).

    Reads ``lineup/neural/weights/meshnet.{pt,json}`` next to this file: no network.
    """
    d = str(Path(weights_dir) if weights_dir is not None else WEIGHTS_DIR)
    return _load_cached(d, str(torch.device(device)))
