"""A segment's uncertainty scored after the fact (``segment_uncertainty``, what the upload
bench ranks the pool by) is the record the live inference keeps while recording it."""

from __future__ import annotations

from pathlib import Path

import pytest

from edge_agent.inference import Inference, RadarTap
from edge_agent.model_runtime import ModelSlot
from edge_agent.radar_frames import log_pairs
from edge_agent.recorder import Recorder
from edge_agent.sources import ReplaySource
from edge_agent.spool import Spool
from edge_agent.uncertainty import segment_uncertainty
from shared.logs import TopicNames
from tests.edge_agent.conftest import CHUNK, VEHICLE, Clock
from tests.edge_agent.federation import running_model, simulated_log


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulated_log(tmp_path_factory.mktemp("sim"), seconds=2.0, seed=7)


def test_scoring_a_recorded_drive_gives_the_record_live_inference_kept(
    drive: Path, tmp_path: Path
) -> None:
    spool = Spool(tmp_path / "spool", VEHICLE, CHUNK, clock_ns=Clock())
    tap = RadarTap(ReplaySource([drive], retime=False))
    recorder = Recorder(spool, tap, segment_s=60.0)  # the whole drive in one segment
    slot = ModelSlot()
    loaded = running_model("v1")
    slot.swap(loaded)
    inference = Inference(slot, tap, VEHICLE, spool=spool)
    while recorder.step().outcome != "end":
        inference.step()
    inference.flush()
    (state,) = spool.entries()
    live = state.uncertainty
    assert live is not None
    pairs = log_pairs(drive, TopicNames().radar)
    offline = segment_uncertainty(loaded.network, pairs, "v1")
    assert offline is not None
    assert offline.pairs == live.pairs == len(pairs) > 10
    assert offline.ego_pairs == live.ego_pairs
    for term in ("static_residual_m_s", "l_self", "dynamic_share", "ego_disagreement_m_s"):
        assert getattr(offline, term) == pytest.approx(getattr(live, term), rel=1e-5), term
    assert offline.score == pytest.approx(live.score, rel=1e-5)


def test_a_segment_without_pairs_has_no_record() -> None:
    assert segment_uncertainty(running_model("v1").network, [], "v1") is None
