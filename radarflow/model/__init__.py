"""The radar scene-flow model (architecture only: no I/O, optimiser or training code).

The edge agent imports this package alone for inference (DESIGN §2).
"""

from radarflow.model.choice import checked_prior, choose_rigid, doppler_residual
from radarflow.model.config import (
    INFERENCES,
    RIGID_PRIORS,
    SCHEMA_VERSION,
    ModelConfig,
    inference_name,
    plain_inference,
    refined_inference,
    with_inference,
)
from radarflow.model.errors import ModelConfigError, ModelInputError
from radarflow.model.features import POINT_FIELDS, normalize_points
from radarflow.model.network import (
    FlowOutput,
    RadarFlowNet,
    build_model,
    count_parameters,
    rebuilt,
)
from radarflow.model.refine import refine_rigid
from radarflow.model.rigid import doppler_prior, rigid_fit, rigid_flow

__all__ = [
    "INFERENCES",
    "POINT_FIELDS",
    "RIGID_PRIORS",
    "SCHEMA_VERSION",
    "FlowOutput",
    "ModelConfig",
    "ModelConfigError",
    "ModelInputError",
    "RadarFlowNet",
    "build_model",
    "checked_prior",
    "choose_rigid",
    "count_parameters",
    "doppler_prior",
    "doppler_residual",
    "inference_name",
    "normalize_points",
    "plain_inference",
    "rebuilt",
    "refine_rigid",
    "refined_inference",
    "rigid_fit",
    "rigid_flow",
    "with_inference",
]
