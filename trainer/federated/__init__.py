"""Federated rounds on the trainer's side: FedAvg of the vehicles' updates, and the round runner
that opens a round, serves its signed spec, waits, aggregates and publishes (``visc train
round``, :mod:`trainer.commands.train_round`)."""

from trainer.federated.aggregate import (
    MIN_FOR_OUTLIERS,
    AggregateSummary,
    VehicleUpdate,
    fedavg,
    load_updates,
    outliers,
)
from trainer.federated.errors import (
    AggregationError,
    NoBaseModelError,
    RoundInProgressError,
    RoundRulesError,
    RoundRunError,
)
from trainer.federated.rounds import RoundResult, RoundRules, RoundRunner, new_round_id

__all__ = [
    "MIN_FOR_OUTLIERS",
    "AggregateSummary",
    "AggregationError",
    "NoBaseModelError",
    "RoundInProgressError",
    "RoundResult",
    "RoundRules",
    "RoundRulesError",
    "RoundRunError",
    "RoundRunner",
    "VehicleUpdate",
    "fedavg",
    "load_updates",
    "new_round_id",
    "outliers",
]
