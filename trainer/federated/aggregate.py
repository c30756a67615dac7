"""FedAvg: the vehicles' weights averaged, each weighted by the radar frame pairs it trained on.

``new = base + sum_i w_i (theta_i - base)`` with ``w_i = n_i / sum_j n_j``, which is the weighted
mean of the vehicles' weights; computed as a sum of deltas in float64, then cast back to each
tensor's dtype (integers rounded). Every update is checked again with
:func:`shared.federated.check_update` before it counts (defence in depth: ingest checked it on
arrival, the trainer trusts the stored object no more than the request that brought it).

Two guards against a vehicle that lies: ``n_i`` is the vehicle's own claim, so it counts as at
most the round's ``max_pairs`` (ingest refuses more; the cap here holds whatever the store
says); and with ``outlier_factor`` k > 0 and at least :data:`MIN_FOR_OUTLIERS` updates, an
update whose delta norm is over k times the median delta norm is left out (named in
``refused``) before averaging. With k >= 1 fewer than half the updates can be left out: a
few poisoned updates cannot move the median enough to exclude the honest majority.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np

from shared.catalog import Catalog
from shared.errors import VISCError
from shared.federated import check_update, load_update
from shared.store import ObjectStore
from trainer.federated.errors import AggregationError

#: Updates needed before any is judged an outlier (with two, the median is their mean).
MIN_FOR_OUTLIERS: Final = 3


@dataclass(frozen=True)
class VehicleUpdate:
    """One vehicle's weights for a round and how many radar frame pairs it trained on."""

    vehicle: str
    n_pairs: int
    weights: Mapping[str, np.ndarray]


@dataclass(frozen=True)
class AggregateSummary:
    """What went into an aggregate: the vehicles, their pairs, weights and delta norms."""

    vehicles: tuple[str, ...]
    pairs: int
    weights: Mapping[str, float]
    delta_norms: Mapping[str, float]
    delta_norm: float
    refused: Mapping[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "vehicles": list(self.vehicles),
            "pairs": self.pairs,
            "weights": dict(self.weights),
            "delta_norms": dict(self.delta_norms),
            "delta_norm": self.delta_norm,
            "refused": dict(self.refused),
        }


def outliers(norms: Mapping[str, float], factor: float) -> dict[str, str]:
    """The vehicles whose delta norm is over ``factor`` times the median, with the reason.

    Nothing is left out with ``factor`` 0, fewer than :data:`MIN_FOR_OUTLIERS` updates, or a
    median of 0 (most vehicles sent the base back: no scale to judge by).

    Raises:
        AggregationError: ``factor`` is neither 0 nor a finite number >= 1.
    """
    check_outlier_factor(factor)
    if factor == 0 or len(norms) < MIN_FOR_OUTLIERS:
        return {}
    median = float(np.median(list(norms.values())))
    if median <= 0:
        return {}
    return {
        vehicle: (
            f"delta norm {norm:.6g} is over {factor:g} x the median {median:.6g} of the "
            f"{len(norms)} updates: left out as an outlier"
        )
        for vehicle, norm in norms.items()
        if norm > factor * median
    }


def check_outlier_factor(factor: float) -> float:
    """``factor`` if it is 0 (off) or a finite number >= 1, else AggregationError."""
    if isinstance(factor, bool) or not isinstance(factor, int | float):
        raise AggregationError(f"outlier factor {factor!r} is not a number")
    if not (factor == 0 or (math.isfinite(factor) and factor >= 1)):
        raise AggregationError(f"outlier factor {factor!r} must be 0 (off) or a number >= 1")
    return float(factor)


def fedavg(
    base: Mapping[str, np.ndarray],
    updates: Sequence[VehicleUpdate],
    max_delta_norm: float,
    *,
    max_pairs: int | None = None,
    outlier_factor: float = 0.0,
) -> tuple[dict[str, np.ndarray], AggregateSummary]:
    """The pair-weighted mean of ``updates`` (each checked against ``base``) and its summary.

    A vehicle's pairs count as at most ``max_pairs`` (None: uncapped); outliers by delta norm
    (see :func:`outliers`) are left out and named in the summary's ``refused``.
    ``delta_norms`` holds every checked update's norm, outliers included.

    Raises:
        AggregationError: no updates, a vehicle twice, a pair count below 1, a bad
            ``max_pairs`` or ``outlier_factor``.
        UpdateRejectedError: an update that fails :func:`check_update`.
    """
    if not updates:
        raise AggregationError("no updates to aggregate")
    vehicles = [u.vehicle for u in updates]
    if len(set(vehicles)) != len(vehicles):
        raise AggregationError(f"a vehicle appears twice among {sorted(vehicles)}")
    if any(isinstance(u.n_pairs, bool) or u.n_pairs < 1 for u in updates):
        raise AggregationError("every update must count at least one training pair")
    if max_pairs is not None and (isinstance(max_pairs, bool) or max_pairs < 1):
        raise AggregationError(f"max_pairs {max_pairs!r} must be an integer >= 1")
    norms = {
        u.vehicle: check_update(
            base, u.weights, max_delta_norm, f"update of {u.vehicle}"
        ).delta_norm
        for u in updates
    }
    left_out = outliers(norms, outlier_factor)
    kept = [u for u in updates if u.vehicle not in left_out]
    counted = {u.vehicle: u.n_pairs if max_pairs is None else min(u.n_pairs, max_pairs)
               for u in kept}  # fmt: skip
    total = sum(counted.values())
    shares = {v: n / total for v, n in counted.items()}
    merged: dict[str, np.ndarray] = {}
    squared = 0.0
    for name, ref in base.items():
        ref64 = np.asarray(ref, np.float64)
        delta = np.zeros_like(ref64)
        for u in kept:
            delta += shares[u.vehicle] * (np.asarray(u.weights[name], np.float64) - ref64)
        squared += float(np.sum(delta * delta))
        value = ref64 + delta
        if np.asarray(ref).dtype.kind in "iub":
            value = np.rint(value)
        merged[name] = value.astype(np.asarray(ref).dtype)
    summary = AggregateSummary(
        vehicles=tuple(u.vehicle for u in kept),
        pairs=total,
        weights=shares,
        delta_norms=norms,
        delta_norm=float(np.sqrt(squared)),
        refused=left_out,
    )
    return merged, summary


def load_updates(
    store: ObjectStore,
    catalog: Catalog,
    round_id: str,
    base: Mapping[str, np.ndarray],
    max_delta_norm: float,
) -> tuple[list[VehicleUpdate], dict[str, str]]:
    """The round's updates read from the store and checked again; and the refused ones.

    An update whose object is missing, is not the sha256 the catalog holds, or fails
    :func:`check_update` is left out, with the reason, rather than spoiling the round.
    """
    kept: list[VehicleUpdate] = []
    refused: dict[str, str] = {}
    for held in catalog.list_updates(round_id):
        what = f"update of {held.vehicle_id} to round {round_id} ({held.object_key})"
        try:
            info = store.head(held.object_key)
            if info is None or info.sha256 != held.sha256:
                raise AggregationError(f"{what}: the stored object is not sha256 {held.sha256}")
            weights = load_update(store.get_bytes(held.object_key), what)
            check_update(base, weights, max_delta_norm, what)
        except VISCError as err:
            refused[held.vehicle_id] = str(err)
            continue
        kept.append(VehicleUpdate(held.vehicle_id, held.n_samples, weights))
    return kept, refused
