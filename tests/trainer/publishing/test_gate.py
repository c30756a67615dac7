"""The gate's guards: other metrics that may get worse only by an absolute margin, named when
they fail; one ``decide`` for every publishing path."""

from __future__ import annotations

from typing import Any

import pytest

from shared.catalog import ModelRecord, ModelState
from trainer.federated.rounds import ROUND_GATE
from trainer.publishing import CandidateMetricsError, GateRule, MetricGuard, decide

GUARDED = GateRule("epe_m", -0.01, guards=(MetricGuard("acc_r", 0.01), MetricGuard("miou", 0.01)))


def promoted(**metrics: Any) -> ModelRecord:
    return ModelRecord("radar-flow", "v1", ModelState.PROMOTED, "0" * 64, "models/x", metrics,
                       {}, 0.0)  # fmt: skip


LATEST = promoted(epe_m=0.10, acc_r=0.90, miou=0.80)


def test_a_candidate_better_on_epe_and_within_the_margins_passes() -> None:
    decision = decide(GUARDED, {"epe_m": 0.098, "acc_r": 0.895, "miou": 0.81}, LATEST)
    assert decision.passed
    assert "acc_r 0.895 against 0.9: fell by 0.005" in decision.reason
    assert "miou 0.81 against 0.8: did not get worse" in decision.reason
    assert "failed" not in decision.reason


def test_each_metric_that_fails_is_named_in_the_reason() -> None:
    accr = decide(GUARDED, {"epe_m": 0.098, "acc_r": 0.88, "miou": 0.80}, LATEST)
    assert not accr.passed
    assert accr.reason.startswith("failed on acc_r: ")
    assert "more than the allowed 0.01" in accr.reason
    both = decide(GUARDED, {"epe_m": 0.099999, "acc_r": 0.90, "miou": 0.7}, LATEST)
    assert both.reason.startswith("failed on epe_m, miou: ")
    assert "short of the required improvement 0.01" in both.reason


def test_a_guard_on_a_lower_is_better_metric_limits_its_rise() -> None:
    rule = GateRule("miou", 0.0, guards=(MetricGuard("rte_m", 0.005),))
    latest = promoted(miou=0.8, rte_m=0.02)
    assert decide(rule, {"miou": 0.8, "rte_m": 0.024}, latest).passed
    rose = decide(rule, {"miou": 0.8, "rte_m": 0.03}, latest)
    assert not rose.passed
    assert rose.reason.startswith("failed on rte_m: ")
    assert "rose by 0.01" in rose.reason


def test_a_guard_the_promoted_model_never_recorded_is_not_compared() -> None:
    decision = decide(GUARDED, {"epe_m": 0.098}, promoted(epe_m=0.10))
    assert decision.passed
    assert "acc_r not compared (v1 did not record it)" in decision.reason
    with pytest.raises(CandidateMetricsError, match="acc_r"):  # recorded before, missing now
        decide(GUARDED, {"epe_m": 0.098, "miou": 0.8}, LATEST)


def test_the_first_version_and_a_rule_without_guards_are_judged_as_before() -> None:
    assert decide(GUARDED, {"epe_m": 5.0}, None).passed
    plain = decide(GateRule(), {"epe_m": 0.1, "acc_r": 0.0}, LATEST)
    assert plain.passed
    assert "acc_r" not in plain.reason
    with pytest.raises(CandidateMetricsError, match="allowed worsening"):
        MetricGuard("acc_r", -0.1)


def test_the_round_gate_guards_accr_and_miou_by_one_point() -> None:
    assert ROUND_GATE.guards == (MetricGuard("acc_r", 0.01), MetricGuard("miou", 0.01))
    assert not decide(ROUND_GATE, {"epe_m": 0.09, "acc_r": 0.90, "miou": 0.78}, LATEST).passed
