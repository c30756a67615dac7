"""`visc demo`: the whole fleet loop ending in a federated round, and the pieces that report it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from edge_agent.fed_answers import FedAnswer, FedAnswers
from shared.catalog import open_catalog
from shared.config import load_settings
from shared.errors import GateError, UnavailableError
from tests.servers.visc import env_for
from visc.commands.demo_processes import MODEL_NAME, Demo, free_port, stopping_all
from visc.commands.demo_round import (
    FED_LOCAL_STEPS,
    ROUND_ABANDONED,
    answer_line,
    left_out,
    round_line,
)

ROUND = "r-20261213T151551-37ba00b8"


def test_a_sent_answer_reads_as_steps_pairs_losses_and_where_it_is_stored(tmp_path: Path) -> None:
    answers = FedAnswers(tmp_path / "fed")
    answers.put(
        FedAnswer(
            round=ROUND, model=MODEL_NAME, base_version="v1", status="sent", sha256="ab" * 32,
            size=199056, n_pairs=64, steps=10, loss_before=0.40681, loss_after=0.40279,
            train_s=5.08, delta_norm=0.0886, reply={"object_key": f"fed/{ROUND}/car.safetensors"},
        )
    )  # fmt: skip

    line = answer_line(tmp_path / "fed" / f"{ROUND}.json")

    assert line == (
        "trained 10 steps on 64 pairs in 5.1 s, L_self 0.4068 -> 0.4028, delta norm 0.0886; "
        f"sent 199056 bytes, stored at fed/{ROUND}/car.safetensors"
    )


def test_an_abandoned_or_missing_answer_says_so(tmp_path: Path) -> None:
    answers = FedAnswers(tmp_path / "fed")
    answers.put(
        FedAnswer(
            round=ROUND, model=MODEL_NAME, base_version="v1", status="abandoned",
            error="non-finite loss",
        )
    )  # fmt: skip

    assert answer_line(tmp_path / "fed" / f"{ROUND}.json") == "abandoned: non-finite loss"
    assert answer_line(tmp_path / "fed" / "r-other.json") == "did not answer the round"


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
def test_the_demo_ends_with_a_federated_round_that_is_promoted_or_kept_by_the_gate(
    tmp_path: Path,
) -> None:
    work = tmp_path / "demo"
    args = ["--seconds", "6", "--train-steps", "5", "--vehicles", "2", "--workdir", str(work)]
    result = subprocess.run(
        [sys.executable, "-m", "visc", "demo", *args],
        env=env_for(tmp_path / "data"),
        capture_output=True,
        text=True,
        timeout=280,
        check=False,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    out = result.stdout
    for vehicle in ("sim-car-000", "sim-car-001"):
        assert f"demo: vehicle {vehicle}: trained {FED_LOCAL_STEPS} steps on " in out, out
    with open_catalog(load_settings(overrides={"data_dir": work}).catalog) as catalog:
        rounds = catalog.list_rounds()
        models = catalog.list_models(MODEL_NAME)
    assert len(rounds) == 1
    summary = rounds[0].summary
    assert summary["aggregate"]["vehicles"] == ["sim-car-000", "sim-car-001"]
    rid = rounds[0].round_id
    assert f"demo: round {rid}: 2 vehicles, " in out
    assert len(models) == 2
    base, candidate = models
    training = candidate.manifest["training"]
    assert training["federated"]["round"] == rid
    assert training["federated"]["base_version"] == base.version
    if summary["outcome"] == "promoted":
        assert candidate.state.value == "promoted"
        assert f"promoted {candidate.version} (release 2)" in out
        assert f"model_updated model={MODEL_NAME} version={candidate.version}" in out
        assert "demo: federated round: promoted in " in out
    else:
        assert summary["outcome"] == "rejected", summary
        assert candidate.state.value == "rejected"
        assert f"the fleet stays on {base.version}" in out
        assert "demo: federated round: rejected in " in out
