"""The live-simulator source: a simulated drive recorded into the spool, ground truth left out."""

from __future__ import annotations

from pathlib import Path

from edge_agent.recorder import Recorder
from edge_agent.sources import SimSource
from edge_agent.spool import Spool
from shared.logs import read_log
from sim import RenderUnavailableError
from tests.system_parts import part_missing


def test_a_simulated_drive_is_recorded_as_segments_without_its_ground_truth(
    spool: Spool, tmp_path: Path
) -> None:
    source = SimSource({"seconds": 2.0, "seed": 3}, tmp_path / "sim", realtime=False)
    recorder = Recorder(spool, source, segment_s=1.0)
    try:
        while recorder.step().outcome != "end":
            pass
    except RenderUnavailableError as err:  # no OpenGL (EGL) on this machine
        part_missing(str(err))
    states = spool.entries()
    assert len(states) >= 2
    logs = [read_log(spool.mcap_path(s.log)) for s in states]
    assert sum(len(log.imu) for log in logs) >= 190  # 100 Hz for 2 s
    assert all(log.images and log.radar and log.camera_info is not None for log in logs)
    assert all(len(log.static_transforms) == 2 for log in logs)
    spooled = {p.name for p in spool.root.rglob("*")}
    assert not any(name.endswith(".npz") for name in spooled)
    assert list((tmp_path / "sim").rglob("*.gt.npz"))  # the truth stayed in the scratch folder
