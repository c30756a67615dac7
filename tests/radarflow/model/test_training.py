"""A few optimisation steps of the model on the whole objective reduce the loss."""

from __future__ import annotations

import torch

from radarflow.losses import SupervisionTargets, VISCObjective, project
from radarflow.model import ModelConfig, build_model
from tests.radarflow.model.scenes import T_CAM_RADAR, make_scene

# A 64x48 camera (f = 40 px): pixel errors of the order of the other terms.
K_SMALL = torch.tensor([[40.0, 0.0, 32.0], [0.0, 40.0, 24.0], [0.0, 0.0, 1.0]])


def test_training_steps_on_a_moving_scene_with_a_moving_box_reduce_the_loss() -> None:
    # A static scene moved by a known ego-motion plus one box with its own velocity; the
    # pseudo-labels are exact. 30 Adam steps on one batch must make clear progress.
    scene = make_scene(batch=4, n_static=64, n_box=16, seed=11)
    mask1 = torch.ones(scene.pc1.shape[:2], dtype=torch.bool)
    mask1[3, -10:] = False  # one padded frame
    xyz = scene.pc1[..., :3]
    uv1, ok1 = project(xyz, K_SMALL[None], T_CAM_RADAR[None], 0.1)
    uv2, ok2 = project(xyz + scene.flow, K_SMALL[None], T_CAM_RADAR[None], 0.1)
    targets = SupervisionTargets(
        dt=scene.dt,
        R=scene.R,
        t=scene.t,
        dynamic=scene.dynamic,
        dyn_flow=scene.flow,
        dyn_selected=scene.dynamic & mask1,
        optical_flow=uv2 - uv1,
        optical_selected=scene.dynamic & ok1 & ok2 & mask1,
        K=K_SMALL,
        T_cam_radar=T_CAM_RADAR,
    )
    torch.manual_seed(0)
    model = build_model(ModelConfig(hidden=16, feat_dim=32))
    objective = VISCObjective()
    optimiser = torch.optim.Adam(model.parameters(), lr=3e-3)
    history = []
    for _ in range(30):
        result = objective(model(scene.pc1, scene.pc2, mask1), scene.pc1, scene.pc2, targets, mask1)
        optimiser.zero_grad()
        result.total.backward()
        optimiser.step()
        history.append({k: v.item() for k, v in {"total": result.total, **result.terms}.items()})
    first, last = history[0], history[-1]
    assert all(torch.isfinite(torch.tensor(list(h.values()))).all() for h in history)
    assert last["total"] < 0.7 * first["total"]
    for term in ("trans", "dyn", "seg", "self"):
        assert last[term] < first[term], term
