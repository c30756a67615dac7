"""The fleet's held-out split: a log's side from a hash of its id, recorded in the catalog.

The hash rule is deterministic and needs no state (``sha256("vehicle/log")``'s first 8 bytes
as a fraction of 2^64, held out below ``fraction``), so every trainer agrees on it; the catalog
records each log's side the first time it is seen and that record wins afterwards, so a log
once held out is never trained on, whatever fraction a later round uses.

A small fleet may have no log below the fraction (4 logs at 0.2: 41 % of the time), and a
fleet with nothing held out cannot be scored. So while none of the selected logs is held out,
the new log with the smallest hash fraction is held out (recorded with :data:`FIRST_RULE`):
still a function of the logs alone, and from then on the hash rule decides.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass

from shared.catalog import Catalog, SplitPart, SplitRecord
from trainer.fleet.selection import FleetLog


def hash_fraction(name: str) -> float:
    """``sha256(name)``'s first 8 bytes as a number in [0, 1)."""
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "big") / 2.0**64


def hash_part(log: FleetLog, fraction: float) -> SplitPart:
    """The side the hash rule gives ``log``."""
    return SplitPart.HOLDOUT if hash_fraction(log.name) < fraction else SplitPart.TRAIN


FIRST_RULE = "the first held-out log: the smallest sha256(vehicle/log) of the new logs"


def split_rule(fraction: float) -> str:
    """The rule's name as recorded beside each assignment."""
    return f"sha256(vehicle/log) < {fraction:g}"


@dataclass(frozen=True)
class FleetSplit:
    """The round's training and held-out logs, and a digest naming the held-out set."""

    train: tuple[FleetLog, ...]
    holdout: tuple[FleetLog, ...]

    @property
    def holdout_digest(self) -> str:
        """12 hex of the sha256 of the sorted held-out names (names the data scored on)."""
        names = "\n".join(sorted(f.name for f in self.holdout))
        return hashlib.sha256(names.encode()).hexdigest()[:12]


def assign(catalog: Catalog, logs: Sequence[FleetLog], fraction: float) -> FleetSplit:
    """Record the side of every log not recorded yet and split ``logs`` by the recorded sides."""
    known = {(r.vehicle_id, r.log_id): r.part for r in catalog.list_split()}
    new = [f for f in logs if (f.vehicle_id, f.log_id) not in known]
    held = any(known.get((f.vehicle_id, f.log_id)) == SplitPart.HOLDOUT for f in logs)
    recorded: dict[tuple[str, str], SplitRecord] = {}
    if new and not held and all(hash_part(f, fraction) == SplitPart.TRAIN for f in new):
        first = min(new, key=lambda f: hash_fraction(f.name))
        recorded |= catalog.record_split(
            [(first.vehicle_id, first.log_id, SplitPart.HOLDOUT)], FIRST_RULE
        )
    recorded |= catalog.record_split(
        ((f.vehicle_id, f.log_id, hash_part(f, fraction)) for f in logs), split_rule(fraction)
    )
    train: list[FleetLog] = []
    holdout: list[FleetLog] = []
    for f in logs:
        side = recorded[(f.vehicle_id, f.log_id)].part
        (holdout if side == SplitPart.HOLDOUT else train).append(f)
    return FleetSplit(tuple(train), tuple(holdout))
