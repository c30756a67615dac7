"""``visc edge status``: the vehicle's read-only public view of its spool (queue, installed
models, round answers), on spools made by the edge's own code (spool, model client, answers)."""

from __future__ import annotations

import hashlib
import shutil
import threading
from pathlib import Path

import pytest

from edge_agent.errors import StatusFormatError
from edge_agent.fed_answers import FED_DIR, FedAnswer, FedAnswers
from edge_agent.installed import MODELS_DIR
from edge_agent.model_client import ModelClient
from edge_agent.model_runtime import ModelSlot
from edge_agent.spool import Spool
from edge_agent.status import STATUS_SCHEMA_VERSION, VehicleStatus, vehicle_status
from shared.federated import dump_update
from shared.releases import (
    ModelRelease,
    TrustedKeys,
    manifest_digest,
    sign_manifest,
    sign_release,
    utc_stamp,
)
from tests.edge_agent.federation import MODEL, running_model, weights_of
from tests.edge_agent.logs import write_log
from tests.ingest.fed import TRAINER_KEY
from visc.cli import main

VEHICLE = "car-7"
CHUNK = 4096


def install(spool: Path, *versions: tuple[str, int]) -> None:
    """Install each ``(version, release sequence)`` in turn, as the model client does."""
    client = ModelClient(None, MODEL, TrustedKeys([TRAINER_KEY[1]]), spool / MODELS_DIR,
                         ModelSlot())  # fmt: skip
    for seed, (version, sequence) in enumerate(versions):
        live = running_model(version, seed=seed)
        manifest = sign_manifest(live.manifest, TRAINER_KEY[0])
        release = ModelRelease(MODEL, version, sequence, manifest_digest(manifest),
                               utc_stamp(sequence))  # fmt: skip
        client.install(manifest, dump_update(weights_of(live.network)),
                       sign_release(release, TRAINER_KEY[0]))  # fmt: skip


def answer(round_id: str, status: str, at: str, **fields: object) -> FedAnswer:
    return FedAnswer.model_validate(
        {"round": round_id, "model": MODEL, "base_version": "v1", "status": status,
         "updated_at": at, **fields}
    )  # fmt: skip


SENT = {"sha256": "ab" * 32, "size": 199056, "n_pairs": 64, "steps": 10, "loss_before": 0.40681,
        "loss_after": 0.40279, "train_s": 5.08, "delta_norm": 0.0886,
        "reply": {"object_key": "fed/r-2/car-7.safetensors"}}  # fmt: skip


@pytest.fixture
def spool(tmp_path: Path) -> Path:
    """A spool with two logs (one committed), v1 then v2 installed, two rounds answered."""
    root = tmp_path / "spool"
    logs = Spool(root, VEHICLE, CHUNK)
    first = logs.add_file(write_log(tmp_path / "a.mcap", seconds=0.5))
    logs.add_file(write_log(tmp_path / "b.mcap", seconds=0.5, seed=1))
    logs.update(first.log, state="committed", object_key="logs/car-7/a.mcap")
    install(root, ("v1", 1), ("v2", 2))
    answers = FedAnswers(root / FED_DIR)
    answers.put(answer("r-1", "abandoned", "2026-12-20T10:00:00Z", error="non-finite loss"))
    answers.put(answer("r-2", "sent", "2026-12-20T11:00:00Z", **SENT))
    return root


def status_cli(
    tmp_path: Path, spool: Path, capsys: pytest.CaptureFixture[str], *args: str
) -> tuple[int, str]:
    code = main(["--data-dir", str(tmp_path / "data"), "edge", "status", "--vehicle", VEHICLE,
                 "--spool", str(spool), *args])  # fmt: skip
    captured = capsys.readouterr()
    return code, captured.out + captured.err


def snapshot(root: Path) -> dict[str, tuple[int, str]]:
    """Every file and folder under ``root`` with its mtime and content hash."""
    return {
        str(p.relative_to(root)): (
            p.stat().st_mtime_ns,
            hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir",
        )
        for p in sorted(root.rglob("*"))
    }


def test_status_json_gives_the_queue_the_installed_models_and_the_rounds_newest_first(
    tmp_path: Path, spool: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out = status_cli(tmp_path, spool, capsys, "--json")

    assert code == 0
    status = VehicleStatus.from_json(out)
    assert '"schema": 1' in out
    assert status.schema_version == STATUS_SCHEMA_VERSION
    assert (status.vehicle, status.spool, status.problems) == (VEHICLE, str(spool), ())
    logs = {s.state: s.size for s in Spool(spool, VEHICLE, CHUNK).entries()}
    assert status.queue.logs == 2
    assert {n: (c.logs, c.bytes) for n, c in status.queue.by_state.items()} == {
        "committed": (1, logs["committed"]),
        "recorded": (1, logs["recorded"]),
    }
    assert status.queue.usage_bytes > sum(logs.values())  # the sidecars too
    model = status.model(MODEL)
    assert model is not None
    assert (model.current, model.release_sequence, model.release_version) == ("v2", 2, "v2")
    assert [(v.version, v.release_sequence) for v in model.versions] == [("v1", 1), ("v2", 2)]
    weights = (spool / MODELS_DIR / MODEL / "v2" / "model.safetensors").read_bytes()
    v2 = model.versions[1]
    assert (v2.sha256, v2.size) == (hashlib.sha256(weights).hexdigest(), len(weights))
    assert v2.installed_at.startswith("20")
    assert v2.installed_at.endswith("Z")
    assert [(a.round, a.status) for a in status.rounds] == [("r-2", "sent"), ("r-1", "abandoned")]
    sent = status.rounds[0]
    assert (sent.steps, sent.n_pairs, sent.size, sent.delta_norm) == (10, 64, 199056, 0.0886)
    assert (sent.loss_before, sent.loss_after) == (0.40681, 0.40279)
    assert sent.object_key == "fed/r-2/car-7.safetensors"
    assert status.rounds[1].error == "non-finite loss"
    with pytest.raises(StatusFormatError, match="schema 1"):
        VehicleStatus.from_json(out.replace('"schema": 1', '"schema": 2'))


def test_status_text_is_one_line_for_the_queue_and_one_per_model_version_and_round(
    tmp_path: Path, spool: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out = status_cli(tmp_path, spool, capsys)

    assert code == 0
    lines = out.splitlines()
    assert lines[0].startswith(f"vehicle {VEHICLE}, spool {spool}: 2 logs: committed 1 (")
    assert ", recorded 1 (" in lines[0]
    assert lines[1] == f"model {MODEL}: current v2; release 2 accepted (v2)"
    assert lines[2].startswith("  v1: sha256 ")
    assert lines[2].endswith(", release 1")
    assert lines[3].startswith("  v2: sha256 ")
    assert lines[3].endswith(", release 2")
    assert lines[4] == (
        f"round r-2 ({MODEL} v1): trained 10 steps on 64 pairs in 5.1 s, L_self 0.4068 -> "
        "0.4028, delta norm 0.0886; sent 199056 bytes, stored at fed/r-2/car-7.safetensors"
    )
    assert lines[5] == f"round r-1 ({MODEL} v1): abandoned: non-finite loss"
    assert len(lines) == 6


def test_status_writes_nothing_and_a_log_without_state_is_a_problem_not_adopted(
    tmp_path: Path, spool: Path
) -> None:
    dropped = spool / "ready" / "car-7-20261220T100000-0000.mcap"
    shutil.copyfile(write_log(tmp_path / "c.mcap", seconds=0.5, seed=2), dropped)
    before = snapshot(spool)

    status = vehicle_status(spool, VEHICLE)
    vehicle_status(spool, VEHICLE, MODEL)

    assert snapshot(spool) == before  # no sidecar written, no folder made, nothing dropped
    assert status.queue.logs == 2
    assert len(status.problems) == 1
    assert "no state yet" in status.problems[0]
    assert not dropped.with_suffix(".json").exists()


def test_an_empty_spool_has_an_empty_valid_status_and_a_missing_one_is_not_found(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()

    code, out = status_cli(tmp_path, empty, capsys, "--json", "--model", MODEL)

    assert code == 0
    status = VehicleStatus.from_json(out)
    assert (status.queue.logs, status.queue.usage_bytes, status.queue.by_state) == (0, 0, {})
    model = status.model(MODEL)
    assert model is not None
    assert (model.current, model.versions) == (None, ())
    assert status.rounds == ()
    assert status.problems == ()
    assert list(empty.iterdir()) == []  # a reader makes no folder
    code, said = status_cli(tmp_path, tmp_path / "nowhere", capsys)
    assert code == 4  # NotFoundError
    assert "nowhere: no spool folder here" in said
    assert not (tmp_path / "nowhere").exists()


def test_a_version_half_installed_is_left_out_and_a_damaged_answer_is_a_problem(
    spool: Path,
) -> None:
    half = spool / MODELS_DIR / MODEL / "v3"
    half.mkdir()
    (half / "model.safetensors").write_bytes(b"weights come first, the manifest last")
    (spool / FED_DIR / "r-3.json").write_bytes(b'{"round": "r-3", "sta')

    status = vehicle_status(spool, VEHICLE, MODEL)

    model = status.model(MODEL)
    assert model is not None
    assert [v.version for v in model.versions] == ["v1", "v2"]
    assert [a.round for a in status.rounds] == ["r-2", "r-1"]
    assert len(status.problems) == 1
    assert "r-3.json: not a valid federated answer" in status.problems[0]


def test_status_read_while_the_agent_replaces_its_files_sees_the_old_or_the_new(
    spool: Path,
) -> None:
    answers = FedAnswers(spool / FED_DIR)
    stop = threading.Event()

    def agent() -> None:  # the agent rewrites the answer and its current pointer, atomically
        n = 0
        while not stop.is_set():
            n += 1
            answers.put(answer("r-2", "sent", f"2026-12-20T11:{n % 60:02d}:00Z", **SENT))

    writer = threading.Thread(target=agent)
    writer.start()
    try:
        seen = [vehicle_status(spool, VEHICLE) for _ in range(30)]
    finally:
        stop.set()
        writer.join()
    assert all(s.problems == () for s in seen)
    assert all([a.round for a in s.rounds] == ["r-2", "r-1"] for s in seen)
