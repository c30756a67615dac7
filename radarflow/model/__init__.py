"""The radar scene-flow model (architecture only: no I/O, optimiser or training code).

The edge agent imports this package alone for inference (DESIGN §2).
"""

from radarflow.model.config import SCHEMA_VERSION, ModelConfig
from radarflow.model.errors import ModelConfigError, ModelInputError
from radarflow.model.features import POINT_FIELDS, normalize_points
from radarflow.model.network import FlowOutput, RadarFlowNet, build_model, count_parameters
from radarflow.model.rigid import rigid_fit, rigid_flow

__all__ = [
    "POINT_FIELDS",
    "SCHEMA_VERSION",
    "FlowOutput",
    "ModelConfig",
    "ModelConfigError",
    "ModelInputError",
    "RadarFlowNet",
    "build_model",
    "count_parameters",
    "normalize_points",
    "rigid_fit",
    "rigid_flow",
]
