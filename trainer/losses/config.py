"""Loss weights and constants: frozen dataclasses, to and from dicts for checkpoint manifests.

L_self's :class:`SelfSupervisedConfig` lives in :mod:`shared.flowloss` (the vehicles use it too).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from shared.flowloss import LossConfigError, SelfSupervisedConfig
from trainer.losses.optical import OPTICAL_NORMALISATIONS, OpticalNormalisation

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
    """

    lambda_opt: float = 0.1
    trans_weight: float = 1.0
    seg_weight: float = 1.0
    min_depth: float = 0.1
    opt_normalisation: OpticalNormalisation = "metric"
    self_supervised: SelfSupervisedConfig = field(default_factory=SelfSupervisedConfig)

    def __post_init__(self) -> None:
        if min(self.lambda_opt, self.trans_weight, self.seg_weight) < 0 or self.min_depth <= 0:
            raise LossConfigError(f"{self!r}: weights must be >= 0 and min_depth > 0")
        if self.opt_normalisation not in OPTICAL_NORMALISATIONS:
            raise LossConfigError(f"{self!r}: opt_normalisation not in {OPTICAL_NORMALISATIONS}")

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict with ``schema_version``."""
        return {"schema_version": SCHEMA_VERSION, **dataclasses.asdict(self)}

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
