"""One of four vehicles attacks a round of the real RadarFlowNet: the robust aggregate stays
within 2 % of the honest vehicles' aggregate, and the attacker is named in the summary.

The three honest vehicles and the attacker's own honest step are genuine training steps (three
Adam steps of RaFlow's L_self on each vehicle's own seeded radar scenes, from one base); their
deltas agree closely (cosines about 0.9), as deltas from one base on one task do.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np
import pytest

from shared.federated import dump_update
from shared.ids import sha256_bytes
from tests.trainer.federated.vehicles import (
    base_model,
    held_out_epe,
    held_out_loss,
    state,
    trained_weights,
)
from trainer.federated import (
    COSINE_OFF,
    AggregationRule,
    RoundRules,
    VehicleUpdate,
    aggregate,
)

Weights = dict[str, np.ndarray]
HONEST = ("car-a", "car-b", "car-c")
ATTACKER = "car-d"
#: Large enough that the round's hard cap never decides: the screens and combiners must.
NO_CAP = 1e9
#: The rules each attack is tried against: today's defaults, and the two robust combiners with
#: clipping at twice the median norm.
RULES = {
    "default": RoundRules().aggregation,
    "median": AggregationRule(combiner="median", clip_factor=2.0),
    "trimmed_mean": AggregationRule(combiner="trimmed_mean", clip_factor=2.0),
}


@pytest.fixture(scope="module")
def fleet() -> tuple[Weights, dict[str, Weights]]:
    """The base and each vehicle's honestly trained weights (the attacker's too)."""
    base = state(base_model())
    trained = {v: trained_weights(base, seed) for seed, v in enumerate((*HONEST, ATTACKER), 1)}
    return base, trained


def moved(base: Weights, weights: Weights, by: float) -> Weights:
    """``base + by * (weights - base)``, in the base's dtypes."""
    return {k: (v.astype(np.float64) + by * (weights[k].astype(np.float64) - v)).astype(v.dtype)
            for k, v in base.items()}  # fmt: skip


def flat_delta(base: Weights, weights: Mapping[str, np.ndarray]) -> np.ndarray:
    return np.concatenate(
        [(np.asarray(weights[k], np.float64) - base[k]).ravel() for k in sorted(base)]
    )


def noise(base: Weights, own: Weights) -> Weights:
    """Seeded Gaussian noise 50 x as long as an honest delta."""
    rng = np.random.default_rng(7)
    raw = {k: rng.standard_normal(v.shape) for k, v in base.items()}
    scale = (
        50
        * np.linalg.norm(flat_delta(base, own))
        / np.linalg.norm(np.concatenate([r.ravel() for r in raw.values()]))
    )
    return {k: (v + scale * raw[k]).astype(v.dtype) for k, v in base.items()}


def with_nan(base: Weights, own: Weights) -> Weights:
    bad = {k: v.copy() for k, v in own.items()}
    first = next(k for k, v in bad.items() if v.dtype.kind == "f")
    bad[first].flat[0] = np.nan
    return bad


Attack = Callable[[Weights, Weights], Weights]
ATTACKS: dict[str, Attack] = {
    "sign_flip": lambda base, own: moved(base, own, -1.0),
    "scaled_x10": lambda base, own: moved(base, own, 10.0),
    "scaled_x100": lambda base, own: moved(base, own, 100.0),
    "large_noise": noise,
    "nan": with_nan,
}


def honest_updates(trained: dict[str, Weights]) -> list[VehicleUpdate]:
    return [VehicleUpdate(v, 32, trained[v]) for v in HONEST]


def relative_error(base: Weights, got: Weights, honest: Weights) -> float:
    want = flat_delta(base, honest)
    return float(np.linalg.norm(flat_delta(base, got) - want) / np.linalg.norm(want))


def test_the_honest_deltas_are_genuine_training_steps_that_agree(
    fleet: tuple[Weights, dict[str, Weights]],
) -> None:
    base, trained = fleet
    deltas = np.stack([flat_delta(base, trained[v]) for v in (*HONEST, ATTACKER)])
    unit = deltas / np.linalg.norm(deltas, axis=1, keepdims=True)
    cosines = unit @ unit.T
    assert np.all(cosines[np.triu_indices(4, 1)] > 0.5)
    assert all(held_out_loss(trained[v]) < held_out_loss(base) for v in HONEST)


@pytest.mark.parametrize("rule_name", sorted(RULES))
@pytest.mark.parametrize("attack", sorted(ATTACKS))
def test_one_attacker_of_four_is_named_and_the_aggregate_stays_within_2_percent(
    fleet: tuple[Weights, dict[str, Weights]], attack: str, rule_name: str
) -> None:
    base, trained = fleet
    rule = RULES[rule_name]
    honest, _ = aggregate(base, honest_updates(trained), NO_CAP, rule)
    bad = VehicleUpdate(ATTACKER, 32, ATTACKS[attack](base, trained[ATTACKER]))
    merged, summary = aggregate(base, [*honest_updates(trained), bad], NO_CAP, rule)
    assert relative_error(base, merged, honest) <= 0.02
    named = {**summary.refused, **summary.clipped}
    assert list(named) == [ATTACKER], named
    assert summary.vehicles == HONEST or ATTACKER in summary.clipped
    assert all(np.all(np.isfinite(v)) for v in merged.values())


@pytest.mark.parametrize("rule_name", sorted(RULES))
def test_an_update_built_on_a_stale_base_is_refused_by_name(
    fleet: tuple[Weights, dict[str, Weights]], rule_name: str
) -> None:
    base, trained = fleet
    old = state(base_model(seed=5))  # the model the vehicle still runs
    stale = VehicleUpdate(ATTACKER, 32, trained_weights(old, 4), base_sha256=sha256_bytes(
        dump_update(old)))  # fmt: skip
    round_base = sha256_bytes(dump_update(base))
    honest, _ = aggregate(base, honest_updates(trained), NO_CAP, RULES[rule_name],
                          base_sha256=round_base)  # fmt: skip
    merged, summary = aggregate(base, [*honest_updates(trained), stale], NO_CAP,
                                RULES[rule_name], base_sha256=round_base)  # fmt: skip
    assert relative_error(base, merged, honest) == 0.0
    assert list(summary.refused) == [ATTACKER]
    assert "stale" in summary.refused[ATTACKER]
    assert round_base in summary.refused[ATTACKER]


def test_held_out_loss_and_epe_of_the_attacked_aggregate_are_within_2_percent_of_the_honest(
    fleet: tuple[Weights, dict[str, Weights]],
) -> None:
    base, trained = fleet
    rule = RoundRules().aggregation
    honest_weights, _ = aggregate(base, honest_updates(trained), NO_CAP, rule)
    honest = (held_out_loss(honest_weights), held_out_epe(honest_weights))
    for attack in ("sign_flip", "scaled_x100", "large_noise"):
        bad = VehicleUpdate(ATTACKER, 32, ATTACKS[attack](base, trained[ATTACKER]))
        merged, _ = aggregate(base, [*honest_updates(trained), bad], NO_CAP, rule)
        got = (held_out_loss(merged), held_out_epe(merged))
        assert got == pytest.approx(honest, rel=0.02), attack


def test_the_defence_matters_mean_without_screens_or_clipping_fails_the_x100_attack(
    fleet: tuple[Weights, dict[str, Weights]],
) -> None:
    base, trained = fleet
    naked = AggregationRule(outlier_factor=0, min_cosine=COSINE_OFF)
    honest, _ = aggregate(base, honest_updates(trained), NO_CAP, naked)
    bad = VehicleUpdate(ATTACKER, 32, ATTACKS["scaled_x100"](base, trained[ATTACKER]))
    merged, summary = aggregate(base, [*honest_updates(trained), bad], NO_CAP, naked)
    assert relative_error(base, merged, honest) > 10  # the attacker's delta dominates
    assert (summary.refused, summary.clipped) == ({}, {})  # and nobody noticed
    assert held_out_loss(merged) > 10 * held_out_loss(honest)
    assert held_out_epe(merged) > 1.5 * held_out_epe(honest)


@pytest.mark.parametrize("attack", ["sign_flip", "scaled_x10", "scaled_x100", "large_noise"])
def test_the_median_alone_holds_the_held_out_loss_where_the_screens_are_off(
    fleet: tuple[Weights, dict[str, Weights]], attack: str
) -> None:
    # No screen removes the attacker here: the coordinate-wise median bounds it by the honest
    # values, coordinate by coordinate. Its delta differs from the honest median by about a
    # sixth (three honest values against four), but the loss the step reaches barely moves.
    base, trained = fleet
    alone = AggregationRule(combiner="median", outlier_factor=0, min_cosine=COSINE_OFF)
    honest, _ = aggregate(base, honest_updates(trained), NO_CAP, alone)
    bad = VehicleUpdate(ATTACKER, 32, ATTACKS[attack](base, trained[ATTACKER]))
    merged, summary = aggregate(base, [*honest_updates(trained), bad], NO_CAP, alone)
    assert summary.vehicles == (*HONEST, ATTACKER)
    assert relative_error(base, merged, honest) < 0.3
    assert held_out_loss(merged) == pytest.approx(held_out_loss(honest), rel=0.02)
    assert held_out_epe(merged) == pytest.approx(held_out_epe(honest), rel=0.02)
