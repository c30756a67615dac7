"""L_flow (Eq. 9) and the whole objective: composition, optional targets, configuration."""

from __future__ import annotations

import json

import pytest
import torch

from radarflow.losses import (
    FlowLoss,
    LossConfig,
    LossConfigError,
    LossInputError,
    SelfSupervisedConfig,
    SupervisionTargets,
    VISCObjective,
    project,
)
from radarflow.model import ModelConfig, build_model
from shared.errors import ConfigError
from tests.radarflow.model.scenes import T_CAM_RADAR, K, make_scene


def _optical(xyz: torch.Tensor, flow: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    uv1, ok1 = project(xyz, K[None], T_CAM_RADAR[None], 0.1)
    uv2, ok2 = project(xyz + flow, K[None], T_CAM_RADAR[None], 0.1)
    return uv2 - uv1, ok1 & ok2


def test_l_flow_is_a_tenth_of_l_opt_plus_l_self_plus_l_dyn() -> None:
    scene = make_scene(batch=2, seed=1)
    xyz1, xyz2 = scene.pc1[..., :3], scene.pc2[..., :3]
    target, ok = _optical(xyz1, scene.flow)
    coarse = scene.flow + 0.1 * torch.randn_like(scene.flow)
    final = scene.flow + 0.05 * torch.randn_like(scene.flow)
    result = FlowLoss()(
        flow=final,
        coarse_flow=coarse,
        pc1=xyz1,
        pc2=xyz2,
        radial_velocity=scene.pc1[..., 3],
        dt=scene.dt,
        dyn_flow=scene.flow,
        dyn_selected=scene.dynamic,
        optical_flow=target,
        optical_selected=scene.dynamic & ok,
        K=K,
        T_cam_radar=T_CAM_RADAR,
    )
    t = result.terms
    assert t["opt"].item() > 0
    assert t["dyn"].item() > 0
    assert t["self"].item() > 0
    expected = 0.1 * t["opt"] + t["self"] + t["dyn"]
    assert result.total.item() == pytest.approx(expected.item(), rel=1e-6)
    assert t["self"].item() == pytest.approx(
        (t["chamfer"] + t["smooth"] + t["radial"]).item(), rel=1e-6
    )


def test_l_flow_without_supervision_is_l_self_and_needs_camera_models_for_l_opt() -> None:
    scene = make_scene(batch=1, seed=2)
    xyz1, xyz2 = scene.pc1[..., :3], scene.pc2[..., :3]
    common = {
        "flow": scene.flow,
        "coarse_flow": scene.flow,
        "pc1": xyz1,
        "pc2": xyz2,
        "radial_velocity": scene.pc1[..., 3],
        "dt": scene.dt,
    }
    result = FlowLoss()(**common)
    assert result.terms["opt"].item() == 0.0
    assert result.terms["dyn"].item() == 0.0
    assert result.total.item() == pytest.approx(result.terms["self"].item())
    with pytest.raises(LossInputError):
        FlowLoss()(
            **common, optical_flow=torch.zeros(1, xyz1.shape[1], 2), optical_selected=scene.dynamic
        )


def test_objective_adds_weighted_transform_and_segmentation_terms() -> None:
    scene = make_scene(batch=2, seed=3)
    torch.manual_seed(0)
    model = build_model(ModelConfig(hidden=16, feat_dim=32))
    out = model(scene.pc1, scene.pc2)
    target, ok = _optical(scene.pc1[..., :3], scene.flow)
    targets = SupervisionTargets(
        dt=scene.dt,
        R=scene.R,
        t=scene.t,
        dynamic=scene.dynamic,
        dyn_flow=scene.flow,
        dyn_selected=scene.dynamic,
        optical_flow=target,
        optical_selected=scene.dynamic & ok,
        K=K,
        T_cam_radar=T_CAM_RADAR,
    )
    config = LossConfig(trans_weight=2.0, seg_weight=0.5)
    result = VISCObjective(config)(out, scene.pc1, scene.pc2, targets)
    t = result.terms
    expected = t["flow"] + 2.0 * t["trans"] + 0.5 * t["seg"]
    assert result.total.item() == pytest.approx(expected.item(), rel=1e-6)
    assert all(v.item() > 0 for k, v in t.items() if k in ("flow", "trans", "seg", "opt", "dyn"))
    result.total.backward()
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    assert grads
    assert all(torch.isfinite(g).all() for g in grads)


def test_objective_with_only_the_interval_is_self_supervised() -> None:
    scene = make_scene(batch=1, seed=4)
    torch.manual_seed(0)
    out = build_model(ModelConfig(hidden=16, feat_dim=32))(scene.pc1, scene.pc2)
    result = VISCObjective()(out, scene.pc1, scene.pc2, SupervisionTargets(dt=scene.dt))
    assert result.terms["trans"].item() == 0.0
    assert result.terms["seg"].item() == 0.0
    assert result.total.item() == pytest.approx(result.terms["self"].item(), rel=1e-6)


def test_loss_config_defaults_are_the_papers_and_round_trip_through_json() -> None:
    config = LossConfig()
    assert config.lambda_opt == 0.1
    s = config.self_supervised
    assert (s.kde_bandwidth, s.inlier_density, s.chamfer_margin) == (1.0, 0.005, 0.01)
    assert (s.smooth_neighbours, s.smooth_alpha) == (8, 0.5)
    assert (s.chamfer_weight, s.smooth_weight, s.radial_weight) == (1.0, 1.0, 1.0)
    custom = LossConfig(
        lambda_opt=0.2, self_supervised=SelfSupervisedConfig(smooth_kernel="gaussian")
    )
    assert LossConfig.from_dict(json.loads(json.dumps(custom.to_dict()))) == custom


def test_version_1_loss_configs_load_with_l_opt_in_pixels() -> None:
    old = LossConfig.from_dict({"schema_version": 1, "lambda_opt": 0.1})
    assert old.opt_normalisation == "pixels"
    assert LossConfig().opt_normalisation == "metric"


@pytest.mark.parametrize(
    "data",
    [
        {"schema_version": 3},
        {"schema_version": 2, "opt_normalisation": "inches"},
        {"schema_version": 1, "lambda": 0.1},
        {"schema_version": 1, "lambda_opt": -1.0},
        {"schema_version": 1, "self_supervised": {"smooth_kernel": "box"}},
    ],
)
def test_bad_loss_configs_are_refused(data: dict[str, object]) -> None:
    with pytest.raises(LossConfigError) as info:
        LossConfig.from_dict(data)
    assert isinstance(info.value, ConfigError)


def test_l_dyn_that_needs_optical_flow_leaves_out_the_movers_the_camera_did_not_track() -> None:
    scene = make_scene(batch=2, seed=3)
    xyz1, xyz2 = scene.pc1[..., :3], scene.pc2[..., :3]
    target, ok = _optical(xyz1, scene.flow)
    seen = scene.dynamic & ok
    seen[:, ::2] = False  # every other point loses its optical-flow target
    coarse = scene.flow + 0.1 * torch.randn_like(scene.flow)
    common = {
        "flow": scene.flow,
        "coarse_flow": coarse,
        "pc1": xyz1,
        "pc2": xyz2,
        "radial_velocity": scene.pc1[..., 3],
        "dt": scene.dt,
        "dyn_flow": scene.flow,
        "optical_flow": target,
        "optical_selected": seen,
        "K": K,
        "T_cam_radar": T_CAM_RADAR,
    }
    needs = FlowLoss(LossConfig(dyn_needs_optical=True))
    plain = FlowLoss()
    assert seen.any()
    assert (scene.dynamic & ~seen).any()
    only_seen = plain(**common, dyn_selected=seen).terms["dyn"]
    every = plain(**common, dyn_selected=scene.dynamic).terms["dyn"]
    assert needs(**common, dyn_selected=scene.dynamic).terms["dyn"].item() == pytest.approx(
        only_seen.item(), rel=1e-6
    )
    assert every.item() != pytest.approx(only_seen.item(), rel=1e-3)
    no_camera = {**common, "optical_flow": None, "optical_selected": None}
    assert needs(**no_camera, dyn_selected=scene.dynamic).terms["dyn"].item() == 0.0


def test_dyn_needs_optical_is_written_only_when_on() -> None:
    assert "dyn_needs_optical" not in LossConfig().to_dict()
    on = LossConfig(dyn_needs_optical=True)
    assert on.to_dict()["dyn_needs_optical"] is True
    assert LossConfig.from_dict(json.loads(json.dumps(on.to_dict()))) == on
    assert LossConfig.from_dict(LossConfig().to_dict()) == LossConfig()
