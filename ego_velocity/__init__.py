"""4D-radar helpers shared by the labeler (VIO velocity factor, dynamic masks) and the trainer
(the classical Doppler baseline): ego-velocity from one scan's radial velocities."""

from ego_velocity.errors import RadarInputError
from ego_velocity.estimate import EgoVelocity, estimate_ego_velocity, radial_directions

__all__ = ["EgoVelocity", "RadarInputError", "estimate_ego_velocity", "radial_directions"]
