"""The rigid fit refined with the Doppler (``ModelConfig.doppler_refine``) and issue 17's
inference setting (``refined_inference``: it and the checked-radial prior at inference only)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from radarflow.model import ModelConfig, ModelConfigError, build_model, refined_inference
from radarflow.model.refine import refine_rigid
from shared.geometry import kabsch, rotation_angle, se3, se3_inv, so3_exp

DT = 0.1
ARCH = {"hidden": 8, "feat_dim": 16, "encoder_k": (4, 8), "cost_k": 8, "local_k": 4}
PLAIN = ModelConfig(**ARCH, rigid_prior="none", doppler_refine=False)  # type: ignore[arg-type]


def _static_scene(seed: int, n: int = 120, movers: int = 12, noise_m: float = 0.08) -> dict:
    """A radar at 12 m/s turning 1°; each point's Doppler exact, its flow end point noisy.

    The first ``movers`` points move 1.5 m sideways in frame 2 and recede 3 m/s in the Doppler:
    outliers in both kinds of rows.
    """
    rng = np.random.default_rng(seed)
    xyz = np.column_stack([rng.uniform(5, 60, n), rng.uniform(-25, 25, n), rng.uniform(-1, 3, n)])
    T_21 = se3_inv(se3(so3_exp(np.array([0.0, 0.0, np.radians(1.0)])), np.array([1.2, 0.05, 0])))
    R, t = T_21[:3, :3], T_21[:3, 3]
    v = -R.T @ t / DT  # the radar's velocity in frame 1
    d = xyz / np.linalg.norm(xyz, axis=1, keepdims=True)
    v_r = -d @ v
    target = xyz @ R.T + t + rng.normal(0.0, noise_m, (n, 3))
    target[:movers] += np.array([0.0, 1.5, 0.0])
    v_r[:movers] += 3.0
    return {"xyz": xyz, "target": target, "v_r": v_r, "R": R, "t": t}


def test_the_refined_fit_finds_the_translation_the_noisy_flow_alone_misses() -> None:
    for seed in range(5):
        s = _static_scene(seed)
        R0, t0 = kabsch(s["xyz"], s["target"], np.ones(len(s["xyz"])))
        R1, t1 = refine_rigid(
            s["xyz"], s["target"], s["v_r"], np.ones(len(s["xyz"])), R0, t0, DT, 0.1, 0.25
        )
        before = np.linalg.norm(t0 - s["t"])
        after = np.linalg.norm(t1 - s["t"])
        assert before > 0.03  # the movers drag the Kabsch fit off
        assert after < 0.25 * before
        assert rotation_angle(R1.T @ s["R"]) < rotation_angle(R0.T @ s["R"]) + 1e-3


def test_a_pair_with_too_little_weight_keeps_its_fit() -> None:
    s = _static_scene(1)
    R0, t0 = np.eye(3), np.array([-1.0, 0.0, 0.0])
    R1, t1 = refine_rigid(
        s["xyz"], s["target"], s["v_r"], np.zeros(len(s["xyz"])), R0, t0, DT, 0.1, 0.25
    )
    assert R1 is R0
    assert t1 is t0


def test_the_refined_inference_setting_is_written_and_old_manifests_read_as_plain() -> None:
    config = refined_inference(PLAIN)
    d = config.to_dict()
    assert (d["rigid_prior"], d["doppler_refine"], d["prior_in_training"]) == (
        "checked-radial",
        True,
        False,
    )
    assert "refine_sigma_m" not in d  # at its legacy value: not written
    assert ModelConfig.from_dict(json.loads(json.dumps(d))) == config
    plain = ModelConfig().to_dict()  # the default: the plain network, as every old manifest
    assert not {"rigid_prior", "doppler_refine", "prior_in_training"} & set(plain)
    assert ModelConfig.from_dict(plain) == ModelConfig()
    with pytest.raises(ModelConfigError, match="refine_sigma"):
        ModelConfig(refine_sigma_mps=0.0)


def _pair(seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    s = _static_scene(seed, n=60, movers=6, noise_m=0.0)
    rcs = np.random.default_rng(seed).uniform(-20, 20, len(s["xyz"]))
    pc1 = np.column_stack([s["xyz"], s["v_r"], rcs]).astype(np.float32)
    pc2 = np.column_stack([s["target"], np.zeros(len(rcs)), rcs]).astype(np.float32)
    return torch.from_numpy(pc1)[None], torch.from_numpy(pc2)[None]


@pytest.mark.parametrize("in_training", [False, True])
def test_the_refined_setting_runs_at_inference_and_in_training_only_when_asked(
    in_training: bool,
) -> None:
    torch.manual_seed(0)
    plain = build_model(PLAIN)
    config = dataclasses.replace(refined_inference(PLAIN), prior_in_training=in_training)
    model = build_model(config)
    model.load_state_dict(plain.state_dict())
    pc1, pc2 = _pair(3)
    with torch.no_grad():
        trained_plain, trained = plain.train()(pc1, pc2), model.train()(pc1, pc2, interval=DT)
        infer_plain, infer = plain.eval()(pc1, pc2), model.eval()(pc1, pc2, interval=DT)
    # Training mode: the plain network's step exactly, unless the prior is asked for there too.
    assert torch.equal(trained.flow, trained_plain.flow) is not in_training
    assert torch.equal(trained.t, trained_plain.t) is not in_training
    # Inference: the Doppler-refined, checked motion, far nearer the truth than the untrained
    # network's own fit.
    assert not torch.equal(infer.flow, infer_plain.flow)
    t_true = torch.from_numpy(_static_scene(3)["t"]).float()
    assert (infer.t[0] - t_true).norm() < 0.05
    assert (infer_plain.t[0] - t_true).norm() > 0.2
