"""The settings of a neural stylization, without torch.

:class:`StylizeParams` (and its presets and the run-time estimate) live here, apart
from :mod:`.stylize`, so that a process that only *validates* stylization settings --
a request body, a job record -- can do so without importing torch (~3 s and a large
resident set). :mod:`.stylize` re-exports every name.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

#: the paper's literal loss weights and step size (Sec. 4.1); ``preset="paper"`` fills
#: these in
PAPER_WEIGHTS: dict[str, Any] = {
    "style_weight": 0.01, "reg_weight": 30000.0, "gram_norm": "none", "layer": "L3",
    "laplacian_weight": 0.1, "lr": 0.002,
}
#: the default: chosen from the measured sweep (docs/neural.md, "Presets"). Why a 300x
#: Laplacian weight: it smooths the working mesh inside the cube style's facets, so
#: fewer of them fold against each other, a 4x larger step can then be taken without
#: tearing the surface, and the facet-keeping transfer needs less smoothing blended
#: in (Spot, mean |n|_1: 1.340 at lambda_l 0.1, lr 0.002 -> 1.302 here)
BALANCED_WEIGHTS: dict[str, Any] = {
    "style_weight": 30.0, "reg_weight": 30000.0, "gram_norm": "faces", "layer": "L2",
    "laplacian_weight": 30.0, "lr": 0.008,
}
PRESETS: dict[str, dict[str, Any]] = {"balanced": BALANCED_WEIGHTS, "paper": PAPER_WEIGHTS}


class StylizeParams(BaseModel):
    """Settings of one stylization.

    ``preset`` fills every loss setting the caller leaves out: ``"balanced"`` (the
    default, chosen from the ablation's numbers) or ``"paper"`` (the paper's literal
    weights, Sec. 4.1). Explicit fields always win over the preset.
    """

    model_config = ConfigDict(extra="forbid")

    preset: Literal["balanced", "paper"] = Field(
        "balanced", description="balanced: per-face Gram, lambda_s 30, style layer L2, "
        "lambda_l 30, lr 0.008 (the default, chosen from the measured sweep); paper: the "
        "paper's literal weights (unnormalised Gram, lambda_s 0.01, L3, lambda_l 0.1, lr "
        "0.002). Fields given explicitly override it.")
    iterations: int = Field(300, ge=0, le=5000, description="Adam steps")
    lr: float = Field(BALANCED_WEIGHTS["lr"], gt=0, le=1.0, allow_inf_nan=False,
                      description="Adam learning rate (paper: 0.002)")
    # finite and bounded: an infinite weight makes every loss NaN at the first step
    style_weight: float = Field(BALANCED_WEIGHTS["style_weight"], ge=0, le=1e6,
                                allow_inf_nan=False, description="lambda_s (paper: 0.01)")
    reg_weight: float = Field(BALANCED_WEIGHTS["reg_weight"], ge=0, le=1e9,
                              allow_inf_nan=False, description="lambda_r")
    edge_weight: float = Field(1.0, ge=0, le=1e6, allow_inf_nan=False, description="lambda_e")
    normal_weight: float = Field(0.01, ge=0, le=1e6, allow_inf_nan=False,
                                 description="lambda_n")
    laplacian_weight: float = Field(BALANCED_WEIGHTS["laplacian_weight"], ge=0, le=1e6,
                                    allow_inf_nan=False, description="lambda_l (paper: 0.1)")
    layer: Literal["L1", "L2", "L3", "L4"] = Field(
        BALANCED_WEIGHTS["layer"], description="style layer (paper: L3)")
    content_layer: Literal["L1", "L2", "L3", "L4"] = Field(
        "L1", description="content layer (the paper: spatial features, L1)")
    target_faces: int = Field(2000, ge=100, le=20000, description="working face count")
    style_faces: int | None = Field(
        None, ge=100, le=20000, description="style face count (None: target_faces)")
    gram_norm: Literal["none", "faces"] = Field(
        BALANCED_WEIGHTS["gram_norm"],
        description="none: the paper's unnormalised Gram F^T F; faces: per-face Gram "
        "F^T F / m, which makes lambda_s independent of the face count (with our network "
        "lambda_s ~ 1-10 is then the balanced setting)")
    flip_guard: bool = Field(
        True, description="reject the part of an Adam step that would turn a working face "
        "over (its normal past 90 degrees from the content's): the result has no flipped "
        "faces by construction")
    output: Literal["original", "working"] = Field(
        "original", description="original: the result on the user's own mesh (same "
        "vertices, order and faces; the working deformation carried over by a thin-plate "
        "solve); working: the resampled working mesh itself")
    transfer: Literal["facets", "thin-plate"] = Field(
        "facets", description="how the working result reaches the user's mesh: facets "
        "(each user vertex follows the working facet it lies on, which keeps the style's "
        "flat facets; a thin-plate solve blended in around any face that would flip) or "
        "thin-plate (a smooth thin-plate fit everywhere, smoother but with less style)")
    transfer_stiffness: float = Field(
        100.0, gt=0, le=1e9, allow_inf_nan=False,
        description="alpha h^4 of the thin-plate transfer to the user's mesh")
    device: str = Field("auto", pattern=r"^(auto|cpu|cuda(:[0-9]{1,2})?)$",
                        description="cpu, cuda (or cuda:N), or auto (cuda when available)")
    seed: int = Field(0, ge=0, le=2**32 - 1,
                      description="seed of the metric sampling (the optimisation is "
                                  "deterministic)")

    @model_validator(mode="after")
    def _fill_preset(self) -> StylizeParams:
        # after validation, and without marking the fields set: ``model_fields_set``
        # stays what the caller gave, which is what a job stores (the presets' values
        # may change with the weights version)
        for name, value in PRESETS[self.preset].items():
            if name not in self.model_fields_set:
                self.__dict__[name] = value
        return self


#: Seconds of one Adam iteration per working face, measured by ``bench/neural_timing.py``
#: on this 2-core CPU with the 11c network and its fused kernel correlation: Spot's
#: whole CLI 10.3 s = 3.0 s fixed + 300 iterations on 2000 faces (1.2e-5 s at 2 threads,
#: load ~2); 16.1 s at 1 thread (2.2e-5); 60 iterations at 1 thread, load ~12: 1.7e-5.
#: The 2e-5 here is a middle value for a budget check (docs/neural.md, Timing).
SECONDS_PER_FACE_ITERATION = 2.0e-5
#: Fixed cost per content mesh: resampling, features, the style's Gram matrices.
SECONDS_PER_CONTENT = 3.0


def estimate_seconds(params: StylizeParams, n_contents: int = 1) -> float:
    """Predicted CPU seconds of a stylization: the optimisation is ``iterations`` Adam
    steps, each linear in the working face count (MeshNet's convolutions are per face
    and its neighbours), for each content mesh:

    ``t = n_contents * (SECONDS_PER_CONTENT + iterations * target_faces * c)``,
    ``c`` = :data:`SECONDS_PER_FACE_ITERATION`.

    A budget check, not a promise: a GPU is ~10x faster, a loaded CPU slower.
    """
    work = params.iterations * params.target_faces * SECONDS_PER_FACE_ITERATION
    return float(n_contents) * (SECONDS_PER_CONTENT + work)
