"""Training losses of the radar scene-flow model (paper Eqs. 6-9 and RaFlow's L_self).

L_self (soft Chamfer, spatial smoothness, radial displacement) is also what the vehicles
fine-tune with in federated rounds. Every loss ignores padded points and returns 0 (not NaN)
when nothing is selected.
"""

from radarflow.losses.config import LossConfig, SelfSupervisedConfig, SmoothKernel
from radarflow.losses.dynamic import DynamicFlowLoss
from radarflow.losses.errors import LossConfigError, LossInputError
from radarflow.losses.flow import FlowLoss
from radarflow.losses.objective import SupervisionTargets, VISCObjective
from radarflow.losses.optical import (
    OPTICAL_NORMALISATIONS,
    OpticalFlowLoss,
    OpticalNormalisation,
    project,
)
from radarflow.losses.result import LossResult
from radarflow.losses.segmentation import StaticSegmentationLoss
from radarflow.losses.self_supervised import (
    RadialDisplacementLoss,
    SelfSupervisedLoss,
    SoftChamferLoss,
    SpatialSmoothnessLoss,
)
from radarflow.losses.transform import TransformLoss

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
    "SmoothKernel",
    "SoftChamferLoss",
    "SpatialSmoothnessLoss",
    "StaticSegmentationLoss",
    "SupervisionTargets",
    "TransformLoss",
    "VISCObjective",
    "project",
]
