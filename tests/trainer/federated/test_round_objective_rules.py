"""The round rules' objective and FedProx mu reach the spec the runner signs and serves."""

from __future__ import annotations

from pathlib import Path

import pytest
import zenoh

from tests.ingest.conftest import Fleet, make_fleet
from tests.trainer.federated.test_rounds import (
    fetch_spec,
    fleet,
    publish_base,
    start_round,
    trainer_session,
)
from trainer.federated import RoundRules, RoundRulesError

__all__ = ["fleet", "make_fleet", "trainer_session"]


def test_a_visc_round_with_fedprox_is_served_signed_with_both(
    fleet: Fleet, trainer_session: zenoh.Session, tmp_path: Path
) -> None:
    publish_base(fleet, tmp_path)
    running = start_round(fleet, trainer_session, tmp_path, objective="visc", proximal_mu=0.05)
    spec = fetch_spec(fleet.session)  # verified with the operator's key
    running.runner.stop.set()
    assert running.join().outcome == "abandoned"
    assert (spec.objective, spec.proximal_mu) == ("visc", 0.05)


def test_the_default_rules_keep_the_l_self_round() -> None:
    rules = RoundRules()
    assert (rules.objective, rules.proximal_mu) == ("self", 0.0)
    with pytest.raises(RoundRulesError, match="objective"):
        RoundRules(objective="oracle")  # type: ignore[arg-type]
    with pytest.raises(RoundRulesError, match="proximal_mu"):
        RoundRules(proximal_mu=-1.0)
