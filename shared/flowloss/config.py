"""L_self's weights and constants (a frozen dataclass; LossConfig embeds it in manifests)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from shared.flowloss.errors import LossConfigError

SmoothKernel = Literal["raflow", "gaussian"]


@dataclass(frozen=True)
class SelfSupervisedConfig:
    """RaFlow's L_self (Ding et al., RA-L 2022). Defaults are the published code's constants.

    Attributes:
        chamfer_weight: weight of the soft Chamfer loss (RaFlow code: 1).
        smooth_weight: weight of the spatial smoothness loss (1).
        radial_weight: weight of the radial displacement loss (1).
        kde_bandwidth: Gaussian kernel bandwidth σ (m) of the inlier density (1.0).
        inlier_density: density ζ above which a point is an inlier of the soft Chamfer (0.005).
        chamfer_margin: squared distance ε (m²) tolerated before a Chamfer term counts (0.01).
        smooth_neighbours: neighbours k of the smoothness loss (8).
        smooth_alpha: α of the smoothness weights ``exp(-d²/α)`` (0.5).
        smooth_kernel: ``"raflow"`` weights pairs by ``softmax(exp(-d²/α))`` over the frame's
            pairs, as RaFlow's and CMFlow's code does (weights then differ by at most a factor
            e); ``"gaussian"`` by ``softmax(-d²/α)``, i.e. the kernel ``exp(-d²/α)`` normalised.
    """

    chamfer_weight: float = 1.0
    smooth_weight: float = 1.0
    radial_weight: float = 1.0
    kde_bandwidth: float = 1.0
    inlier_density: float = 0.005
    chamfer_margin: float = 0.01
    smooth_neighbours: int = 8
    smooth_alpha: float = 0.5
    smooth_kernel: SmoothKernel = "raflow"

    def __post_init__(self) -> None:
        weights = (self.chamfer_weight, self.smooth_weight, self.radial_weight)
        if any(w < 0 for w in weights) or self.chamfer_margin < 0 or self.inlier_density < 0:
            raise LossConfigError(f"{self!r}: weights, margin and density must be >= 0")
        if self.kde_bandwidth <= 0 or self.smooth_alpha <= 0 or self.smooth_neighbours < 1:
            raise LossConfigError(f"{self!r}: bandwidth, alpha must be > 0, neighbours >= 1")
        if self.smooth_kernel not in ("raflow", "gaussian"):
            raise LossConfigError(f"{self!r}: smooth_kernel must be 'raflow' or 'gaussian'")
