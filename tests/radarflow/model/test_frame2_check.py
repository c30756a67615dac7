"""The checked prior with the frame-2 check (``rigid_prior == "checked-frame2"``): on a pair that
took the classical transform, a dynamic point keeps its own motion only where that motion puts
it nearer to frame 2 than the rigid flow does; elsewhere the model is ``"checked"``."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import torch

from radarflow.model import ModelConfig, RadarFlowNet, build_model
from radarflow.model.choice import frame2_supported
from shared.geometry import se3, se3_inv, so3_exp, static_flow

TINY = ModelConfig(hidden=8, feat_dim=16, encoder_k=(4, 8), cost_k=8, local_k=4)
DT = 0.1


def _turning_pair(seed: int, n: int = 80, movers: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """A radar at 10 m/s turning 1.5° over walls 5-40 m ahead; ``movers`` points recede 1 m."""
    rng = np.random.default_rng(seed)
    xyz = np.column_stack([rng.uniform(5, 40, n), rng.uniform(-12, 12, n), rng.uniform(-1, 2, n)])
    T_21 = se3_inv(se3(so3_exp(np.array([0.0, 0.0, np.radians(1.5)])), np.array([1.0, 0, 0])))
    flow = static_flow(T_21, xyz)
    unit = xyz / np.linalg.norm(xyz, axis=1, keepdims=True)
    flow[:movers] += unit[:movers]
    vr = (flow * unit).sum(axis=1) / DT
    pc1 = np.column_stack([xyz, vr, rng.uniform(-20, 20, n)]).astype(np.float32)
    pc2 = np.column_stack([xyz + flow, np.zeros(n), rng.uniform(-20, 20, n)]).astype(np.float32)
    return pc1, pc2


def _models(seed: int) -> tuple[RadarFlowNet, RadarFlowNet]:
    """The same untrained weights under ``"checked"`` and ``"checked-frame2"``; scores never
    pass the threshold, so the network alone calls every point dynamic."""
    torch.manual_seed(seed)
    base = dataclasses.replace(TINY, static_threshold=0.999)
    checked = build_model(dataclasses.replace(base, rigid_prior="checked")).eval()
    frame2 = build_model(dataclasses.replace(base, rigid_prior="checked-frame2")).eval()
    frame2.load_state_dict(checked.state_dict())  # the option adds no weights
    return checked, frame2


def _nearest(points: np.ndarray, cloud: np.ndarray) -> np.ndarray:
    return np.sqrt(((points[:, None, :] - cloud[None, :, :]) ** 2).sum(-1).min(1))


def test_a_motion_is_supported_only_where_it_lands_strictly_nearer_to_frame_2() -> None:
    xyz1 = torch.zeros(1, 3, 3)
    xyz2 = torch.tensor([[[1.0, 0, 0], [50.0, 0, 0], [-0.5, 0, 0]]])
    rigid = torch.zeros(1, 3, 3)
    moving = torch.tensor([[[1.0, 0, 0], [0.2, 0, 0], [0.0, 0, 0]]])
    mask2 = torch.tensor([[True, True, False]])  # the point at -0.5 is padding: never matched
    seen = frame2_supported(xyz1, moving, rigid, xyz2, mask2)
    # Onto a frame-2 point: supported; nearer but by less: still supported; no motion: a tie.
    assert seen.tolist() == [[True, True, False]]
    assert not frame2_supported(xyz1, moving, rigid, -xyz2, mask2)[0, 0]  # moved away from it


def test_the_value_round_trips_and_a_default_manifest_keeps_its_keys() -> None:
    config = dataclasses.replace(TINY, rigid_prior="checked-frame2")
    d = config.to_dict()
    assert d["rigid_prior"] == "checked-frame2"
    assert ModelConfig.from_dict(json.loads(json.dumps(d))) == config
    assert "rigid_prior" not in ModelConfig().to_dict()


def test_on_a_pair_that_took_the_classical_motion_only_supported_movers_keep_their_motion() -> None:
    pc1, pc2 = _turning_pair(7)
    checked, frame2 = _models(0)
    t1, t2 = torch.from_numpy(pc1)[None], torch.from_numpy(pc2)[None]
    with torch.no_grad():
        a, b = checked(t1, t2, interval=DT), frame2(t1, t2, interval=DT)
    assert torch.equal(a.R, b.R)  # the same (classical) rigid motion
    assert torch.equal(a.t, b.t)
    torch.testing.assert_close(a.rigid_flow, b.rigid_flow)
    dyn_a, dyn_b = ~a.is_static[0].numpy(), ~b.is_static[0].numpy()
    assert dyn_a[:10].all()  # "checked": the Doppler's movers
    assert not dyn_a[10:].any()
    xyz = pc1[:, :3].astype(np.float64)
    q = pc2[:, :3].astype(np.float64)
    own = _nearest(xyz + a.flow[0].double().numpy(), q)
    rigid = _nearest(xyz + a.rigid_flow[0].double().numpy(), q)
    np.testing.assert_array_equal(dyn_b, dyn_a & (own < rigid))
    assert 0 < dyn_b.sum() < dyn_a.sum()  # this seed's untrained motion: some kept, some not
    static = ~dyn_b
    torch.testing.assert_close(b.flow[0][static], b.rigid_flow[0][static])
    torch.testing.assert_close(b.flow[0][~static], a.flow[0][~static])


def test_where_the_networks_motion_is_kept_it_is_the_checked_prior() -> None:
    pc1, pc2 = _turning_pair(8)
    pc2[:, 0] += 100.0  # frame 2 out of reach: no transform aligns better, the network's stays
    checked, frame2 = _models(1)
    t1, t2 = torch.from_numpy(pc1)[None], torch.from_numpy(pc2)[None]
    with torch.no_grad():
        a, b = checked(t1, t2, interval=DT), frame2(t1, t2, interval=DT)
    assert (~a.is_static).any()
    for field in ("flow", "R", "t", "is_static"):
        assert torch.equal(getattr(a, field), getattr(b, field)), field
