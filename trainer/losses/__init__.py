"""Training losses of the radar scene-flow model (paper Eqs. 6-9 and RaFlow's L_self).

RaFlow's L_self lives in :mod:`shared.flowloss` (vehicles fine-tune with it in federated rounds)
and is re-exported here. Every loss ignores padded points and returns 0 (not NaN) when nothing is
selected.
"""

from shared.flowloss import (
    LossConfigError,
    LossInputError,
    LossResult,
    RadialDisplacementLoss,
    SelfSupervisedConfig,
    SelfSupervisedLoss,
    SoftChamferLoss,
    SpatialSmoothnessLoss,
)
from trainer.losses.config import LossConfig
from trainer.losses.dynamic import DynamicFlowLoss
from trainer.losses.flow import FlowLoss
from trainer.losses.objective import SupervisionTargets, VISCObjective
from trainer.losses.optical import (
    OPTICAL_NORMALISATIONS,
    OpticalFlowLoss,
    OpticalNormalisation,
    project,
)
from trainer.losses.segmentation import StaticSegmentationLoss
from trainer.losses.transform import TransformLoss

__all__ = [
    "OPTICAL_NORMALISATIONS",
    "DynamicFlowLoss",
    "FlowLoss",
    "LossConfig",
    "LossConfigError",
    "LossInputError",
    "LossResult",
    "OpticalFlowLoss",
    "OpticalNormalisation",
    "RadialDisplacementLoss",
    "SelfSupervisedConfig",
    "SelfSupervisedLoss",
    "SoftChamferLoss",
    "SpatialSmoothnessLoss",
    "StaticSegmentationLoss",
    "SupervisionTargets",
    "TransformLoss",
    "VISCObjective",
    "project",
]
