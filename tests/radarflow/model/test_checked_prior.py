"""The checked rigid prior (``ModelConfig.rigid_prior == "checked"``): the network's rigid motion
unless the classical transform aligns the Doppler-static points clearly better, and a point the
chosen motion's Doppler explains is static."""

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
    checked_prior,
    choose_rigid,
    doppler_residual,
    rigid_flow,
)
from radarflow.model.doppler import DopplerConfig, pair_transform
from radarflow.model.rigid import classical_fits
from shared.geometry import se3, se3_inv, so3_exp, static_flow

TINY = ModelConfig(hidden=8, feat_dim=16, encoder_k=(4, 8), cost_k=8, local_k=4)
CHECKED = dataclasses.replace(TINY, rigid_prior="checked")
DT = 0.1


def _turning_pair(
    seed: int, n: int = 80, movers: int = 10
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A radar at 10 m/s turning 1.5° over walls 5-40 m ahead; ``movers`` points recede 1 m."""
    rng = np.random.default_rng(seed)
    xyz = np.column_stack([rng.uniform(5, 40, n), rng.uniform(-12, 12, n), rng.uniform(-1, 2, n)])
    T_21 = se3_inv(se3(so3_exp(np.array([0.0, 0.0, np.radians(1.5)])), np.array([1.0, 0, 0])))
    flow = static_flow(T_21, xyz)
    unit = xyz / np.linalg.norm(xyz, axis=1, keepdims=True)
    flow[:movers] += unit[:movers]  # moving straight away from the radar: Doppler sees it all
    vr = (flow * unit).sum(axis=1) / DT
    pc1 = np.column_stack([xyz, vr, rng.uniform(-20, 20, n)]).astype(np.float32)
    pc2 = np.column_stack([xyz + flow, np.zeros(n), rng.uniform(-20, 20, n)]).astype(np.float32)
    return pc1, pc2, T_21


def _no_turn(T_21: np.ndarray) -> np.ndarray:
    """``T_21`` with its rotation dropped: what a rigid head that never turns gives."""
    return se3(np.eye(3), T_21[:3, 3])


def test_the_checked_prior_round_trips_and_bad_constants_are_refused() -> None:
    d = CHECKED.to_dict()
    assert d["rigid_prior"] == "checked"
    assert "prior_margin" not in d  # defaults are not written
    assert "doppler_static_mps" not in d
    assert ModelConfig.from_dict(json.loads(json.dumps(d))) == CHECKED
    tight = dataclasses.replace(CHECKED, prior_margin=0.2, doppler_static_mps=0.0)
    assert ModelConfig.from_dict(tight.to_dict()) == tight
    assert "prior_margin" not in ModelConfig().to_dict()
    with pytest.raises(ModelConfigError, match="prior_margin"):
        ModelConfig(prior_margin=1.0)
    with pytest.raises(ModelConfigError, match="doppler_static_mps"):
        ModelConfig(doppler_static_mps=-0.1)


def test_a_rigid_motion_that_misses_the_turn_is_replaced_by_the_classical_one() -> None:
    pc1, pc2, T_true = _turning_pair(1)
    T, use = choose_rigid(pc1, pc2, DT, _no_turn(T_true), 0.05, DopplerConfig())
    assert use
    np.testing.assert_array_equal(T, pair_transform(pc1, pc2, DT, DopplerConfig())[0])
    np.testing.assert_allclose(T, T_true, atol=0.05)


def test_a_rigid_motion_that_aligns_as_well_as_the_classical_one_is_kept() -> None:
    pc1, pc2, T_true = _turning_pair(2)
    T, use = choose_rigid(pc1, pc2, DT, T_true, 0.05, DopplerConfig())
    assert not use
    np.testing.assert_array_equal(T, T_true)
    # The margin is what keeps it: with none, the grid's own optimum may still win on a tie.
    always = choose_rigid(pc1, pc2, DT, _no_turn(T_true), 0.0, DopplerConfig())[1]
    assert always


def test_without_a_doppler_fit_the_networks_motion_is_kept() -> None:
    pc1, pc2, T_true = _turning_pair(3, n=2, movers=0)  # two points fix no velocity
    T, use = choose_rigid(pc1, pc2, DT, _no_turn(T_true), 0.05, DopplerConfig())
    assert not use
    np.testing.assert_array_equal(T, _no_turn(T_true))


def test_the_batch_check_keeps_the_networks_tensors_and_their_gradient() -> None:
    (a1, a2, Ta), (b1, b2, Tb) = _turning_pair(4), _turning_pair(5, n=60)
    pc1 = torch.zeros(2, 80, 5, dtype=torch.float64)
    pc2 = torch.zeros(2, 80, 5, dtype=torch.float64)
    pc1[0], pc2[0] = torch.from_numpy(a1), torch.from_numpy(a2)
    pc1[1, :60], pc2[1, :60] = torch.from_numpy(b1), torch.from_numpy(b2)
    mask = torch.zeros(2, 80, dtype=torch.bool)
    mask[0], mask[1, :60] = True, True
    # Pair 0: the network has the true motion; pair 1: it misses the turn.
    R_net = torch.from_numpy(np.stack([Ta[:3, :3], np.eye(3)])).requires_grad_()
    t_net = torch.from_numpy(np.stack([Ta[:3, 3], Tb[:3, 3]])).requires_grad_()
    R, t, use = checked_prior(pc1, pc2, mask, mask, torch.full((2,), DT), R_net, t_net, 0.05)
    assert use.tolist() == [False, True]
    T_b = pair_transform(b1, b2, DT, DopplerConfig())[0]
    np.testing.assert_allclose(R[1].detach().numpy(), T_b[:3, :3], atol=1e-12)
    (R.sum() + t.sum()).backward()
    assert R_net.grad is not None
    assert t_net.grad is not None
    assert torch.all(R_net.grad[0] == 1)  # trusted: the network's own tensor
    assert torch.all(R_net.grad[1] == 0)  # replaced: no gradient through the classical one
    # The classical fits made once beforehand (as the refinement's second start shares them)
    # give the same choice, bit for bit.
    fits = classical_fits(pc1, pc2, mask, mask, torch.full((2,), DT))
    np.testing.assert_allclose(fits[1][0], T_b, atol=1e-6)  # (a float32 interval here)
    again = checked_prior(pc1, pc2, mask, mask, torch.full((2,), DT), R_net, t_net, 0.05, fits=fits)
    assert torch.equal(again[0], R)
    assert torch.equal(again[1], t)
    assert torch.equal(again[2], use)


def test_the_doppler_residual_is_each_points_own_radial_velocity() -> None:
    pc1, _, T_true = _turning_pair(6)
    T = torch.from_numpy(T_true)[None]
    resid = doppler_residual(torch.from_numpy(pc1.astype(np.float64))[None], T[:, :3, :3],
                             T[:, :3, 3], torch.tensor([DT]))[0].numpy()  # fmt: skip
    # Static points: Doppler and motion agree, up to the turn's second-order radial term (the
    # fixture's v_r is the displacement over the frame, not the instantaneous velocity).
    assert np.abs(resid[10:]).max() < 0.3
    np.testing.assert_allclose(resid[:10], 1.0 / DT, atol=0.3)  # movers recede 1 m per frame


def _plain_and_checked(
    rigid_prior: str, threshold: float = 0.5, seed: int = 0
) -> tuple[RadarFlowNet, RadarFlowNet]:
    """An untrained default model and the same weights under ``rigid_prior``."""
    torch.manual_seed(seed)
    plain = build_model(dataclasses.replace(TINY, static_threshold=threshold)).eval()
    config = dataclasses.replace(TINY, static_threshold=threshold, rigid_prior=rigid_prior)
    checked = build_model(config).eval()
    checked.load_state_dict(plain.state_dict())  # the option adds no weights
    return plain, checked


@pytest.mark.parametrize("rigid_prior", ["checked", "checked-radial"])
def test_points_the_chosen_motion_explains_are_static_and_take_its_rigid_flow(
    rigid_prior: str,
) -> None:
    pc1, pc2, T_true = _turning_pair(7)
    # Scores never pass the threshold: the network alone would call every point dynamic.
    plain, checked = _plain_and_checked(rigid_prior, threshold=0.999)
    t1, t2 = torch.from_numpy(pc1)[None], torch.from_numpy(pc2)[None]
    with torch.no_grad():
        a, b = plain(t1, t2), checked(t1, t2, interval=DT)
    assert not a.is_static.any()
    T = se3(b.R[0].double().numpy(), b.t[0].double().numpy())
    np.testing.assert_allclose(T, T_true, atol=0.05)  # the untrained head's motion was replaced
    static = b.is_static[0].numpy()
    assert static[10:].all()
    assert not static[:10].any()  # the receding movers stay dynamic
    torch.testing.assert_close(b.rigid_flow, rigid_flow(t1[..., :3], b.R, b.t))
    torch.testing.assert_close(b.flow[0][static], b.rigid_flow[0][static])
    # A mover's own motion is the network's coarse flow relative to its own rigid fit, ...
    own = (b.flow - b.rigid_flow)[0][~static].double().numpy()
    relative = (a.coarse_flow - a.rigid_flow)[0][~static].double().numpy()
    if rigid_prior == "checked":
        np.testing.assert_allclose(own, relative, atol=1e-5)
        return
    # ... with "checked-radial" only tangentially: radially it is what its Doppler measures
    # (1 m away from the radar).
    d = pc1[:10, :3] / np.linalg.norm(pc1[:10, :3], axis=1, keepdims=True)
    radial = (own * d).sum(axis=1)
    np.testing.assert_allclose(radial, 1.0, atol=0.03)
    tangential = relative - (relative * d).sum(axis=1, keepdims=True) * d
    np.testing.assert_allclose(own - radial[:, None] * d, tangential, atol=1e-5)


@pytest.mark.parametrize("rigid_prior", ["checked", "checked-radial"])
def test_a_model_whose_motion_is_trusted_gives_todays_flow_where_it_calls_points_static(
    rigid_prior: str,
) -> None:
    pc1, pc2, _ = _turning_pair(8)
    pc2[:, 0] += 100.0  # frame 2 out of reach: no transform aligns better, the network's stays
    plain, checked = _plain_and_checked(rigid_prior, seed=1)
    t1, t2 = torch.from_numpy(pc1)[None], torch.from_numpy(pc2)[None]
    with torch.no_grad():
        a, b = plain(t1, t2), checked(t1, t2, interval=DT)
    assert torch.equal(a.R, b.R)
    assert torch.equal(a.t, b.t)
    assert torch.all(b.is_static | ~a.is_static)  # only more points are static
    torch.testing.assert_close(b.flow[b.is_static], a.rigid_flow[b.is_static])
    dynamic = ~b.is_static[0]
    assert dynamic.any()
    if rigid_prior == "checked":  # dynamic points: the coarse flow, as without the prior
        torch.testing.assert_close(b.flow[0][dynamic], a.flow[0][dynamic])
        return
    # "checked-radial": the network's rigid flow plus a motion whose radial part is the Doppler's.
    own = (b.flow - a.rigid_flow)[0][dynamic].double().numpy()
    xyz = pc1[dynamic.numpy(), :3].astype(np.float64)
    d = xyz / np.linalg.norm(xyz, axis=1, keepdims=True)
    T = se3(a.R[0].double().numpy(), a.t[0].double().numpy())
    v = -(T[:3, :3].T @ T[:3, 3]) / DT  # the radar velocity the network's motion implies
    resid = pc1[dynamic.numpy(), 3] + d @ v
    np.testing.assert_allclose((own * d).sum(axis=1), resid * DT, atol=1e-4)


@pytest.mark.parametrize("rigid_prior", ["checked", "checked-radial"])
def test_a_padded_batch_gives_each_pair_what_it_gets_alone(rigid_prior: str) -> None:
    (a1, a2, _), (b1, b2, _) = _turning_pair(9), _turning_pair(10, n=60)
    b2[:, 0] += 100.0  # pair b keeps the network's motion, pair a takes the classical one
    _, model = _plain_and_checked(rigid_prior, seed=2)
    pc1, pc2 = torch.zeros(2, 80, 5), torch.zeros(2, 80, 5)
    pc1[0], pc2[0] = torch.from_numpy(a1), torch.from_numpy(a2)
    pc1[1, :60], pc2[1, :60] = torch.from_numpy(b1), torch.from_numpy(b2)
    mask = torch.zeros(2, 80, dtype=torch.bool)
    mask[0], mask[1, :60] = True, True
    with torch.no_grad():
        both = model(pc1, pc2, mask, mask, interval=torch.tensor([DT, DT]))
        alone = [model(torch.from_numpy(p1)[None], torch.from_numpy(p2)[None], interval=DT)
                 for p1, p2 in ((a1, a2), (b1, b2))]  # fmt: skip
    for i, (out, n) in enumerate(zip(alone, (80, 60), strict=True)):
        torch.testing.assert_close(both.R[i], out.R[0], atol=1e-5, rtol=0)
        torch.testing.assert_close(both.flow[i, :n], out.flow[0], atol=1e-4, rtol=0)
        assert torch.equal(both.is_static[i, :n], out.is_static[0])
    assert torch.all(both.flow[1, 60:] == 0)
    assert not both.is_static[1, 60:].any()
    T_a = pair_transform(a1, a2, DT, DopplerConfig())[0]
    np.testing.assert_allclose(both.R[0].numpy(), T_a[:3, :3], atol=1e-6)  # the classical one
    T_b = pair_transform(b1, b2, DT, DopplerConfig())[0]
    assert not np.allclose(both.R[1].numpy(), T_b[:3, :3], atol=1e-4)  # the network's own
