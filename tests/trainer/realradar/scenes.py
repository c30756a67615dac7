"""Synthetic real-format pairs with known flow, written as raflow-demo JSON files in tmp_path."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from radarflow.model import ModelConfig, build_model
from shared.geometry import se3, se3_inv, so3_exp, static_flow
from trainer.realradar import pair_dict
from trainer.training import save_checkpoint

TINY = ModelConfig(hidden=8, feat_dim=16, encoder_k=(4, 8), cost_k=8, local_k=4)


def motion(speed: float = 10.0, yaw_rate: float = 0.05, dt: float = 0.1) -> np.ndarray:
    """``T_21`` of a radar moving forward at ``speed`` m/s while turning at ``yaw_rate`` rad/s."""
    T_12 = se3(so3_exp(np.array([0.0, 0.0, yaw_rate * dt])), np.array([speed * dt, 0.0, 0.0]))
    return se3_inv(T_12)


def scene(
    seed: int, n: int = 48, dt: float = 0.1, n_dynamic: int = 6, speed: float = 10.0
) -> dict[str, np.ndarray | float]:
    """A pair: mostly static points, ``n_dynamic`` points on a target moving 1 m sideways.

    ``v_r`` is the exact radial velocity of each point's true motion (+ = receding).
    """
    rng = np.random.default_rng(seed)
    xyz = np.column_stack([rng.uniform(5, 40, n), rng.uniform(-10, 10, n), rng.uniform(-1, 2, n)])
    T_21 = motion(speed, dt=dt)
    flow = static_flow(T_21, xyz)
    static = np.ones(n, bool)
    static[:n_dynamic] = False
    flow[:n_dynamic] += np.array([0.0, 1.0, 0.0])
    unit = xyz / np.linalg.norm(xyz, axis=1, keepdims=True)
    vr = (flow * unit).sum(axis=1) / dt
    rcs = rng.uniform(-20, 20, n)
    pc1 = np.column_stack([xyz, vr, rcs])
    xyz2 = xyz + flow
    pc2 = np.column_stack([xyz2, np.zeros(n), rcs])
    return {"pc1": pc1, "pc2": pc2, "dt": dt, "T_12": se3_inv(T_21), "flow": flow, "static": static}


def write_pairs(folder: Path, seeds: range, truth: bool = False) -> Path:
    """One JSON pair file per seed in ``folder`` (``radar_seqs-9_samples-<seed>.json``)."""
    folder.mkdir(parents=True, exist_ok=True)
    for s in seeds:
        sc = scene(s)
        d = pair_dict(
            sc["pc1"],  # type: ignore[arg-type]
            sc["pc2"],  # type: ignore[arg-type]
            float(sc["dt"]),
            sc["T_12"],  # type: ignore[arg-type]
            sc["flow"] if truth else None,  # type: ignore[arg-type]
            sc["static"] if truth else None,  # type: ignore[arg-type]
        )
        (folder / f"radar_seqs-9_samples-{s}.json").write_text(json.dumps(d))
    return folder


def tiny_run(folder: Path, seed: int = 0) -> Path:
    """A freshly initialised tiny model saved as checkpoint ``best`` of run ``folder``."""
    torch.manual_seed(seed)
    model = build_model(TINY)
    optimizer = torch.optim.Adam(model.parameters())
    manifest = {"model_config": TINY.to_dict(), "train_config": {"supervision": "none"}, "step": 0}
    save_checkpoint(folder, "best", model, optimizer, manifest)
    return folder
