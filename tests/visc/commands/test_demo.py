"""`visc demo`: the whole fleet loop, trained by `visc train fleet` and ending in a federated
round, and the pieces that report it."""

from __future__ import annotations

import subprocess
import sys
import time
from contextlib import closing
from pathlib import Path

import numpy as np
import pytest

from edge_agent.fed_answers import FED_DIR, FedAnswer, FedAnswers
from edge_agent.inference import Inference, RadarTap
from edge_agent.model_runtime import ModelSlot
from shared.catalog import open_catalog
from shared.config import ZenohSettings, load_settings
from shared.errors import GateError, UnavailableError
from shared.transport.router import open_router
from shared.transport.session import open_session
from tests.edge_agent.federation import running_model
from tests.edge_agent.test_status_command import install
from tests.servers.visc import env_for
from visc.commands.demo import FIRST_FLEET_ROUND, SECOND_FLEET_ROUND
from visc.commands.demo_edge import (
    answer_line,
    edge_status,
    inference_line,
    round_answer,
    swap_line,
    watching_inference,
)
from visc.commands.demo_processes import MODEL_NAME, Demo, free_port, stopping_all
from visc.commands.demo_round import (
    FED_LOCAL_STEPS,
    FED_OBJECTIVE,
    ROUND_ABANDONED,
    left_out,
    round_line,
)

ROUND = "r-20261213T151551-37ba00b8"
# The whole demo with 6 s drives: 280 s ran out at a load average of 12 on 2 cores (eight
# contributors at work), after the round had promoted, while a vehicle was swapping to it.
DEMO_TIMEOUT_S = 540


def sent(round_id: str = ROUND, at: str = "2026-12-13T15:20:00Z") -> FedAnswer:
    return FedAnswer(
        round=round_id, model=MODEL_NAME, base_version="v1", status="sent", sha256="ab" * 32,
        size=199056, n_pairs=64, steps=10, loss_before=0.40681, loss_after=0.40279,
        train_s=5.08, delta_norm=0.0886, reply={"object_key": f"fed/{round_id}/car.safetensors"},
        updated_at=at,
    )  # fmt: skip


def test_the_demo_reads_round_answers_and_the_running_version_from_edge_status(
    tmp_path: Path,
) -> None:
    spool = tmp_path / "spool"
    answers = FedAnswers(spool / FED_DIR)  # what the vehicle's federated client records
    answers.put(sent())
    answers.put(FedAnswer(round="r-later", model=MODEL_NAME, base_version="v1",
                          status="abandoned", error="non-finite loss",
                          updated_at="2026-12-13T16:00:00Z"))  # fmt: skip
    install(spool, ("v1", 1))

    status = edge_status(Demo(tmp_path / "demo", set()), "car-1", spool)  # `visc edge status`

    assert status is not None
    assert answer_line(status, ROUND) == (
        "trained 10 steps on 64 pairs in 5.1 s, L_self 0.4068 -> 0.4028, delta norm 0.0886; "
        f"sent 199056 bytes, stored at fed/{ROUND}/car.safetensors"
    )
    assert answer_line(status, None) == "abandoned: non-finite loss"  # the newest
    assert round_answer(status, None) == status.rounds[0]
    assert answer_line(status, "r-other") == "did not answer the round"
    assert swap_line(status, "v1") == f"swapped to {MODEL_NAME} v1 (release 1 accepted)"
    assert swap_line(status, "v2") is None
    failed = edge_status(Demo(tmp_path / "demo", set()), "car-1", tmp_path / "no-spool")
    assert failed is None
    assert answer_line(failed, ROUND) == "no status (`visc edge status` failed)"


def test_the_demo_sees_the_inference_summaries_a_vehicle_publishes(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    slot = ModelSlot()
    slot.swap(running_model("v1"))
    tap = RadarTap(())
    cloud = np.random.default_rng(0).uniform(-10, 10, (50, 5)).astype(np.float32)
    with (
        open_router(ZenohSettings(listen=[endpoint])),
        closing(open_session(ZenohSettings(mode="client", connect=[endpoint]))) as vehicle,
    ):
        inference = Inference(slot, tap, "car-1", lambda key, data: vehicle.put(key, data))
        with watching_inference(endpoint, "car-1") as watch:
            for i in range(100):  # until the subscription has reached the router
                tap.add(i * 100_000_000, cloud)
                assert inference.step().outcome in ("ran", "idle")
                if watch.first("v1") is not None:
                    break
                time.sleep(0.05)
            summary = watch.first("v1")
    assert summary is not None
    assert (summary["vehicle"], summary["model"], summary["version"]) == ("car-1", MODEL_NAME, "v1")
    line = inference_line(summary)
    assert line.startswith(f"inference vehicle=car-1 model={MODEL_NAME} version=v1 ")
    assert " t_ns=" in line
    assert " ego_translation_m=[" in line


def _doc(outcome: str, **summary: object) -> dict[str, object]:
    aggregate = {"vehicles": ["car-a", "car-b"], "pairs": 128, "delta_norm": 0.0711,
                 "delta_norms": {"car-b": 0.0727, "car-a": 0.0886}}  # fmt: skip
    metrics = {"epe_m": 0.38041}
    return {"round": ROUND, "outcome": outcome, "message": f"{outcome} because",
            "summary": {"aggregate": aggregate, "metrics": metrics, **summary}}  # fmt: skip


def test_the_round_line_gives_vehicles_pairs_delta_norms_scores_and_the_promotion() -> None:
    line = round_line(_doc("promoted", candidate="v2", release=2), "v1", {"epe_m": 0.382})

    assert line == (
        "2 vehicles, 128 pairs; delta norms car-a 0.0886, car-b 0.0727 (the average's 0.0711); "
        "EPE 0.3804 m vs 0.3820 m of v1; promoted v2 (release 2)"
    )


def test_the_round_line_of_a_rejected_round_gives_the_gates_reason() -> None:
    line = round_line(_doc("rejected"), "v1", {"epe_m": 0.382})

    assert line.endswith("EPE 0.3804 m vs 0.3820 m of v1; rejected: rejected because")


def test_a_round_that_left_updates_out_is_an_outcome_one_past_its_deadline_a_failure() -> None:
    why = "1 of 3 updates are not outliers"
    dropped = {"round": ROUND, "outcome": "abandoned", "message": why,
               "summary": {"outcome": "abandoned", "refused": {"car-c": "outlier"}}}  # fmt: skip
    late = "closes_at came with 1 of 2"
    too_few = {"round": ROUND, "outcome": "abandoned", "message": late,
               "summary": {"outcome": "abandoned", "message": late}}  # fmt: skip

    assert left_out(ROUND_ABANDONED, dropped)
    assert not left_out(ROUND_ABANDONED, too_few)
    assert not left_out(ROUND_ABANDONED, None)
    assert not left_out(1, dropped)
    assert round_line(dropped, "v1", {}) == f"abandoned: {why}"


def test_waiting_for_a_process_to_exit_gives_its_code_and_keeps_watching_the_others(
    tmp_path: Path,
) -> None:
    with stopping_all(Demo(tmp_path, set())) as demo:
        demo.start("router", ["router", "--listen", f"tcp/127.0.0.1:{free_port()}"])
        demo.wait_for_event("router", "router_started")
        demo.start("bad-round", ["train", "round", "--model", MODEL_NAME])  # missing --key: 2
        assert demo.wait_exit("bad-round", 120.0) == 2
        assert [name for name, _ in demo.background] == ["router"]

        with pytest.raises(UnavailableError, match="gave up waiting for router to finish"):
            demo.wait_exit("router", 0.5)

        demo.start("version", ["--version"], stdout=tmp_path / "version.txt")
        with pytest.raises(GateError, match="version exited with 0"):
            demo.wait_exit("router", 120.0)
        assert (tmp_path / "version.txt").read_text().strip()
    assert demo.background == []


@pytest.mark.slow
@pytest.mark.timeout(DEMO_TIMEOUT_S + 60)
def test_the_demo_trains_with_the_fleet_trainer_and_ends_with_a_federated_round(
    tmp_path: Path,
) -> None:
    work = tmp_path / "demo"
    args = ["--seconds", "6", "--train-steps", "5", "--vehicles", "2", "--workdir", str(work)]
    result = subprocess.run(
        [sys.executable, "-m", "visc", "demo", *args],
        env=env_for(tmp_path / "data"),
        capture_output=True,
        text=True,
        timeout=DEMO_TIMEOUT_S,
        check=False,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    out = result.stdout
    # `visc train fleet` trained on the stored logs and promoted; its next run found nothing new.
    assert f"demo: train: round {FIRST_FLEET_ROUND}: " in out
    assert f"demo: train again: round {SECOND_FLEET_ROUND} skipped: too little new data" in out
    assert "demo: evaluate: held-out drive: EPE " in out
    assert not (work / "fleet-logs").exists()  # nothing copied out of the store by hand
    for vehicle in ("sim-car-000", "sim-car-001"):
        # a federated VISC round: each vehicle trained on the label shards it made on board
        assert f"demo: vehicle {vehicle}: trained {FED_LOCAL_STEPS} steps on " in out, out
        assert f"demo: vehicle {vehicle}: sent " in out
        assert "logs labelled on board" in out
    with open_catalog(load_settings(overrides={"data_dir": work}).catalog) as catalog:
        rounds = catalog.list_rounds()
        models = catalog.list_models(MODEL_NAME)
    assert len(rounds) == 1
    summary = rounds[0].summary
    assert summary["aggregate"]["vehicles"] == ["sim-car-000", "sim-car-001"]
    assert summary["spec"]["objective"] == FED_OBJECTIVE == "visc"
    rid = rounds[0].round_id
    assert f"demo: round {rid}: 2 vehicles, " in out
    assert len(models) == 2
    base, candidate = models
    assert base.manifest["training"]["fleet"]["round"] == FIRST_FLEET_ROUND
    assert base.metrics["fleet_index"] == 1.0
    assert base.metrics["epe_m"] > 0  # the held-out drive's figure, the round's baseline
    training = candidate.manifest["training"]
    assert training["federated"]["round"] == rid
    assert training["federated"]["base_version"] == base.version
    if summary["outcome"] == "promoted":
        assert candidate.state.value == "promoted"
        assert f"promoted {candidate.version} (release 2)" in out
        assert f": swapped to {MODEL_NAME} {candidate.version} (release 2 accepted)" in out
        assert "demo: federated round: promoted in " in out
    else:
        assert summary["outcome"] == "rejected", summary
        assert candidate.state.value == "rejected"
        assert f"the fleet stays on {base.version}" in out
        assert "demo: federated round: rejected in " in out
