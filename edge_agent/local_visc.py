"""Local training with the full VISC objective on the vehicle's own label shards (federated VISC).

A vehicle that labels its own logs (camera + IMU + radar, on the vehicle) keeps label shards
(:mod:`shared.labels`). :func:`read_shard_samples` reads them into training samples with the
trainer's very conversion (:func:`radarflow.data.shard_samples`, radar gaps left out, clouds cut
to the trainer's ``max_points``), up to a pair limit, and says which shards gave how many pairs
and how good their labels are. :func:`train_visc_locally` fine-tunes a copy of the running network
on them with :class:`~radarflow.losses.VISCObjective` at the trainer's default
:class:`~radarflow.losses.LossConfig` (L_trans, L_dyn, L_opt, L_self, L_seg), through the same
loop as the L_self rounds (:func:`edge_agent.local_training.fit`: bounded threads, a copy of the
network, a stop between steps, FedProx's proximal term). :func:`visc_update_from_shards` is both
in one call. No image and no label leaves the vehicle: only the weights and the figures here.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import torch

from edge_agent.errors import LocalTrainingError
from edge_agent.local_training import (
    LocalUpdate,
    TrainingPlan,
    check_pairs,
    copy_network,
    fit,
    limited_threads,
    trained_state,
)
from radarflow.data import BUCKETS, PairSample, batch_loss, collate, shard_samples
from radarflow.losses import LossConfig, VISCObjective
from radarflow.model import ModelInputError, RadarFlowNet
from shared.federated import LabelQuality, ShardUse
from shared.ids import sha256_file
from shared.labels import FLAG_NAMES, LabelShardError, read_shard


@dataclass(frozen=True)
class ShardSamples:
    """Samples read from label shards, the shards used, their quality and the unreadable ones.

    ``quality.labelled_share``: of the shard pairs considered (read in order until the limit was
    reached, radar gaps included), the share trained on with a pose label (pair confidence >
    0); ``quality.flags``: trained pairs per shard flag (radar gaps are never trained on).
    """

    samples: list[PairSample]
    shards: tuple[ShardUse, ...]
    quality: LabelQuality
    unreadable: dict[str, str]


def read_shard_samples(
    paths: Iterable[Path | str], limit: int, max_points: int = BUCKETS[-1]
) -> ShardSamples:
    """Up to ``limit`` training samples from the label shards at ``paths``, in that order.

    Radar-gap pairs are left out (as the trainer's dataset does) and clouds cut to
    ``max_points``. A shard that cannot be read is skipped and named in ``unreadable``; a second
    shard of a log already read is skipped too (each log counts once).
    """
    samples: list[PairSample] = []
    used: list[ShardUse] = []
    unreadable: dict[str, str] = {}
    flags = dict.fromkeys(FLAG_NAMES, 0)
    considered = 0
    for path in map(Path, paths):
        if len(samples) >= limit:
            break
        try:
            digest = sha256_file(path)
            shard = read_shard(path)
        except (LabelShardError, OSError) as err:
            unreadable[str(path)] = str(err)
            continue
        if any(u.log_id == shard.log_id for u in used):
            unreadable[str(path)] = f"a second shard of log {shard.log_id}"
            continue
        bits = shard.arrays["pair_flags"]
        taken = 0
        for sample in shard_samples(shard):
            if len(samples) >= limit:
                break
            considered += 1
            if sample.gap:
                continue
            for k, name in enumerate(FLAG_NAMES):
                flags[name] += bool(bits[sample.index] & (1 << k))
            samples.append(sample.truncated(max_points))
            taken += 1
        if taken:
            used.append(ShardUse(shard.log_id, digest, taken))
    labelled = sum(s.targets is not None and s.targets.pose_weight > 0 for s in samples)
    quality = LabelQuality(labelled / considered if considered else 0.0, flags)
    return ShardSamples(samples, tuple(used), quality, unreadable)


def mean_terms(
    model: torch.nn.Module, objective: VISCObjective, samples: Sequence[PairSample]
) -> dict[str, float]:
    """The mean total (``"total"``) and each term of the objective, one sample at a time."""
    sums: dict[str, float] = {}
    with torch.no_grad():
        for sample in samples:
            result = batch_loss(model, objective, collate([sample]))
            for name, value in {"total": result.total, **result.terms}.items():
                sums[name] = sums.get(name, 0.0) + float(value)
    return {k: v / max(len(samples), 1) for k, v in sums.items()}


def train_visc_locally(
    network: RadarFlowNet,
    samples: Sequence[PairSample],
    plan: TrainingPlan,
    *,
    loss_config: LossConfig | None = None,
    stop: threading.Event | None = None,
) -> LocalUpdate:
    """Fine-tune a copy of ``network`` on labelled ``samples`` with the VISC objective.

    ``network`` is never modified. ``loss_before`` / ``loss_after`` are the mean objective over
    the samples (one at a time, no proximal term); ``terms`` each term's mean after training.

    Raises:
        TooFewLocalPairsError: fewer than ``plan.min_pairs`` samples.
        LocalTrainingError: the loss or a weight became non-finite, or the model failed.
        StoppedError: ``stop`` was set (checked between steps).
    """
    check_pairs(len(samples), plan, "labelled pairs")
    started = time.perf_counter()
    objective = VISCObjective(loss_config or LossConfig())
    model = copy_network(network)
    model.train()
    with limited_threads(plan.threads):
        try:
            before = mean_terms(model, objective, samples)["total"]
            if not math.isfinite(before):
                raise LocalTrainingError(f"the VISC loss of the running model is {before}")
            fit(model, len(samples),
                lambda idx: batch_loss(model, objective, collate([samples[i] for i in idx])).total,
                plan, stop, "the VISC loss")  # fmt: skip
            state = trained_state(model)
            terms = mean_terms(model, objective, samples)
        except (RuntimeError, ValueError, ModelInputError) as err:  # e.g. the rigid fit's eigh
            raise LocalTrainingError(f"local VISC training failed: {err}") from err
    after = terms.pop("total")
    if not math.isfinite(after):
        raise LocalTrainingError(f"the VISC loss after local training is {after}")
    seconds = time.perf_counter() - started
    return LocalUpdate(state, len(samples), plan.steps, before, after, seconds, "visc", terms)


def visc_update_from_shards(
    network: RadarFlowNet,
    shard_paths: Iterable[Path | str],
    plan: TrainingPlan,
    *,
    max_pairs: int = 256,
    loss_config: LossConfig | None = None,
    stop: threading.Event | None = None,
) -> LocalUpdate:
    """One vehicle's local VISC update from its label shard files (at most ``max_pairs`` pairs).

    The returned update names the shards trained on (``shards``: log id, shard file sha256,
    pairs; their pairs sum to ``n_pairs``) and their label quality (``quality``, see
    :class:`ShardSamples`): the update request's ``shards`` and ``label_quality``. Raises as
    :func:`train_visc_locally` (TooFewLocalPairsError when the shards hold too few pairs).
    """
    found = read_shard_samples(shard_paths, max_pairs)
    update = train_visc_locally(network, found.samples, plan, loss_config=loss_config, stop=stop)
    return replace(update, shards=found.shards, quality=found.quality)
