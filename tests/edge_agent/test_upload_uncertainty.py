"""Uploads chosen by what the model does not know: per-segment uncertainty recorded by the live
inference (real model, real recorder and spool on a simulated drive), kept in the sidecar, and
the upload order it gives, behind pins and priorities."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
import zenoh
from pydantic import ValidationError

from edge_agent.inference import Inference, RadarTap
from edge_agent.ingest_client import IngestClient
from edge_agent.model_runtime import ModelSlot
from edge_agent.recorder import Recorder
from edge_agent.settings import EdgeSettings
from edge_agent.sources import ReplaySource
from edge_agent.spool import Spool
from edge_agent.state import SpoolLogState, read_state
from edge_agent.status import status_lines, vehicle_status
from edge_agent.uncertainty import (
    SCORE_CLIP,
    PairUncertainty,
    SegmentUncertainty,
    pair_uncertainty,
    uncertainty_score,
)
from edge_agent.uploader import Uploader
from radarflow.losses import SelfSupervisedLoss
from radarflow.model import FlowOutput
from shared.protocol import Signer
from tests.edge_agent.conftest import CHUNK, VEHICLE, Clock
from tests.edge_agent.fake_ingest import FakeIngest
from tests.edge_agent.federation import running_model, simulated_log
from tests.edge_agent.logs import write_log


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulated_log(tmp_path_factory.mktemp("sim"), seconds=3.0)


def record_with_inference(drive: Path, root: Path) -> tuple[Spool, Inference]:
    """Record ``drive`` in 1 s segments while the model infers after every recorder step."""
    spool = Spool(root, VEHICLE, CHUNK, clock_ns=Clock())
    tap = RadarTap(ReplaySource([drive], retime=False))
    recorder = Recorder(spool, tap, segment_s=1.0)
    slot = ModelSlot()
    slot.swap(running_model("v1"))
    inference = Inference(slot, tap, VEHICLE, spool=spool)
    while recorder.step().outcome != "end":
        inference.step()
    inference.flush()
    return spool, inference


def scored(
    residual: float, l_self: float = 0.0, share: float = 0.0, ego: float | None = None
) -> SegmentUncertainty:
    return SegmentUncertainty.first(PairUncertainty(residual, l_self, share, ego), "v1")


def test_each_segment_records_the_models_uncertainty_in_its_sidecar(
    drive: Path, tmp_path: Path
) -> None:
    spool, inference = record_with_inference(drive, tmp_path / "spool")
    states = spool.entries()
    assert len(states) >= 2  # a 3 s drive in 1 s segments
    records = [s.uncertainty for s in states]
    assert all(r is not None for r in records), "a segment without its uncertainty"
    assert sum(r.pairs for r in records if r is not None) == inference.runs
    for r in records:
        assert r is not None
        assert r.model == "v1"
        assert math.isfinite(r.l_self)
        assert r.static_residual_m_s >= 0
        assert 0.0 <= r.dynamic_share <= 1.0
        assert r.score > 0
    assert any(r is not None and r.ego_pairs > 0 for r in records)
    assert {"static_residual_m_s", "l_self", "dynamic_share", "ego_disagreement_m_s"} <= set(
        inference.last
    )
    # persisted: a fresh reader of the spool (a restarted agent) sees the same records
    reread = Spool(spool.root, VEHICLE, CHUNK, create=False).entries(adopt=False)
    assert [s.uncertainty for s in reread] == records
    doc = json.loads(spool.state_path(states[0].log).read_bytes())
    assert doc["uncertainty"]["schema_version"] == 1


def test_a_sidecar_written_before_the_field_still_reads_without_a_score(tmp_path: Path) -> None:
    state = SpoolLogState(log="car-1-a", vehicle=VEHICLE, sha256="0" * 64, size=10,
                          chunk_size=CHUNK, created_ns=1)  # fmt: skip
    doc = json.loads(state.model_dump_json())
    del doc["uncertainty"]
    path = tmp_path / "car-1-a.json"
    path.write_text(json.dumps(doc))
    old = read_state(path)
    assert old.uncertainty is None
    assert old.score is None


def test_the_terms_vanish_for_a_model_that_is_right_on_a_static_scene() -> None:
    rng = np.random.default_rng(3)
    n, dt = 64, 0.1
    xyz = np.c_[rng.uniform(5, 40, n), rng.uniform(-10, 10, n), rng.uniform(-1, 3, n)]
    v_s = np.array([6.0, 0.5, 0.0])  # the radar's velocity
    unit = xyz / np.linalg.norm(xyz, axis=1, keepdims=True)
    vr = -(unit @ v_s)  # static points approach: v_r < 0 (DESIGN §3: > 0 receding)
    pc1 = torch.tensor(np.c_[xyz, vr, np.zeros(n)], dtype=torch.float32)[None]
    pc2 = torch.tensor(np.c_[xyz - v_s * dt, vr, np.zeros(n)], dtype=torch.float32)[None]
    flow = torch.tensor(np.tile(-v_s * dt, (n, 1)), dtype=torch.float32)[None]
    t = torch.tensor(-v_s * dt, dtype=torch.float32)[None]
    static = torch.ones(1, n, dtype=torch.bool)
    zeros = torch.zeros(1, n)
    right = FlowOutput(flow, flow, zeros + 1, zeros, torch.eye(3)[None], t, flow, static)
    loss = SelfSupervisedLoss()
    good = pair_uncertainty(pc1, pc2, right, dt, loss)
    assert good.static_residual_m_s < 1e-4
    assert good.dynamic_share == 0.0
    assert good.ego_disagreement_m_s is not None
    assert good.ego_disagreement_m_s < 1e-3
    still = torch.zeros_like(flow)
    wrong = FlowOutput(still, still, zeros, zeros, torch.eye(3)[None], t * 0, still, ~static)
    bad = pair_uncertainty(pc1, pc2, wrong, dt, loss)
    assert bad.dynamic_share == 1.0
    assert bad.ego_disagreement_m_s == pytest.approx(float(np.linalg.norm(v_s)), rel=1e-3)
    assert bad.l_self > good.l_self
    assert bad.static_residual_m_s == 0.0  # no point called static: nothing to compare


def test_the_score_is_the_mean_of_the_clipped_ratios_of_the_available_terms() -> None:
    assert uncertainty_score(scored(0.4, 0.25, 0.2)) == pytest.approx(1.0)  # each at its scale
    assert uncertainty_score(scored(0.4, 0.25, 0.2, 1.3)) == pytest.approx(1.25)
    assert uncertainty_score(scored(100.0)) == pytest.approx(SCORE_CLIP / 3)
    two = scored(0.2, 1.0, 0.1, 0.4).add(PairUncertainty(0.4, 3.0, 0.3, None), "v2")
    assert (two.pairs, two.ego_pairs, two.model) == (2, 1, "v2")
    assert two.static_residual_m_s == pytest.approx(0.3)
    assert two.l_self == pytest.approx(2.0)
    assert two.ego_disagreement_m_s == pytest.approx(0.4)


def test_the_uncertainty_order_puts_pins_and_priorities_first_then_the_highest_score(
    spool: Spool, tmp_path: Path, edge_session: zenoh.Session, signer: Signer, ingest: FakeIngest
) -> None:
    logs = [spool.add_file(write_log(tmp_path / f"{i}.mcap", seconds=0.2, seed=i)).log
            for i in range(6)]  # fmt: skip
    unscored, low, high, mid, pinned, urgent = logs
    spool.update(low, uncertainty=scored(0.1))
    spool.update(high, uncertainty=scored(2.0))
    spool.update(mid, uncertainty=scored(0.8))
    spool.update(pinned, uncertainty=scored(0.0), pinned=True)
    spool.update(urgent, priority=3)
    client = IngestClient(edge_session, signer, 5.0)
    with Uploader(spool, client, order="uncertainty") as up:
        assert [s.log for s in up.queue()] == [pinned, urgent, high, mid, low, unscored]
        sent = [up.step().log for _ in range(6)]
    assert sent == [pinned, urgent, high, mid, low, unscored]
    assert all(spool.state(log).state == "committed" for log in logs)


def test_the_default_order_stays_oldest_first_whatever_the_scores(
    spool: Spool, tmp_path: Path, edge_session: zenoh.Session, signer: Signer
) -> None:
    logs = [spool.add_file(write_log(tmp_path / f"{i}.mcap", seconds=0.2, seed=i)).log
            for i in range(3)]  # fmt: skip
    spool.update(logs[2], uncertainty=scored(3.0))
    spool.update(logs[1], priority=1)
    assert EdgeSettings().upload_order == "oldest"
    with Uploader(spool, IngestClient(edge_session, signer, 5.0)) as up:
        assert [s.log for s in up.queue()] == [logs[1], logs[0], logs[2]]


def test_recorded_segments_go_most_uncertain_first_and_status_shows_their_scores(
    drive: Path, tmp_path: Path, edge_session: zenoh.Session, signer: Signer
) -> None:
    spool, _ = record_with_inference(drive, tmp_path / "spool")
    by_score = sorted(spool.entries(), key=lambda s: -(s.score or 0.0))
    with Uploader(spool, IngestClient(edge_session, signer, 5.0), order="uncertainty") as up:
        assert [s.log for s in up.queue()] == [s.log for s in by_score]
    status = vehicle_status(spool.root, VEHICLE)
    assert list(status.queue.scores) == [s.log for s in by_score]
    assert type(status).from_json(status.to_json()) == status
    lines = status_lines(status)
    assert any(line.startswith("score ") and by_score[0].log in line for line in lines)


def test_upload_order_is_a_setting_with_two_values(
    spool: Spool, edge_session: zenoh.Session, signer: Signer
) -> None:
    assert EdgeSettings(upload_order="uncertainty").upload_order == "uncertainty"
    with pytest.raises(ValidationError):
        EdgeSettings(upload_order="random")
    with pytest.raises(ValueError, match="order must be one of"):
        Uploader(spool, IngestClient(edge_session, signer, 5.0), order="newest")  # type: ignore[arg-type]
