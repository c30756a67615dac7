"""Training losses of the radar scene-flow model (paper Eqs. 6-9 and RaFlow's L_self).

Every loss ignores padded points and returns 0 (not NaN) when nothing is selected.
"""

from trainer.losses.config import LossConfig, LossConfigError, SelfSupervisedConfig
from trainer.losses.dynamic import DynamicFlowLoss
from trainer.losses.errors import LossInputError
from trainer.losses.flow import FlowLoss
from trainer.losses.objective import SupervisionTargets, VISCObjective
from trainer.losses.optical import (
    OPTICAL_NORMALISATIONS,
    OpticalFlowLoss,
    OpticalNormalisation,
    project,
)
from trainer.losses.result import LossResult
from trainer.losses.segmentation import StaticSegmentationLoss
from trainer.losses.self_supervised import (
    RadialDisplacementLoss,
    SelfSupervisedLoss,
    SoftChamferLoss,
    SpatialSmoothnessLoss,
)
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
