"""RadarFlowNet: shapes, masks, static/rigid switching, symmetry, validation, checkpoints."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file, save_file

from radarflow.model import (
    ModelConfig,
    ModelConfigError,
    ModelInputError,
    RadarFlowNet,
    build_model,
    count_parameters,
    normalize_points,
)
from shared.errors import ConfigError, InvalidInputError
from tests.radarflow.model.scenes import make_scene, pad

SMALL = ModelConfig(hidden=16, feat_dim=32)


def _model(config: ModelConfig = SMALL, seed: int = 0) -> RadarFlowNet:
    torch.manual_seed(seed)
    return build_model(config).eval()


def test_outputs_have_the_documented_shapes_and_ranges() -> None:
    scene = make_scene(batch=2, n_static=50, n_box=10)
    pc2 = scene.pc2[:, :40]  # frame 2 with a different point count
    with torch.no_grad():
        out = _model()(scene.pc1, pc2)
    B, N = scene.pc1.shape[:2]
    assert out.flow.shape == out.coarse_flow.shape == out.rigid_flow.shape == (B, N, 3)
    assert out.static_score.shape == out.static_logit.shape == out.is_static.shape == (B, N)
    assert out.R.shape == (B, 3, 3)
    assert out.t.shape == (B, 3)
    assert torch.all((out.static_score >= 0) & (out.static_score <= 1))
    assert torch.allclose(out.R @ out.R.mT, torch.eye(3).expand(B, 3, 3), atol=1e-5)
    assert torch.allclose(torch.linalg.det(out.R), torch.ones(B), atol=1e-5)
    expected_rigid = scene.pc1[..., :3] @ out.R.mT + out.t[:, None] - scene.pc1[..., :3]
    assert torch.allclose(out.rigid_flow, expected_rigid, atol=1e-5)


def test_padding_changes_no_output_of_the_real_points() -> None:
    scene = make_scene(batch=2, n_static=50, n_box=10, seed=4)
    model = _model()
    N = scene.pc1.shape[1]
    mask1 = torch.ones(2, N, dtype=torch.bool)
    mask1[1, N - 7 :] = False  # frame 1 of the second pair has 7 fewer real points
    with torch.no_grad():
        ref0 = model(scene.pc1[:1], scene.pc2[:1])
        ref1 = model(scene.pc1[1:, : N - 7], scene.pc2[1:, : N - 3])
        pc1 = pad(scene.pc1, N + 9, value=3.0)  # garbage near the real points
        pc2 = pad(scene.pc2, N + 5, value=-2.0)
        m1 = pad(mask1, N + 9, value=False)
        m2 = torch.zeros(2, N + 5, dtype=torch.bool)
        m2[0, :N], m2[1, : N - 3] = True, True
        out = model(pc1, pc2, m1, m2)
    for b, ref, n in ((0, ref0, N), (1, ref1, N - 7)):
        for name in ("flow", "coarse_flow", "static_score", "rigid_flow"):
            got = getattr(out, name)[b : b + 1, :n]
            assert torch.allclose(got, getattr(ref, name), atol=1e-5), name
        assert torch.allclose(out.R[b], ref.R[0], atol=1e-5)
        assert torch.allclose(out.t[b], ref.t[0], atol=1e-5)
    padded = ~m1
    assert torch.all(out.flow[padded] == 0)
    assert torch.all(out.static_score[padded] == 0)


def test_points_judged_static_take_the_rigid_flow_and_the_others_the_coarse_flow() -> None:
    scene = make_scene(batch=1, n_static=60, n_box=12, seed=5)
    model = _model()
    with torch.no_grad():
        out = model(scene.pc1, scene.pc2)
    threshold = model.config.static_threshold
    static = out.static_score > threshold
    assert torch.equal(out.is_static, static)
    assert torch.equal(out.flow[static], out.rigid_flow[static])
    assert torch.equal(out.flow[~static], out.coarse_flow[~static])


def test_outputs_follow_a_permutation_of_frame_1_and_ignore_one_of_frame_2() -> None:
    scene = make_scene(batch=1, n_static=40, n_box=8, seed=6)
    model = _model()
    perm1 = torch.randperm(scene.pc1.shape[1], generator=torch.Generator().manual_seed(0))
    perm2 = torch.randperm(scene.pc2.shape[1], generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        ref = model(scene.pc1, scene.pc2)
        out = model(scene.pc1[:, perm1], scene.pc2[:, perm2])
    assert torch.allclose(out.flow, ref.flow[:, perm1], atol=1e-5)
    assert torch.allclose(out.static_score, ref.static_score[:, perm1], atol=1e-6)
    assert torch.allclose(out.R, ref.R, atol=1e-5)
    assert torch.allclose(out.t, ref.t, atol=1e-5)


def test_gradients_are_finite_even_for_a_frame_with_no_real_points() -> None:
    scene = make_scene(batch=2, n_static=30, n_box=6, seed=7)
    model = _model()
    model.train()
    mask1 = torch.ones(scene.pc1.shape[:2], dtype=torch.bool)
    mask1[1] = False
    out = model(scene.pc1, scene.pc2, mask1, None)
    assert torch.allclose(out.R[1], torch.eye(3), atol=1e-6)
    loss = out.flow.square().sum() + out.R.sum() + out.t.sum() + out.static_logit.sum()
    loss.backward()
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    assert grads
    assert all(torch.isfinite(g).all() for g in grads)


@pytest.mark.parametrize(
    ("pc1", "pc2", "mask1"),
    [
        (torch.zeros(1, 10, 4), torch.zeros(1, 10, 5), None),
        (torch.zeros(10, 5), torch.zeros(1, 10, 5), None),
        (torch.zeros(1, 10, 5), torch.zeros(2, 10, 5), None),
        (torch.zeros(1, 10, 5, dtype=torch.int64), torch.zeros(1, 10, 5), None),
        (torch.zeros(1, 10, 5), torch.zeros(1, 10, 5), torch.ones(1, 10)),
        (torch.zeros(1, 10, 5), torch.zeros(1, 10, 5), torch.ones(1, 9, dtype=torch.bool)),
        (torch.zeros(1, 0, 5), torch.zeros(1, 10, 5), None),
    ],
)
def test_malformed_inputs_are_refused_with_an_input_error(
    pc1: torch.Tensor, pc2: torch.Tensor, mask1: torch.Tensor | None
) -> None:
    with pytest.raises(ModelInputError) as info:
        _model()(pc1, pc2, mask1)
    assert isinstance(info.value, InvalidInputError)


def test_count_parameters_counts_every_trainable_weight() -> None:
    model = build_model()
    total = sum(p.numel() for p in model.parameters())
    assert count_parameters(model) == total
    assert count_parameters(build_model(SMALL)) < total
    model.flow_head.requires_grad_(False)
    frozen = sum(p.numel() for p in model.flow_head.parameters())
    assert count_parameters(model) == total - frozen
    assert count_parameters(model, trainable_only=False) == total


def test_safetensors_checkpoint_round_trip_gives_identical_outputs(tmp_path: Path) -> None:
    scene = make_scene(batch=2, n_static=40, n_box=8, seed=8)
    config = ModelConfig(hidden=16, feat_dim=32, cost_k=12, encoder_radius=(1.5, 5.0))
    model = _model(config, seed=3)
    save_file(model.state_dict(), str(tmp_path / "model.safetensors"))
    (tmp_path / "manifest.json").write_text(json.dumps({"config": config.to_dict()}))

    manifest = json.loads((tmp_path / "manifest.json").read_text())
    rebuilt = build_model(ModelConfig.from_dict(manifest["config"])).eval()
    rebuilt.load_state_dict(load_file(str(tmp_path / "model.safetensors")))
    with torch.no_grad():
        a, b = model(scene.pc1, scene.pc2), rebuilt(scene.pc1, scene.pc2)
    for name in ("flow", "coarse_flow", "static_score", "static_logit", "R", "t", "rigid_flow"):
        assert torch.equal(getattr(a, name), getattr(b, name)), name


def test_config_round_trips_through_json() -> None:
    config = ModelConfig(encoder_k=(4, 8, 16), encoder_radius=(1.0, 2.0, 4.0), vr_scale=2.5)
    back = ModelConfig.from_dict(json.loads(json.dumps(config.to_dict())))
    assert back == config
    assert ModelConfig.from_dict(ModelConfig().to_dict()) == ModelConfig()


@pytest.mark.parametrize(
    "change",
    [
        {"schema_version": 99},
        {"colour": "red"},
        {"encoder_k": [8]},
        {"static_threshold": 1.5},
        {"xyz_scale": 0.0},
        {"feat_dim": "wide"},
    ],
)
def test_bad_configs_are_refused_with_a_config_error(change: dict[str, object]) -> None:
    data = {**ModelConfig().to_dict(), **change}
    with pytest.raises(ModelConfigError) as info:
        ModelConfig.from_dict(data)
    assert isinstance(info.value, ConfigError)


def test_normalisation_scales_each_field_as_configured() -> None:
    config = ModelConfig(xyz_scale=10.0, vr_scale=5.0, rcs_offset=-10.0, rcs_scale=20.0)
    raw = torch.tensor([[20.0, -10.0, 1.0, 2.5, 10.0]])
    expected = torch.tensor([[2.0, -1.0, 0.1, 0.5, 1.0]])
    assert torch.allclose(normalize_points(raw, config), expected)


@pytest.mark.parametrize("n", [1, 2, 5])
def test_clouds_smaller_than_the_neighbourhoods_work_with_finite_gradients(n: int) -> None:
    torch.manual_seed(n)
    model = build_model().train()
    out = model(torch.randn(2, n, 5) * 5, torch.randn(2, n + 1, 5) * 5)
    assert torch.isfinite(out.flow).all()
    (out.flow.sum() + out.R.sum() + out.static_logit.sum()).backward()
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)
