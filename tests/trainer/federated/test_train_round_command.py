"""``visc train round``: one round through the command (vehicles played by a thread), exit codes
of each outcome, clean errors for bad rules, and rounds on a schedule until SIGTERM."""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path

import pytest

from edge_agent.settings import EdgeSettings
from shared.catalog.records import ModelRecord, ModelState
from shared.config import load_settings
from shared.errors import ConfigError
from shared.federated import DEFAULT_MAX_PAIRS
from shared.federated import OBJECTIVES as FEDERATED_OBJECTIVES
from shared.protocol import load_private_key
from shared.releases import write_signing_key
from tests.ingest.conftest import Fleet, make_fleet  # noqa: F401 (the fixture)
from tests.ingest.fed import MODEL, wait_for_fed_queryable
from tests.trainer.data.drives import shared_data
from tests.trainer.federated.test_rounds import fetch_spec_with, local_weights, send
from tests.trainer.publishing.checkpoints import make_run
from tests.waiting import wait_until
from trainer.commands.train_round import COMBINERS, OBJECTIVES, register, round_gate
from trainer.federated import COMBINERS as FEDERATED_COMBINERS
from trainer.federated import RoundRules
from trainer.federated.rounds import ROUND_GATE
from trainer.federated.settings import FedRoundSection, with_flags
from trainer.fleet.settings import FleetSection
from trainer.publishing import evaluate_run, publish
from trainer.publishing.gate import decide
from trainer.settings import TrainerSettings
from visc.cli import main


def cli_config(fleet: Fleet, tmp_path: Path) -> Path:
    """A settings file pointing the command at the fleet's store and catalog."""
    config = tmp_path / "visc.toml"
    config.write_text(
        f'data_dir = "{tmp_path / "cli-data"}"\n'
        f'[store]\nroot = "{fleet.settings.store.root}"\n'
        f'[catalog]\nurl = "{fleet.settings.catalog.url}"\n'
    )
    return config


@pytest.fixture
def fleet(make_fleet: Callable[..., Fleet]) -> Fleet:  # noqa: F811
    fleet = make_fleet()
    wait_for_fed_queryable(fleet.session)
    return fleet


@pytest.fixture
def key(tmp_path: Path) -> Path:
    return write_signing_key(tmp_path / "model.key")[0]


def base_and_config(fleet: Fleet, key: Path, tmp_path: Path) -> Path:
    publish(
        make_run(tmp_path / "base-run"), name=MODEL, private_key=load_private_key(key),
        store=fleet.store, catalog=fleet.catalog, metrics={"epe_m": 1.0}, version="v1",
    )  # fmt: skip
    return cli_config(fleet, tmp_path)


def metrics_file(tmp_path: Path, epe: float) -> Path:
    path = tmp_path / f"metrics-{epe}.json"
    path.write_text(json.dumps({"epe_m": epe, "data": "held-out"}))
    return path


def args(config: Path, fleet: Fleet, key: Path, *extra: str) -> list[str]:
    return ["--config", str(config), "train", "round", "--model", MODEL, "--key", str(key),
            "--connect", fleet.endpoint, "--min-pairs", "4", "--max-delta-norm", "100",
            *extra]  # fmt: skip


def test_one_round_through_the_command_promotes_the_average(
    fleet: Fleet, key: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = base_and_config(fleet, key, tmp_path)
    pub = key.with_name(key.name + ".pub")

    specs = []

    def vehicles() -> None:
        spec = fetch_spec_with(fleet.session, pub)
        specs.append(spec)
        send(fleet, spec, "car-a", local_weights(fleet, spec, 0.01), 10)
        send(fleet, spec, "car-b", local_weights(fleet, spec, 0.02), 10)

    thread = threading.Thread(target=vehicles, daemon=True)
    thread.start()
    code = main(args(config, fleet, key, "--metrics", str(metrics_file(tmp_path, 0.9)),
                     "--duration", "60", "--max-pairs", "32", "--round-id", "r-fixed",
                     "--json"))  # fmt: skip
    thread.join(30)
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert specs[0].max_pairs == 32
    assert specs[0].round_id == out["round"] == "r-fixed"
    assert out["outcome"] == "promoted"
    latest = fleet.catalog.latest_promoted(MODEL)
    assert latest is not None
    assert out["summary"]["candidate"] == latest.version != "v1"
    assert (tmp_path / "cli-data" / "fed" / out["round"] / "best.json").is_file()


def test_an_abandoned_round_exits_4_and_a_rejected_one_7(
    fleet: Fleet, key: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = base_and_config(fleet, key, tmp_path)
    code = main(args(config, fleet, key, "--metrics", str(metrics_file(tmp_path, 0.9)),
                     "--duration", "1"))  # fmt: skip
    assert code == 4
    assert "abandoned: closes_at" in capsys.readouterr().out
    pub = key.with_name(key.name + ".pub")

    def one_vehicle() -> None:
        spec = fetch_spec_with(fleet.session, pub)
        send(fleet, spec, "car-a", local_weights(fleet, spec, 0.01), 10)

    thread = threading.Thread(target=one_vehicle, daemon=True)
    thread.start()
    code = main(args(config, fleet, key, "--metrics", str(metrics_file(tmp_path, 5.0)),
                     "--min-updates", "1", "--duration", "60"))  # fmt: skip
    thread.join(30)
    assert code == 7
    assert "rejected by the gate" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("extra", "text"),
    [
        (["--min-updates", "0"], "min_updates"),
        (["--local-steps", "0"], "local_steps"),
        (["--learning-rate", "2"], "learning_rate"),
        (["--duration", "0"], "at least 1 s"),
        (["--every", "0"], "--every"),
        (["--max-pairs", "8"], "max_pairs"),  # below the default --min-pairs 16
        (["--outlier-factor", "0.5"], "outlier factor"),
        (["--round-id", "r1", "--every", "60"], "--round-id"),
    ],
)
def test_bad_rules_are_one_clean_line_and_exit_2(
    tmp_path: Path, key: Path, extra: list[str], text: str, capsys: pytest.CaptureFixture[str]
) -> None:
    metrics = str(metrics_file(tmp_path, 1.0))
    code = main(["--data-dir", str(tmp_path / "d"), "train", "round", "--model", MODEL,
                 "--key", str(key), "--metrics", metrics, *extra])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1
    assert text in err[0]


def test_without_a_promoted_model_the_command_exits_4(
    fleet: Fleet, key: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "visc.toml"
    config.write_text(
        f'[store]\nroot = "{fleet.settings.store.root}"\n'
        f'[catalog]\nurl = "{fleet.settings.catalog.url}"\n'
    )
    code = main(args(config, fleet, key, "--metrics", str(metrics_file(tmp_path, 1.0))))
    assert code == 4
    assert "no promoted version" in capsys.readouterr().err


def test_rounds_on_a_schedule_run_until_sigterm(fleet: Fleet, key: Path, tmp_path: Path) -> None:
    config = base_and_config(fleet, key, tmp_path)
    command = [sys.executable, "-m", "visc",
               *args(config, fleet, key, "--metrics", str(metrics_file(tmp_path, 0.9)),
                     "--duration", "1", "--every", "1.5")]  # fmt: skip
    env = {**os.environ, "VISC_LOG_FORMAT": "json"}
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)  # fmt: skip
    try:
        wait_until(lambda: len(fleet.catalog.list_rounds(MODEL, "closed")) >= 2, timeout_s=90,
                   interval_s=0.2, message="two rounds closed")  # fmt: skip
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert out.count("abandoned") >= 2
    assert "fed_rounds_stopped" in err
    assert all(r.state.value == "closed" for r in fleet.catalog.list_rounds(MODEL))


@pytest.fixture(scope="session")
def held_out(tmp_path_factory: pytest.TempPathFactory, request: pytest.FixtureRequest) -> Path:
    """Held-out drives with truth: the trainer tests' shared tiny simulated data folder."""
    try:  # xdist's worker id; "master" when the file runs without xdist
        worker_id = str(request.getfixturevalue("worker_id"))
    except pytest.FixtureLookupError:
        worker_id = "master"
    return shared_data(tmp_path_factory, worker_id)


def test_a_round_scored_on_held_out_drives_is_gated_like_any_model(
    fleet: Fleet, key: Path, tmp_path: Path, held_out: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    base_run = make_run(tmp_path / "base-run")
    publish(
        base_run, name=MODEL, private_key=load_private_key(key), store=fleet.store,
        catalog=fleet.catalog, metrics=evaluate_run(base_run, held_out), version="v1",
    )  # fmt: skip
    config = cli_config(fleet, tmp_path)
    pub = key.with_name(key.name + ".pub")

    def vehicles() -> None:
        spec = fetch_spec_with(fleet.session, pub)
        send(fleet, spec, "car-a", local_weights(fleet, spec, 0.001), 10)
        send(fleet, spec, "car-b", local_weights(fleet, spec, 0.002), 10)

    thread = threading.Thread(target=vehicles, daemon=True)
    thread.start()
    code = main(args(config, fleet, key, "--eval-data", str(held_out), "--duration", "60",
                     "--max-regression", "0.5", "--json"))  # fmt: skip
    thread.join(30)
    out = json.loads(capsys.readouterr().out)
    assert code == 0, out
    assert out["outcome"] == "promoted"
    metrics = out["summary"]["metrics"]
    assert metrics["epe_m"] > 0
    base_epe = evaluate_run(base_run, held_out)["epe_m"]
    assert metrics["epe_m"] <= base_epe * 1.5
    latest = fleet.catalog.latest_promoted(MODEL)
    assert latest is not None
    assert latest.manifest["training"]["eval_data"] == held_out.name


def test_the_commands_pair_cap_default_is_the_specs_and_the_edges() -> None:
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    parsed = parser.parse_args(["round", "--model", MODEL, "--key", "k", "--metrics", "m"])
    assert parsed.max_pairs == DEFAULT_MAX_PAIRS == EdgeSettings().fed_max_pairs
    rules = RoundRules()
    assert (parsed.local_steps, parsed.learning_rate, parsed.batch_pairs) == (
        rules.local_steps, rules.learning_rate, rules.batch_pairs)  # fmt: skip
    assert parsed.outlier_factor is None  # the [trainer.round] setting's, RoundRules' default
    assert FedRoundSection().outlier_factor == RoundRules().outlier_factor
    assert parsed.max_regression == ROUND_GATE.max_regression < 0  # a round must improve


def test_the_fed_round_settings_default_to_the_round_rules_and_the_round_gate() -> None:
    section, rules = FedRoundSection(), RoundRules()
    for field in ("combiner", "trim_fraction", "clip_norm", "clip_factor", "outlier_factor",
                  "min_cosine", "momentum_beta", "server_lr", "first_server_lr"):  # fmt: skip
        assert getattr(section, field) == getattr(rules, field), field
    assert COMBINERS == FEDERATED_COMBINERS
    assert OBJECTIVES == FEDERATED_OBJECTIVES
    assert (section.objective, section.proximal_mu) == (rules.objective, rules.proximal_mu)
    gate = round_gate("epe_m", ROUND_GATE.max_regression, section.max_accr_drop,
                      section.max_miou_drop)  # fmt: skip
    assert gate == ROUND_GATE  # the command's default gate is the round gate
    assert [(g.metric, g.max_worsening) for g in round_gate("epe_m", -0.01, -1, 0.05).guards] == [
        ("miou", 0.05)
    ]


def test_the_environment_sets_the_fed_round_settings_and_a_flag_overrides_them(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("VISC_TRAINER__ROUND__COMBINER", "median")
    monkeypatch.setenv("VISC_TRAINER__ROUND__CLIP_FACTOR", "2.5")
    monkeypatch.setenv("VISC_TRAINER__ROUND__OBJECTIVE", "visc")
    settings = load_settings(TrainerSettings)
    section = settings.trainer.round
    assert settings.trainer.fleet == FleetSection()  # one file, both commands' sections
    assert (section.combiner, section.clip_factor) == ("median", 2.5)
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(["round", "--model", MODEL, "--key", "k", "--metrics", "m",
                              "--clip-factor", "4", "--momentum-beta", "0.9"])  # fmt: skip
    fed = with_flags(section, vars(args))
    assert (fed.combiner, fed.clip_factor, fed.momentum_beta) == ("median", 4.0, 0.9)
    assert (fed.server_lr, fed.first_server_lr) == (1.0, 1.0)  # chosen on validation
    assert (fed.objective, fed.proximal_mu) == ("visc", 0.0)
    args = parser.parse_args(["round", "--model", MODEL, "--key", "k", "--metrics", "m",
                              "--objective", "self", "--proximal-mu", "0.01"])  # fmt: skip
    assert (with_flags(section, vars(args)).objective, args.proximal_mu) == ("self", 0.01)
    args = parser.parse_args(["round", "--model", MODEL, "--key", "k", "--metrics", "m",
                              "--first-server-lr", "0.5", "--server-lr", "2"])  # fmt: skip
    rates = with_flags(section, vars(args))
    assert (rates.first_server_lr, rates.server_lr) == (0.5, 2.0)
    with pytest.raises(SystemExit):
        parser.parse_args(["round", "--model", MODEL, "--key", "k", "--metrics", "m",
                           "--combiner", "mode"])  # fmt: skip
    monkeypatch.setenv("VISC_TRAINER__ROUND__COMBINER", "mode")
    with pytest.raises(ConfigError, match=r"trainer\.round\.combiner"):
        load_settings(TrainerSettings)


def test_a_round_candidate_must_improve_by_the_required_margin() -> None:
    latest = ModelRecord(MODEL, "v1", ModelState.PROMOTED, "0" * 64, "models/x", {"epe_m": 0.1},
                         {}, 0.0)  # fmt: skip
    assert decide(ROUND_GATE, {"epe_m": 0.0995}, latest).passed is False  # 0.5 %: noise
    passed = decide(ROUND_GATE, {"epe_m": 0.098}, latest)
    assert passed.passed
    assert "meets the required improvement 0.01" in passed.reason
