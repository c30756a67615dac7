"""`visc demo` pins its fleet split by the logs' places, so two runs train on the same logs
although their log ids (and so their id hashes) carry each run's wall clock."""

from __future__ import annotations

from pathlib import Path

from shared.catalog import DEFAULT_LABELER_VERSION, LogRecord, SplitPart, open_catalog
from shared.config import CatalogSettings
from trainer.fleet import assign, select_fleet
from visc.commands.demo import PINNED_RULE, pinned_split

VEHICLES = ["sim-car-000", "sim-car-001"]
SEGMENT_NS = 10_000_000_000


def fleet(stamps: dict[str, str], start_ns: dict[str, int]) -> list[LogRecord]:
    """Two 10 s segments per vehicle as one demo run names them, newest vehicle first."""
    logs = []
    for vehicle in reversed(VEHICLES):
        for seq in (1, 0):  # listed out of order on purpose
            logs.append(
                LogRecord(
                    vehicle_id=vehicle, log_id=f"{vehicle}-{stamps[vehicle]}-{seq:04d}",
                    object_key=f"logs/{vehicle}/{seq}.mcap", sha256=f"{seq + 1}" * 64,
                    size_bytes=1, duration_s=10.0, start_ns=start_ns[vehicle] + seq * SEGMENT_NS,
                    end_ns=start_ns[vehicle] + (seq + 1) * SEGMENT_NS,
                )
            )  # fmt: skip
    return logs


def places(split: list[tuple[str, str, SplitPart]]) -> list[tuple[str, str, SplitPart]]:
    """The split by vehicle and segment number (the id's last field), not by id."""
    return [(vehicle, log[-4:], part) for vehicle, log, part in split]


def test_two_runs_pin_the_same_split_whatever_clock_their_log_ids_carry() -> None:
    first = fleet(
        {"sim-car-000": "20261221T200434", "sim-car-001": "20261221T200438"},
        {"sim-car-000": 1_797_883_474_934_043_538, "sim-car-001": 1_797_883_478_888_135_179},
    )
    # Later, the second vehicle started first, both segments of a drive in the same second.
    second = fleet(
        {"sim-car-000": "20261221T200921", "sim-car-001": "20261221T200921"},
        {"sim-car-000": 1_797_883_761_130_247_242, "sim-car-001": 1_797_883_761_016_310_000},
    )

    expected = [
        ("sim-car-000", "0000", SplitPart.HOLDOUT),
        ("sim-car-000", "0001", SplitPart.TRAIN),
        ("sim-car-001", "0000", SplitPart.TRAIN),
        ("sim-car-001", "0001", SplitPart.TRAIN),
    ]
    assert places(pinned_split(first, VEHICLES)) == expected
    assert places(pinned_split(second, VEHICLES)) == expected
    # Another vehicle's logs in the catalog are not the demo's to pin.
    stray = fleet({"sim-car-000": "x", "sim-car-001": "y"}, {"sim-car-000": 0, "sim-car-001": 0})
    assert pinned_split(stray, ["sim-car-009"]) == []


def test_the_fleet_trainer_keeps_the_pinned_split_at_any_fraction(tmp_path: Path) -> None:
    logs = fleet({"sim-car-000": "20261221T200921", "sim-car-001": "20261221T200922"},
                 {"sim-car-000": 5 * SEGMENT_NS, "sim-car-001": 3 * SEGMENT_NS})  # fmt: skip
    url = f"sqlite:///{tmp_path / 'catalog.sqlite'}"
    with open_catalog(CatalogSettings(url=url)) as catalog:
        for vehicle in VEHICLES:
            catalog.add_vehicle(vehicle, "1f" * 32)
        for log in logs:
            catalog.register_log(log)
            key = f"labels/{DEFAULT_LABELER_VERSION}/{log.vehicle_id}/{log.log_id}.npz"
            catalog.record_labels(log.vehicle_id, log.log_id, DEFAULT_LABELER_VERSION, key, {})
        catalog.record_split(pinned_split(logs, VEHICLES), PINNED_RULE)

        # 0.99 would hold out nearly every log by hash; the recorded sides win.
        split = assign(catalog, select_fleet(catalog, DEFAULT_LABELER_VERSION), 0.99)

        assert [f.name for f in split.holdout] == ["sim-car-000/sim-car-000-20261221T200921-0000"]
        assert len(split.train) == 3
        assert {r.rule for r in catalog.list_split()} == {PINNED_RULE}
