"""The paper's causal setting: ``causal_settings`` and ``visc eval odometry --causal``."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from odometry.odometer import Odometer, OdometerOutput
from odometry.odometer.checkpoint import save_checkpoint
from odometry.odometer.model import InertialOdometer, OdometerConfig
from odometry.pipeline import run_odometry
from odometry.pipeline.causal import (
    CAUSAL_ACCEL_BIAS_PRIOR_SIGMA,
    CAUSAL_LAG_S,
    CAUSAL_STEP_VARIANCE_SCALES,
    CAUSAL_WINDOW_S,
    causal_fusion,
    causal_settings,
    fitted_constant,
)
from odometry.pipeline.causal import (
    CAUSAL_BRIDGE_VELOCITY_SIGMA_MS as VELOCITY_SIGMAS,
)
from odometry.pipeline.causal import (
    CAUSAL_POSITION_SIGMA_M as POSITION_SIGMAS,
)
from odometry.settings import OdometrySettings
from odometry.vio import LaggedStates, VioTrajectory
from shared.geometry import interpolate_poses
from shared.logs import ImuSeries, read_log
from visc.cli import main

KEYS = {"rte_m", "rae_deg", "ate_m", "drift_pct"}


def test_causal_settings_make_a_fixed_lag_vio_and_keep_the_rest() -> None:
    base = OdometrySettings()
    causal = causal_settings(base, use_doppler=False)
    assert causal.vio.causal_output
    assert causal.vio.update_every == 1
    assert causal.vio.causal_lag_s == CAUSAL_LAG_S
    assert causal_settings(base, lag_s=0.0).vio.causal_lag_s == 0.0
    assert causal.vio.final_batch_iterations == 0
    assert not causal.vio.covariances
    assert not causal.use_doppler
    assert causal_settings(base).use_doppler
    assert causal.vio_step_variance_scale == CAUSAL_STEP_VARIANCE_SCALES[False]
    assert causal.tracker == base.tracker
    # without Doppler the window's start holds the accelerometer bias tighter, nothing else
    sigma = CAUSAL_ACCEL_BIAS_PRIOR_SIGMA[False]
    assert causal.vio.imu == base.vio.imu.model_copy(update={"accel_bias_prior_sigma": sigma})
    assert sigma < base.vio.imu.accel_bias_prior_sigma
    assert causal_settings(base).vio.imu == base.vio.imu
    # and its window is longer; with Doppler it is the settings' own
    assert causal.vio.window_s == CAUSAL_WINDOW_S[False] > base.vio.window_s
    assert causal_settings(base).vio.window_s == base.vio.window_s
    assert not base.vio.causal_output  # the labeler's own VIO keeps its hindsight


def test_a_lag_longer_than_the_window_lengthens_the_causal_window_only(
    sim_log: tuple[Path, Path],
) -> None:
    base = OdometrySettings()
    assert causal_settings(base, lag_s=0.5).vio.window_s == base.vio.window_s
    long = causal_settings(base, use_doppler=False, lag_s=base.vio.window_s + 1.0)
    assert long.vio.window_s == long.vio.causal_lag_s == base.vio.window_s + 1.0
    assert OdometrySettings().vio.window_s == base.vio.window_s  # the labeler's stays
    vio = run_odometry(read_log(sim_log[0]), long).vio
    assert vio.lagged is not None
    latency_s = (vio.lagged.solved_ns - vio.t_ns) / 1e9
    # re-solved later than the default window keeps a keyframe, never later than the lag
    assert latency_s.max() > base.vio.window_s + 0.05
    assert latency_s.max() <= long.vio.causal_lag_s + 0.002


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
    assert doc["fused"]["lag_s"] == CAUSAL_LAG_S  # the fused row says its fixed lag
    # an untrained network is gated out of stage (b): the fused track is the bridged one
    assert doc["fused"]["rte_m"] <= 1.05 * doc["vio"]["rte_m"]


@pytest.fixture(scope="module")
def causal_run(sim_log: tuple[Path, Path]) -> tuple[ImuSeries, Odometer, OdometrySettings, Any]:
    """The causal pipeline on the 5 s drive with an untrained odometer, run once."""
    mcap, _ = sim_log
    torch.manual_seed(0)
    odometer = Odometer(InertialOdometer(OdometerConfig()))
    log = read_log(mcap)
    settings = causal_settings(OdometrySettings(), use_doppler=False)
    return log.imu, odometer, settings, run_odometry(log, settings, odometer)


def test_the_causal_pipeline_fuses_with_the_bridged_stage_b(
    causal_run: tuple[ImuSeries, Odometer, OdometrySettings, Any],
) -> None:
    imu, odometer, settings, result = causal_run
    vio = result.vio
    network = odometer.predict(imu, vio.t_ns, vio.T_world_body)
    positions, step_var = causal_fusion(imu, vio, network, settings)
    T = vio.T_world_body.copy()
    T[:, :3, 3] = positions
    assert np.allclose(result.trajectories["fused"], interpolate_poses(vio.t_ns, T, result.t_ns))
    assert step_var.shape == (len(vio.t_ns) - 1, 3)
    assert (step_var > 0).all()
    # an untrained network's translations are far off the bridged steps: gated out, so the
    # fused track is the bridged one without it
    alone, _ = causal_fusion(imu, vio, None, settings)
    assert np.abs(positions - alone).max() < 1e-3


def _head(vio: VioTrajectory, n: int) -> VioTrajectory:
    """``vio``'s first ``n`` keyframes (and their lagged states, if any)."""
    lagged = vio.lagged
    if lagged is not None:
        lagged = LaggedStates(
            lagged.lag_s,
            lagged.solved_ns[:n],
            lagged.T_world_body[:n],
            lagged.velocity[:n],
            lagged.accel_bias[:n],
            lagged.gyro_bias[:n],
        )
    return dataclasses.replace(
        vio,
        t_ns=vio.t_ns[:n],
        T_world_body=vio.T_world_body[:n],
        velocity=vio.velocity[:n],
        accel_bias=vio.accel_bias[:n],
        gyro_bias=vio.gyro_bias[:n],
        covariance=vio.covariance[:n],
        lagged=lagged,
    )


@pytest.mark.parametrize("lagged", [True, False], ids=["fixed-lag", "lag-0"])
def test_a_causal_fused_position_does_not_change_when_later_data_is_appended(
    causal_run: tuple[ImuSeries, Odometer, OdometrySettings, Any], lagged: bool
) -> None:
    imu, _, settings, result = causal_run
    vio = result.vio if lagged else dataclasses.replace(result.vio, lagged=None)
    assert (vio.lagged is not None) == lagged
    full, full_var = causal_fusion(imu, vio, None, settings)
    # a network 1 mm off the causal track's steps, sure to 1 mm: averaged in everywhere, so the
    # check covers the path with a network too
    steps = np.diff(full, axis=0) + 0.001
    S = len(steps)
    sure = OdometerOutput(
        vio.t_ns, steps, np.repeat(np.eye(3)[None] * 1e-6, S, 0), np.ones(S, bool)
    )
    full_net, _ = causal_fusion(imu, vio, sure, settings)
    assert np.abs(full_net - full).max() > 0.0
    K = len(vio.t_ns)
    for n in (2, K // 3, K - 1):
        # the log as it stood at keyframe n - 1's time (plus the lag, for the lagged states):
        # its keyframes, and the IMU up to the first sample at or after it (preintegration
        # interpolates to the keyframe's time)
        upto = np.arange(len(imu.t_ns)) <= np.searchsorted(imu.t_ns, vio.t_ns[n - 1])
        imu_n = ImuSeries(imu.t_ns[upto], imu.accel[upto], imu.gyro[upto])
        head = _head(vio, n)
        positions, step_var = causal_fusion(imu_n, head, None, settings)
        assert np.array_equal(positions, full[:n])
        assert np.array_equal(step_var, full_var[: n - 1])
        sure_n = OdometerOutput(
            vio.t_ns[:n], steps[: n - 1], sure.covariance[: n - 1], sure.usable[: n - 1]
        )
        assert np.array_equal(causal_fusion(imu_n, head, sure_n, settings)[0], full_net[:n])
    # the hindsight variant moves earlier positions with later data (it is not causal); with
    # VIO positions held at 2 cm, so that later ones carry weight whatever the fitted sigma
    sigmas = (0.01, 0.02)
    forward, _ = causal_fusion(imu, vio, None, settings, *sigmas)
    smoothed, _ = causal_fusion(imu, vio, None, settings, *sigmas, smooth=True)
    assert np.abs(smoothed[: K - 5] - forward[: K - 5]).max() > 1e-6


def test_stage_b_runs_on_the_fixed_lag_states_with_the_constants_of_its_lag(
    causal_run: tuple[ImuSeries, Odometer, OdometrySettings, Any],
) -> None:
    imu, _, settings, result = causal_run
    vio, lag = result.vio, result.vio.lagged
    assert lag is not None
    assert lag.lag_s == CAUSAL_LAG_S == settings.vio.causal_lag_s
    assert (lag.solved_ns > vio.t_ns)[: len(vio.t_ns) // 2].all()  # re-solved after their time
    v_sigma = fitted_constant(VELOCITY_SIGMAS, False, lag.lag_s)
    p_sigma = fitted_constant(POSITION_SIGMAS, False, lag.lag_s)
    # the same as the lagged states handed in as the published ones, at the lag's constants
    as_published = dataclasses.replace(
        vio,
        T_world_body=lag.T_world_body,
        velocity=lag.velocity,
        accel_bias=lag.accel_bias,
        gyro_bias=lag.gyro_bias,
        lagged=None,
    )
    fused, _ = causal_fusion(imu, vio, None, settings)
    handed, _ = causal_fusion(imu, as_published, None, settings, v_sigma, p_sigma)
    assert np.array_equal(fused, handed)
    # without lagged states: the published ones, at lag 0's constants
    at_time = dataclasses.replace(vio, lagged=None)
    v0, p0 = VELOCITY_SIGMAS[(False, 0.0)], POSITION_SIGMAS[(False, 0.0)]
    plain, _ = causal_fusion(imu, at_time, None, settings)
    assert np.array_equal(plain, causal_fusion(imu, at_time, None, settings, v0, p0)[0])
    assert np.abs(plain - fused).max() > 1e-6


def test_a_lag_without_its_own_fit_takes_the_nearest_fitted_lags_constants() -> None:
    table = {(False, 0.0): 1.0, (False, 1.0): 2.0, (True, 0.0): 3.0}
    assert fitted_constant(table, False, 0.0) == 1.0
    assert fitted_constant(table, False, 0.4) == 1.0
    assert fitted_constant(table, False, 0.7) == 2.0
    assert fitted_constant(table, False, 3.0) == 2.0
    assert fitted_constant(table, True, 1.0) == 3.0
    assert set(VELOCITY_SIGMAS) == set(POSITION_SIGMAS)
    assert {lag for _, lag in VELOCITY_SIGMAS} == {0.0, CAUSAL_LAG_S, 1.5}
