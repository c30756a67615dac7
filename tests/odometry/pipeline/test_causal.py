"""The paper's causal setting: ``causal_settings`` and ``visc eval odometry --causal``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from odometry.odometer import Odometer
from odometry.odometer.checkpoint import save_checkpoint
from odometry.odometer.model import InertialOdometer, OdometerConfig
from odometry.pipeline import run_odometry
from odometry.pipeline.causal import CAUSAL_STEP_VARIANCE_SCALES, causal_fusion, causal_settings
from odometry.settings import OdometrySettings
from shared.geometry import interpolate_poses
from shared.logs import read_log
from visc.cli import main

KEYS = {"rte_m", "rae_deg", "ate_m", "drift_pct"}


def test_causal_settings_make_a_fixed_lag_vio_and_keep_the_rest() -> None:
    base = OdometrySettings()
    causal = causal_settings(base, use_doppler=False)
    assert causal.vio.causal_output
    assert causal.vio.update_every == 1
    assert causal.vio.final_batch_iterations == 0
    assert not causal.vio.covariances
    assert not causal.use_doppler
    assert causal_settings(base).use_doppler
    assert causal.vio_step_variance_scale == CAUSAL_STEP_VARIANCE_SCALES[False]
    assert causal.tracker == base.tracker
    assert causal.vio.imu == base.vio.imu
    assert not base.vio.causal_output  # the labeler's own VIO keeps its hindsight


def test_causal_eval_has_todays_keys_and_differs_from_the_hindsight_vio(
    sim_log: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    mcap, truth = sim_log
    args = ["eval", "odometry", str(mcap), "--gt", str(truth), "--without-doppler", "--json"]
    assert main([*args, "--causal"]) == 0
    causal = json.loads(capsys.readouterr().out)
    assert set(causal) == {"imu", "vio"}  # no *_nodoppler rows: the causal run is without it
    assert all(set(row) >= KEYS for row in causal.values())
    assert causal["vio"]["ate_m"] < 0.2
    assert main(args) == 0
    hindsight = json.loads(capsys.readouterr().out)
    assert causal["vio"]["rte_m"] != hindsight["vio_nodoppler"]["rte_m"]


def test_causal_eval_with_an_odometer_adds_odometer_and_fused(
    sim_log: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mcap, truth = sim_log
    torch.manual_seed(0)
    ckpt = tmp_path / "odometer"
    save_checkpoint(ckpt, InertialOdometer(OdometerConfig()), None, {})
    args = ["eval", "odometry", str(mcap), "--gt", str(truth), "--odometer", str(ckpt)]
    assert main([*args, "--causal", "--without-doppler", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) == {"imu", "vio", "odometer", "fused"}
    assert all(set(row) >= KEYS for row in doc.values())
    # an untrained network: covariance matching leaves the causal VIO's increments in charge
    assert doc["fused"]["rte_m"] <= 1.05 * doc["vio"]["rte_m"]


def test_the_causal_pipeline_fuses_with_the_bridged_stage_b(sim_log: tuple[Path, Path]) -> None:
    mcap, _ = sim_log
    torch.manual_seed(0)
    odometer = Odometer(InertialOdometer(OdometerConfig()))
    log = read_log(mcap)
    settings = causal_settings(OdometrySettings(), use_doppler=False)
    result = run_odometry(log, settings, odometer)
    vio = result.vio
    network = odometer.predict(log.imu, vio.t_ns, vio.T_world_body)
    positions, step_var = causal_fusion(log.imu, vio, network, settings)
    T = vio.T_world_body.copy()
    T[:, :3, 3] = positions
    assert np.allclose(result.trajectories["fused"], interpolate_poses(vio.t_ns, T, result.t_ns))
    assert step_var.shape == (len(vio.t_ns) - 1, 3)
    assert (step_var > 0).all()
    # an untrained network's translations are far off the bridged steps: gated out, so the
    # fused track is the bridged one without it
    alone, _ = causal_fusion(log.imu, vio, None, settings)
    assert np.abs(positions - alone).max() < 1e-3
