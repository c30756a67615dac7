"""Loss weights and constants: frozen dataclasses, to and from dicts for checkpoint manifests.

:class:`SelfSupervisedConfig` holds L_self's (the vehicles fine-tune with it too);
:class:`LossConfig`, the training objective's weights, embeds it in manifests.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from radarflow.losses.errors import LossConfigError
from radarflow.losses.optical import OPTICAL_NORMALISATIONS, OpticalNormalisation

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


SCHEMA_VERSION = 2
# Version 1 manifests predate ``opt_normalisation``: their L_opt was in pixels².
_V1_DEFAULTS = {"opt_normalisation": "pixels"}


@dataclass(frozen=True)
class LossConfig:
    """Weights of the training objective ``L_flow + w_trans L_trans + w_seg L_seg``.

    ``L_flow = λ_opt L_opt + L_self + L_dyn`` (paper Eq. 9, λ_opt = 0.1).

    Attributes:
        lambda_opt: λ_opt of Eq. 9.
        trans_weight: weight of L_trans (Eq. 6).
        seg_weight: weight of the class-balanced static/dynamic segmentation loss.
        min_depth: camera depth (m) below which a point is left out of L_opt.
        opt_normalisation: units of L_opt's errors: ``"metric"`` (pixel error × depth / focal
            length, metres²; the default, docs/training.md), ``"focal"`` or ``"pixels"``.
        self_supervised: L_self's weights and constants.
        dyn_needs_optical: L_dyn only on the points that also have an optical-flow target (the
            camera saw and tracked them); the others' dynamic flow, from Doppler and range
            alone, is left to L_self. Off by default (and absent from a manifest while off).
            On the realistic radar's validation drive (arterial-car s104, VISC, 300 steps,
            seed 0, scored under ``radarflow.model.refined_inference``) it took the moving-point
            EPE 0.168 -> 0.132 m; on urban-car's s104 the same runs got worse (0.302 -> 0.318
            m), so it stays off (BENCHMARKS, realistic radar).
    """

    lambda_opt: float = 0.1
    trans_weight: float = 1.0
    seg_weight: float = 1.0
    min_depth: float = 0.1
    opt_normalisation: OpticalNormalisation = "metric"
    self_supervised: SelfSupervisedConfig = field(default_factory=SelfSupervisedConfig)
    dyn_needs_optical: bool = False

    def __post_init__(self) -> None:
        if min(self.lambda_opt, self.trans_weight, self.seg_weight) < 0 or self.min_depth <= 0:
            raise LossConfigError(f"{self!r}: weights must be >= 0 and min_depth > 0")
        if self.opt_normalisation not in OPTICAL_NORMALISATIONS:
            raise LossConfigError(f"{self!r}: opt_normalisation not in {OPTICAL_NORMALISATIONS}")

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict with ``schema_version``; ``dyn_needs_optical`` only when on (a
        default configuration keeps its bytes)."""
        out = {"schema_version": SCHEMA_VERSION, **dataclasses.asdict(self)}
        if not self.dyn_needs_optical:
            del out["dyn_needs_optical"]
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> LossConfig:
        """Rebuild from :meth:`to_dict`'s output (version 1 too); unknown keys are refused."""
        values = dict(data)
        version = values.pop("schema_version", None)
        if version == 1:
            values = {**_V1_DEFAULTS, **values}
        elif version != SCHEMA_VERSION:
            raise LossConfigError(f"LossConfig: schema_version {version!r} is not {SCHEMA_VERSION}")
        try:
            inner = SelfSupervisedConfig(**values.pop("self_supervised", {}))
            return cls(**values, self_supervised=inner)
        except TypeError as err:
            raise LossConfigError(f"LossConfig: cannot build from {dict(data)!r}") from err
