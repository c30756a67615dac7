"""The ``--supervision`` modes: which targets each log's frame pairs get.

``visc``: the labeler's pseudo-label shards (``<log>.labels.npz``): L_flow + L_trans + L_seg.
``self``: none (RaFlow's L_self only), clouds straight from the MCAP.
``depth``: CMFlow-style cross-modal labels from the depth sensor (:mod:`trainer.data.depth`).
``oracle``: simulator truth in the same form (:mod:`trainer.data.oracle`), the upper bound.
"""

from __future__ import annotations

from typing import Literal, get_args

import numpy as np

from radarflow.data import PairSample, shard_samples
from shared.labels import read_shard
from trainer.data.depth import depth_shard
from trainer.data.errors import DataError, DataNotFoundError
from trainer.data.logs import LogFiles, read_radar
from trainer.data.oracle import oracle_shard

Supervision = Literal["visc", "self", "depth", "oracle"]
SUPERVISIONS: tuple[str, ...] = get_args(Supervision)
GAP_FACTOR = 1.5  # a pair interval above this times the log's median is a radar gap


def _self_samples(files: LogFiles) -> list[PairSample]:
    radar = read_radar(files)
    dts = np.diff(radar.t_ns) * 1e-9
    median = float(np.median(dts)) if len(dts) else 0.0
    return [
        PairSample(
            files.log,
            k,
            radar.clouds[k],
            radar.clouds[k + 1],
            float(dt),
            gap=bool(dt > GAP_FACTOR * median),
        )
        for k, dt in enumerate(dts)
    ]


def log_samples(files: LogFiles, supervision: Supervision) -> list[PairSample]:
    """Every frame pair of one log with the targets of ``supervision``."""
    if supervision == "self":
        return _self_samples(files)
    if supervision == "visc":
        if not files.labels.is_file():
            raise DataNotFoundError(f"{files.labels}: no label shard beside {files.mcap}")
        shard = read_shard(files.labels)
        if shard.log_id != files.log:
            raise DataError(f"{files.labels}: shard of log {shard.log_id!r}, not {files.log!r}")
    elif supervision == "oracle":
        shard = oracle_shard(read_radar(files))
    elif supervision == "depth":
        shard = depth_shard(read_radar(files))
    else:
        raise DataError(f"unknown supervision {supervision!r}; choose from {SUPERVISIONS}")
    return shard_samples(shard, files.log)
