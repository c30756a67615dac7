"""The Doppler rigid prior (``ModelConfig.rigid_prior``): old configs keep their bytes and
outputs; with the prior the rigid motion is the classical baseline's and dynamic points keep the
network's own relative motion."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from radarflow.model import ModelConfig, ModelConfigError, build_model, rigid_flow
from radarflow.model.doppler import DopplerConfig, align_cost, pair_transform
from shared.geometry import se3, se3_inv, so3_exp, static_flow
from trainer.evaluation import classical_flow

TINY = ModelConfig(hidden=8, feat_dim=16, encoder_k=(4, 8), cost_k=8, local_k=4)
PRIOR = dataclasses.replace(TINY, rigid_prior="doppler")

#: ModelConfig().to_dict() as every schema-1 manifest written before the option holds it.
TODAY = {
    "schema_version": 1,
    "xyz_scale": 10.0,
    "vr_scale": 5.0,
    "rcs_offset": 0.0,
    "rcs_scale": 10.0,
    "encoder_k": [8, 16],
    "encoder_radius": [2.0, 4.0],
    "hidden": 32,
    "feat_dim": 64,
    "cost_k": 16,
    "local_k": 8,
    "static_threshold": 0.5,
    "weight_floor": 1e-3,
}


def _pair(seed: int, n: int = 60, dt: float = 0.1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Static points seen by a radar at 10 m/s turning 1.5°, 8 of them moving 1 m sideways."""
    rng = np.random.default_rng(seed)
    xyz = np.column_stack([rng.uniform(5, 40, n), rng.uniform(-12, 12, n), rng.uniform(-1, 2, n)])
    T_21 = se3_inv(se3(so3_exp(np.array([0.0, 0.0, np.radians(1.5)])), np.array([1.0, 0, 0])))
    flow = static_flow(T_21, xyz)
    flow[:8] += np.array([0.0, 1.0, 0.0])
    unit = xyz / np.linalg.norm(xyz, axis=1, keepdims=True)
    vr = (flow * unit).sum(axis=1) / dt
    pc1 = np.column_stack([xyz, vr, rng.uniform(-20, 20, n)]).astype(np.float32)
    pc2 = np.column_stack([xyz + flow, np.zeros(n), rng.uniform(-20, 20, n)]).astype(np.float32)
    return pc1, pc2, T_21


def _tensors(pc1: np.ndarray, pc2: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.from_numpy(pc1)[None], torch.from_numpy(pc2)[None]


def test_the_default_config_writes_todays_dict_byte_for_byte() -> None:
    assert json.dumps(ModelConfig().to_dict()) == json.dumps(TODAY)
    assert ModelConfig.from_dict(TODAY) == ModelConfig()
    assert ModelConfig.from_dict(TODAY).rigid_prior == "none"


def test_the_prior_round_trips_and_a_bad_value_is_refused() -> None:
    d = PRIOR.to_dict()
    assert d["rigid_prior"] == "doppler"
    assert "frame_interval_s" not in d
    assert ModelConfig.from_dict(json.loads(json.dumps(d))) == PRIOR
    slow = dataclasses.replace(PRIOR, frame_interval_s=0.2)
    assert ModelConfig.from_dict(slow.to_dict()) == slow
    with pytest.raises(ModelConfigError, match="rigid_prior"):
        ModelConfig(rigid_prior="icp")
    with pytest.raises(ModelConfigError, match="frame_interval_s"):
        ModelConfig(frame_interval_s=0.0)


def test_a_default_model_ignores_the_interval() -> None:
    torch.manual_seed(0)
    model = build_model(TINY).eval()
    pc1, pc2 = _tensors(*_pair(1)[:2])
    with torch.no_grad():
        a, b = model(pc1, pc2), model(pc1, pc2, interval=0.37)
    assert torch.equal(a.flow, b.flow)
    assert torch.equal(a.R, b.R)


def test_with_the_prior_the_rigid_motion_is_the_classical_baselines() -> None:
    pc1, pc2, T_true = _pair(2)
    torch.manual_seed(0)
    model = build_model(PRIOR).eval()
    with torch.no_grad():
        out = model(*_tensors(pc1, pc2), interval=0.1)
    base = classical_flow(pc1, pc2, 0.1)
    T_model = se3(out.R[0].double().numpy(), out.t[0].double().numpy())
    np.testing.assert_allclose(T_model, base.T_21, atol=1e-6)
    np.testing.assert_allclose(base.T_21, T_true, atol=0.05)  # and it is near the truth
    static = out.is_static[0].numpy()
    np.testing.assert_allclose(out.flow[0].numpy()[static], base.flow[static], atol=1e-4)


def test_dynamic_points_keep_the_networks_motion_relative_to_its_own_rigid_fit() -> None:
    pc1, pc2, _ = _pair(3)
    torch.manual_seed(0)
    plain = build_model(dataclasses.replace(TINY, static_threshold=0.999)).eval()
    prior = build_model(dataclasses.replace(PRIOR, static_threshold=0.999)).eval()
    prior.load_state_dict(plain.state_dict())  # the option adds no weights
    t1, t2 = _tensors(pc1, pc2)
    with torch.no_grad():
        a, b = plain(t1, t2), prior(t1, t2, interval=0.1)
    dynamic = ~b.is_static[0]
    assert dynamic.any()
    assert torch.equal(a.coarse_flow, b.coarse_flow)
    assert torch.equal(a.is_static, b.is_static)
    expected = b.rigid_flow + a.coarse_flow - a.rigid_flow
    torch.testing.assert_close(b.flow[0][dynamic], expected[0][dynamic])
    torch.testing.assert_close(b.rigid_flow, rigid_flow(t1[..., :3], b.R, b.t))


def test_a_padded_batch_gets_each_pairs_own_prior_and_its_interval() -> None:
    (a1, a2, _), (b1, b2, _) = _pair(4, n=60), _pair(5, n=44, dt=0.2)
    pc1 = torch.zeros(2, 60, 5)
    pc2 = torch.zeros(2, 60, 5)
    pc1[0], pc2[0] = torch.from_numpy(a1), torch.from_numpy(a2)
    pc1[1, :44], pc2[1, :44] = torch.from_numpy(b1), torch.from_numpy(b2)
    mask = torch.zeros(2, 60, dtype=torch.bool)
    mask[0], mask[1, :44] = True, True
    model = build_model(PRIOR).eval()
    with torch.no_grad():
        out = model(pc1, pc2, mask, mask, interval=torch.tensor([0.1, 0.2]))
    for i, (p1, p2, dt) in enumerate([(a1, a2, 0.1), (b1, b2, 0.2)]):
        T = pair_transform(p1, p2, dt, DopplerConfig())[0]
        np.testing.assert_allclose(out.R[i].numpy(), T[:3, :3], atol=1e-6)
        np.testing.assert_allclose(out.t[i].numpy(), T[:3, 3], atol=1e-6)
    assert torch.all(out.flow[1, 44:] == 0)


def test_without_an_interval_the_prior_assumes_the_configured_one() -> None:
    pc1, pc2, _ = _pair(6, dt=0.2)
    model = build_model(dataclasses.replace(PRIOR, frame_interval_s=0.2)).eval()
    with torch.no_grad():
        out = model(*_tensors(pc1, pc2))
    T = pair_transform(pc1, pc2, 0.2, DopplerConfig())[0]
    np.testing.assert_allclose(out.t[0].numpy(), T[:3, 3], atol=1e-6)


def test_the_alignment_cost_is_bit_identical_to_the_summed_form() -> None:
    rng = np.random.default_rng(0)
    for n, m in [(1, 1), (37, 80), (250, 300)]:
        src, dst = rng.normal(0, 5, (n, 3)), rng.normal(0, 5, (m, 3))
        d2 = ((src[:, None, :] - dst[None, :, :]) ** 2).sum(-1).min(axis=1)
        for cap in (0.5, 1.0, 100.0):
            assert align_cost(src, dst, cap) == float(np.minimum(d2, cap * cap).mean())
