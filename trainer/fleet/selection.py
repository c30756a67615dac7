"""Which stored logs a fleet round trains on: every one with labels of one labeler version."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from shared.catalog import Catalog, LogState


@dataclass(frozen=True)
class FleetLog:
    """A stored log with its label shard: store keys, the log's sha256, and how much driving."""

    vehicle_id: str
    log_id: str
    log_key: str
    log_sha256: str
    labels_key: str
    duration_s: float
    labelled_at: float

    @property
    def name(self) -> str:
        """``vehicle/log``."""
        return f"{self.vehicle_id}/{self.log_id}"


def select_fleet(catalog: Catalog, labeler_version: str) -> list[FleetLog]:
    """Every ``stored`` (not quarantined) log with labels of ``labeler_version``, by name."""
    logs = {(r.vehicle_id, r.log_id): r for r in catalog.list_logs(state=LogState.STORED)}
    found = []
    for label in catalog.list_labels(labeler_version):
        log = logs.get((label.vehicle_id, label.log_id))
        if log is None:
            continue
        found.append(
            FleetLog(
                vehicle_id=log.vehicle_id,
                log_id=log.log_id,
                log_key=log.object_key,
                log_sha256=log.sha256,
                labels_key=label.object_key,
                duration_s=float(log.duration_s),
                labelled_at=label.created_at,
            )
        )
    return sorted(found, key=lambda f: (f.vehicle_id, f.log_id))


def new_since(logs: Sequence[FleetLog], since: float | None) -> list[FleetLog]:
    """The logs labelled after ``since`` (epoch seconds; None: every log is new)."""
    return [f for f in logs if since is None or f.labelled_at > since]
