"""Fleet rounds (``visc train fleet``): scheduled retraining on the fleet's stored data.

:func:`select_fleet` picks the stored logs with label shards, :func:`assign` splits them into
training and held-out logs (recorded in the catalog), :class:`ObjectCache` brings logs and shards
from the store into a bounded local cache, and :class:`FleetRunner` runs a round: train, score
against the promoted model on the held-out logs, gate and publish, or skip with a reason.
"""

from trainer.fleet.cache import ObjectCache
from trainer.fleet.errors import (
    CacheIntegrityError,
    FleetError,
    FleetSettingsError,
)
from trainer.fleet.rounds import GATE_METRIC, FleetJob, FleetResult, FleetRunner, new_round_id
from trainer.fleet.selection import FleetLog, new_since, select_fleet
from trainer.fleet.settings import FleetSection
from trainer.fleet.split import FleetSplit, assign, hash_fraction, hash_part, split_rule

__all__ = [
    "GATE_METRIC",
    "CacheIntegrityError",
    "FleetError",
    "FleetJob",
    "FleetLog",
    "FleetResult",
    "FleetRunner",
    "FleetSection",
    "FleetSettingsError",
    "FleetSplit",
    "ObjectCache",
    "assign",
    "hash_fraction",
    "hash_part",
    "new_round_id",
    "new_since",
    "select_fleet",
    "split_rule",
]
