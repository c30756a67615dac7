"""Radar-only scene-flow losses that the trainer and the vehicles share.

RaFlow's self-supervised L_self (soft Chamfer, spatial smoothness, radial displacement) needs
nothing but two radar frames, their radial velocities and the frame interval, so a vehicle can
fine-tune on its own recordings (federated rounds) with the very loss the trainer uses. The kNN
helpers live here because both L_self and the model's layers (``trainer.model``) use them.
"""

from shared.flowloss.config import SelfSupervisedConfig, SmoothKernel
from shared.flowloss.errors import LossConfigError, LossInputError
from shared.flowloss.result import LossResult
from shared.flowloss.self_supervised import (
    RadialDisplacementLoss,
    SelfSupervisedLoss,
    SoftChamferLoss,
    SpatialSmoothnessLoss,
)

__all__ = [
    "LossConfigError",
    "LossInputError",
    "LossResult",
    "RadialDisplacementLoss",
    "SelfSupervisedConfig",
    "SelfSupervisedLoss",
    "SmoothKernel",
    "SoftChamferLoss",
    "SpatialSmoothnessLoss",
]
