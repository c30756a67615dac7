"""The rigid fit refined with the Doppler (``ModelConfig.doppler_refine``) and issue 17's
inference setting (``refined_inference``: it and the checked-radial prior at inference only)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from radarflow.model import (
    ModelConfig,
    ModelConfigError,
    RadarFlowNet,
    build_model,
    refined_inference,
)
from radarflow.model.refine import joint_cost, refine_best, refine_rigid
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


def _standstill(seed: int, n: int = 120, bias_m: float = 0.27) -> dict:
    """A radar at rest (true ``T_21`` the identity, every Doppler zero) whose coarse flow says it
    moved ``bias_m`` forward: a weak head 2.7 m/s off, as the demo's first model is."""
    rng = np.random.default_rng(seed)
    xyz = np.column_stack([rng.uniform(5, 60, n), rng.uniform(-25, 25, n), rng.uniform(-1, 3, n)])
    v_r = rng.normal(0.0, 0.05, n)
    target = xyz + np.array([-bias_m, 0.0, 0.0]) + rng.normal(0.0, 0.03, (n, 3))
    return {"xyz": xyz, "target": target, "v_r": v_r}


def test_a_far_off_head_at_a_standstill_is_replaced_by_the_classical_start() -> None:
    for seed in range(4):
        s = _standstill(seed)
        w = np.ones(len(s["xyz"]))
        xyz, target, v_r = s["xyz"], s["target"], s["v_r"]
        R0, t0 = kabsch(xyz, target, w)
        # From the head's fit alone the steps stay on the coarse flow's motion (the failure).
        _, t_single = refine_rigid(xyz, target, v_r, w, R0, t0, DT, 0.1, 0.25)
        assert np.linalg.norm(t_single) / DT > 1.0
        starts = [(R0, t0), (np.eye(3), np.zeros(3))]
        R, t, k = refine_best(xyz, target, v_r, w, starts, DT, 0.1, 0.25)
        assert k == 1
        assert np.linalg.norm(t) / DT < 0.1
        assert rotation_angle(R) < np.radians(0.2)
        cost = joint_cost(xyz, target, v_r, w, R, t, DT, 0.1, 0.25)
        assert cost < joint_cost(xyz, target, v_r, w, R0, t0, DT, 0.1, 0.25)


def test_where_the_head_is_right_its_start_is_kept_and_one_start_is_refine_rigid() -> None:
    s = _static_scene(2)
    w = np.ones(len(s["xyz"]))
    xyz, target, v_r = s["xyz"], s["target"], s["v_r"]
    head = kabsch(xyz, target, w)
    R1, t1 = refine_rigid(xyz, target, v_r, w, head[0], head[1], DT, 0.1, 0.25)
    R, t, k = refine_best(xyz, target, v_r, w, [head], DT, 0.1, 0.25)
    assert k == 0
    assert np.array_equal(R, R1)
    assert np.array_equal(t, t1)
    # A start a metre off (a bad classical fit) loses against the head's refined fit.
    far = (np.eye(3), s["t"] + np.array([1.0, 0.0, 0.0]))
    R, t, k = refine_best(xyz, target, v_r, w, [head, far], DT, 0.1, 0.25)
    assert k == 0
    assert np.array_equal(t, t1)


def _constant_head(config: ModelConfig, flow_m: tuple[float, float, float]) -> RadarFlowNet:
    """A network whose coarse flow is ``flow_m`` at every point (its last layer zero but the
    bias) and whose static head scores every point static."""
    torch.manual_seed(0)
    model = build_model(config).eval()
    flow_last, static_last = model.flow_head[-1], model.static_head[-1]
    assert isinstance(flow_last, torch.nn.Linear)
    assert isinstance(static_last, torch.nn.Linear)
    with torch.no_grad():
        flow_last.weight.zero_()
        flow_last.bias.copy_(torch.tensor(flow_m))
        static_last.weight.zero_()
        static_last.bias.fill_(4.0)
    return model


def test_the_refined_network_at_a_standstill_takes_the_classical_motion_and_calls_it_static() -> (
    None
):
    # Frame 2 samples other points (a sparse radar's), so no motion aligns the clouds clearly
    # better and the checked prior keeps whichever motion the refinement gives it.
    s, other = _standstill(5, bias_m=0.0), _standstill(6, bias_m=0.0)
    rcs = np.random.default_rng(5).uniform(-20, 20, len(s["xyz"]))
    pc1 = torch.from_numpy(np.column_stack([s["xyz"], s["v_r"], rcs]).astype(np.float32))[None]
    pc2 = torch.from_numpy(np.column_stack([other["xyz"], other["v_r"], rcs]))[None].float()
    config = refined_inference(PLAIN)
    assert config.refine_classical_start
    fixed = _constant_head(config, (0.27, 0.0, 0.0))  # the head: 2.7 m/s forward
    single = _constant_head(dataclasses.replace(config, refine_classical_start=False), (0.27, 0, 0))
    with torch.no_grad():
        out, old = fixed(pc1, pc2, interval=DT), single(pc1, pc2, interval=DT)
    assert float(old.t[0].norm()) / DT > 1.0  # the single start stays off ...
    assert float(old.is_static.float().mean()) < 0.5  # ... and the Doppler calls the world moving
    assert float(out.t[0].norm()) / DT < 0.1
    assert float(out.is_static.float().mean()) > 0.95
    assert float(out.flow.norm(dim=-1).max()) < 0.05


def test_old_refined_manifests_read_with_the_classical_start_and_off_is_written() -> None:
    config = refined_inference(PLAIN)
    d = config.to_dict()
    assert "refine_classical_start" not in d  # on: the manifest bytes of before
    assert ModelConfig.from_dict(d).refine_classical_start
    off = dataclasses.replace(config, refine_classical_start=False)
    assert off.to_dict()["refine_classical_start"] is False
    assert ModelConfig.from_dict(off.to_dict()) == off
