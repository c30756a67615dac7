"""The radar scene-flow model's configuration: one frozen dataclass, to and from a dict.

The dict form goes into checkpoint manifests; the edge rebuilds the identical network (and the
identical input normalisation) from it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal, get_args

from radarflow.model.errors import ModelConfigError

SCHEMA_VERSION = 1

# Fields stored as tuples; JSON gives lists back.
_TUPLE_FIELDS = {"encoder_k": int, "encoder_radius": float}

#: The rigid motions the network can take (``ModelConfig.rigid_prior``).
RigidPrior = Literal["none", "doppler", "checked", "checked-radial", "checked-frame2"]
RIGID_PRIORS: tuple[str, ...] = get_args(RigidPrior)

#: The named inference settings (:func:`with_inference`; ``visc train flow --inference``).
INFERENCES = ("plain", "refined")

# Fields added after schema 1's first manifests, with the value every manifest written before
# them was trained as. Each is written only where it differs from that value, and a manifest
# without it reads as that value: every earlier manifest keeps its bytes and its meaning, also
# where a field's default moves later.
_ADDED_FIELDS: dict[str, object] = {
    "rigid_prior": "none",
    "frame_interval_s": 0.1,
    "prior_margin": 0.05,
    "doppler_static_mps": 0.5,
    "prior_in_training": True,
    "doppler_refine": False,
    "refine_sigma_m": 0.1,
    "refine_sigma_mps": 0.25,
    "doppler_segments": False,
    # Not what earlier refined manifests ran (they refined from the head's fit alone): the
    # second start is a fix of the refinement at inference (training steps never run it), so
    # they read with it on; off is written and kept only to measure the single start.
    "refine_classical_start": True,
}


@dataclass(frozen=True)
class ModelConfig:
    """Architecture and input normalisation of :class:`~radarflow.model.network.RadarFlowNet`.

    Point features are ``(x, y, z, v_r, rcs)``; the network sees
    ``(xyz / xyz_scale, v_r / vr_scale, (rcs - rcs_offset) / rcs_scale)`` and relative positions
    divided by ``xyz_scale``. Geometry (neighbours, radii, Kabsch, flow) stays in metres.

    Attributes:
        xyz_scale: metres per unit of the position features.
        vr_scale: m/s per unit of the radial-velocity feature (v_r > 0 receding, DESIGN §3).
        rcs_offset: subtracted from the RCS (dBsm) before scaling.
        rcs_scale: dBsm per unit of the RCS feature.
        encoder_k: neighbours per scale of the multi-scale set conv (nearest first, self included).
        encoder_radius: radius cap in metres per scale (neighbours beyond it are ignored).
        hidden: width of the first encoder layer, per scale.
        feat_dim: width of point features, cost volume and decoder.
        cost_k: frame-2 neighbours of each frame-1 point in the cost volume.
        local_k: neighbours of the encoder's second set conv and of the decoder's set conv.
        static_threshold: static score above which a point takes the rigid flow.
        weight_floor: added to every real point's static score for the Kabsch weights, so a frame
            whose scores are all near zero still gets the (unweighted) rigid fit.
        rigid_prior: where the rigid motion comes from. ``"none"``: the weighted Kabsch of the
            coarse flow (the rigid head). ``"doppler"``: the Doppler-plus-alignment transform of
            :mod:`radarflow.model.doppler` (frame 1's Doppler ego-velocity by RANSAC + IRLS,
            yaw by alignment; the classical baseline's), computed from the clouds at inference;
            the network keeps its segmentation, and a dynamic point takes that rigid flow plus
            its coarse flow's departure from the Kabsch fit (its motion relative to the
            network's own ego-motion estimate). ``"checked"``: per pair, the network's own
            rigid motion unless the Doppler-plus-alignment transform aligns frame 1's
            Doppler-static points with frame 2 better by more than ``prior_margin``
            (:mod:`radarflow.model.choice`), then as ``"doppler"``; a point whose radial
            velocity the chosen motion explains within ``doppler_static_mps`` is static too.
            ``"checked-radial"``: as ``"checked"``, and a dynamic point moves radially by its
            Doppler residual times the interval (tangentially as the network's coarse flow
            relative to its own rigid fit).
            ``"checked-frame2"``: as ``"checked"``, and on a pair where the classical transform
            replaced the network's, a dynamic point keeps its own motion only where that puts
            it nearer to its nearest frame-2 point than the rigid flow does (else it is static).
            No parameter is added: any checkpoint's weights run with every value.
        frame_interval_s: the frame interval the Doppler prior assumes when the caller passes
            none (the simulator's and raflow-demo's radars run at 10 Hz).
        prior_margin: the checked priors only: the share of the network's alignment cost the
            classical transform must save to replace it (chosen on training data: the simulated
            training drives' 99th percentile is 0.026; docs/real-radar.md).
        doppler_static_mps: the checked priors only: a point with ``|v_r + d · v|`` below this
            under the chosen rigid motion is static whatever its static score (m/s; 0: off).
        prior_in_training: whether the prior and the refinement also run in training mode
            (``nn.Module.train()``; on, the default: as every manifest with a prior was
            trained). Off: they run at inference only (validation and every deployed use),
            and a training step is the plain network's.
        doppler_refine: refine the rigid head's Kabsch fit jointly with the Doppler of the same
            weighted points (:mod:`radarflow.model.refine`), before any prior's check.
        refine_sigma_m: the refinement's scale of a point's flow residual, metres.
        refine_sigma_mps: the refinement's scale of a point's Doppler residual, m/s.
        doppler_segments: the checked priors only: the Doppler alone segments (a point is static
            exactly where the chosen motion explains its radial velocity within
            ``doppler_static_mps``); off, a point is static where either the static head or the
            Doppler says so, so a head that calls a mover static overrules the Doppler.
        refine_classical_start: with ``doppler_refine``: the refinement also starts from the
            classical Doppler-plus-alignment motion (:mod:`radarflow.model.doppler`) and keeps
            whichever refined motion has the lower joint cost
            (:func:`~radarflow.model.refine.refine_best`); off, it starts from the rigid head's
            fit alone, which a weak head leaves far off at a standstill (docs/training.md; off
            only to measure that).
    """

    xyz_scale: float = 10.0
    vr_scale: float = 5.0
    rcs_offset: float = 0.0
    rcs_scale: float = 10.0
    encoder_k: tuple[int, ...] = (8, 16)
    encoder_radius: tuple[float, ...] = (2.0, 4.0)
    hidden: int = 32
    feat_dim: int = 64
    cost_k: int = 16
    local_k: int = 8
    static_threshold: float = 0.5
    weight_floor: float = 1e-3
    rigid_prior: str = "none"
    frame_interval_s: float = 0.1
    prior_margin: float = 0.05
    doppler_static_mps: float = 0.5
    prior_in_training: bool = True
    doppler_refine: bool = False
    refine_sigma_m: float = 0.1
    refine_sigma_mps: float = 0.25
    doppler_segments: bool = False
    refine_classical_start: bool = True

    def __post_init__(self) -> None:
        problems = []
        if not (self.xyz_scale > 0 and self.vr_scale > 0 and self.rcs_scale > 0):
            problems.append("xyz_scale, vr_scale and rcs_scale must be positive")
        if not self.encoder_k or len(self.encoder_k) != len(self.encoder_radius):
            problems.append("encoder_k and encoder_radius need one entry per scale")
        if any(k < 1 for k in self.encoder_k) or any(r <= 0 for r in self.encoder_radius):
            problems.append("encoder_k entries must be >= 1 and radii > 0")
        if min(self.hidden, self.feat_dim, self.cost_k, self.local_k) < 1:
            problems.append("hidden, feat_dim, cost_k and local_k must be >= 1")
        if not 0.0 < self.static_threshold < 1.0:
            problems.append("static_threshold must lie in (0, 1)")
        if not self.weight_floor > 0:
            problems.append("weight_floor must be positive")
        if self.rigid_prior not in RIGID_PRIORS:
            problems.append(f"rigid_prior must be one of {RIGID_PRIORS}")
        if not self.frame_interval_s > 0:
            problems.append("frame_interval_s must be positive")
        if not 0.0 <= self.prior_margin < 1.0:
            problems.append("prior_margin must lie in [0, 1)")
        if not self.doppler_static_mps >= 0:
            problems.append("doppler_static_mps must be >= 0")
        if not (self.refine_sigma_m > 0 and self.refine_sigma_mps > 0):
            problems.append("refine_sigma_m and refine_sigma_mps must be positive")
        if problems:
            raise ModelConfigError(f"ModelConfig {self!r}: " + "; ".join(problems))

    @property
    def neighbours(self) -> int:
        """How many intra-cloud neighbours one kNN search must return for every layer."""
        return max(*self.encoder_k, self.local_k)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict, with ``schema_version``; added fields only off their legacy value."""
        out: dict[str, Any] = {"schema_version": SCHEMA_VERSION}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name in _ADDED_FIELDS and value == _ADDED_FIELDS[f.name]:
                continue
            out[f.name] = list(value) if isinstance(value, tuple) else value
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ModelConfig:
        """Rebuild from :meth:`to_dict`'s output; unknown keys or versions are refused.

        An added field the dict lacks takes its legacy value (what that manifest was trained as),
        not today's default.
        """
        values = dict(data)
        version = values.pop("schema_version", None)
        if version != SCHEMA_VERSION:
            raise ModelConfigError(
                f"ModelConfig: schema_version {version!r} is not {SCHEMA_VERSION}"
            )
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ModelConfigError(f"ModelConfig: unknown keys {unknown}")
        for name, legacy in _ADDED_FIELDS.items():
            values.setdefault(name, legacy)
        try:
            for name, kind in _TUPLE_FIELDS.items():
                if name in values:
                    values[name] = tuple(kind(v) for v in values[name])
            return cls(**values)
        except (TypeError, ValueError) as err:
            raise ModelConfigError(f"ModelConfig: cannot build from {dict(data)!r}") from err


def refined_inference(config: ModelConfig) -> ModelConfig:
    """``config`` with issue 17's inference setting: the Doppler-refined rigid fit and the
    checked-radial prior, at inference only (training steps stay the plain network's).

    Chosen on the realistic radar's validation drive (arterial-car s104) with the weights that
    ``visc train flow`` trains at its defaults (BENCHMARKS, "Radar scene flow on the realistic
    radar"): EPE 0.057 -> 0.021 m (oracle), 0.076 -> 0.037 (VISC), 0.055 -> 0.032 (self).
    Training with the prior on did worse at equal steps (oracle, 300 steps: 0.047 against
    0.034 m under this setting). The Doppler alone segments (``doppler_segments``): with the
    head's static calls also counted, a head that calls movers static hid them (the demo's
    federated round raised its head's precision and lost movers under the OR: validation drives
    urban-car 9001-9002, mIoU 0.86 -> 0.77 and 0.82 -> 0.74; with the Doppler alone 0.95 and 0.91
    for base and round alike, EPE 0.033 -> 0.028 and 0.031 -> 0.026 m); urban-car s104 at the
    default VISC run: mIoU 0.81 -> 0.95, EPE 0.0845 -> 0.0851 m (docs/benchmarks-history.md).
    """
    return dataclasses.replace(
        config,
        rigid_prior="checked-radial",
        doppler_refine=True,
        prior_in_training=False,
        doppler_segments=True,
        refine_classical_start=True,
    )


def plain_inference(config: ModelConfig) -> ModelConfig:
    """``config`` with the network's own rigid fit and no prior or refinement: the setting of
    every manifest written before the refined one (its manifest keeps those legacy bytes)."""
    return dataclasses.replace(
        config,
        rigid_prior="none",
        doppler_refine=False,
        prior_in_training=True,
        doppler_segments=False,
        refine_classical_start=True,
    )


def with_inference(config: ModelConfig, name: str) -> ModelConfig:
    """``config`` under the named inference setting (one of :data:`INFERENCES`)."""
    if name == "plain":
        return plain_inference(config)
    if name == "refined":
        return refined_inference(config)
    raise ModelConfigError(f"inference {name!r} is not one of {INFERENCES}")


def inference_name(config: ModelConfig) -> str:
    """Which named setting ``config`` is under: ``plain``, ``refined``, or ``custom`` (any other
    combination of the prior, the refinement and ``prior_in_training``)."""
    for name in INFERENCES:
        if with_inference(config, name) == config:
            return name
    return "custom"
