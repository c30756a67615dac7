"""Radar-only inference on the live sensor stream, published under the vehicle's fleet keys.

:class:`RadarTap` wraps the recorder's source and keeps the two latest radar frames as they go
by (the recorder still gets every message). :class:`Inference` runs the slot's model on the
latest pair once per new pair and puts a small JSON summary at
``visc/v1/fleet/{vehicle}/inference``: model version, the radar's ego-motion between the frames
(translation, speed, rotation angle), mean flow, static share and latency. A model that raises
or gives non-finite output is rolled back to the previous one (:meth:`ModelSlot.rollback`).

Given the spool, each inferred pair's uncertainty (:mod:`edge_agent.uncertainty`) is added to a
tally of the segment being recorded (:meth:`Spool.open_segment`); once that segment is in
``ready/`` the tally is written to its sidecar (one atomic write per segment, from this thread:
the recorder never waits on it). A pair is counted in the segment open when it is inferred, so a
pair at a rotation may count in the next one; the open segment's tally lives in memory until
then (:meth:`Inference.flush` writes what it can at shutdown; a crash loses it, and a salvaged
segment has no record).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import torch

from edge_agent.errors import LogMissingError, SpoolError
from edge_agent.model_runtime import ModelSlot
from edge_agent.radar_frames import MIN_POINTS, RadarPair, clean_cloud, subsample
from edge_agent.sources import SensorMessage
from edge_agent.spool import Spool
from edge_agent.uncertainty import PairUncertainty, SegmentUncertainty, pair_uncertainty
from ego_velocity import RadarInputError
from radarflow.losses import LossInputError, SelfSupervisedLoss
from shared.observability import event
from shared.transport.keys import fleet_key
from shared.transport.messages import encode_json

logger = logging.getLogger("visc.edge.inference")

INFERENCE_SCHEMA_VERSION = 1
RADAR_ROLE = "radar"


class RadarTap:
    """An iterable over ``source`` that remembers the two latest radar frames."""

    def __init__(self, source: Iterable[SensorMessage]) -> None:
        self.source = source
        self._lock = threading.Lock()
        self._last: tuple[int, np.ndarray] | None = None
        self._pair: RadarPair | None = None
        self._seq = 0

    def __iter__(self) -> Iterator[SensorMessage]:
        for message in self.source:
            if message.role == RADAR_ROLE:
                self.add(message.t_ns, message.record.points)
            yield message

    def add(self, t_ns: int, points: np.ndarray) -> None:
        """Take one radar frame (also for tests and other feeds)."""
        cloud = clean_cloud(points)
        with self._lock:
            if len(cloud) < MIN_POINTS:
                return
            if self._last is not None:
                self._seq += 1
                self._pair = RadarPair(self._seq, self._last[0], t_ns, self._last[1], cloud)
            self._last = (t_ns, cloud)

    def latest(self) -> RadarPair | None:
        with self._lock:
            return self._pair


@dataclass(frozen=True)
class InferenceResult:
    outcome: Literal["ran", "idle", "failed"]
    summary: dict[str, Any] = field(default_factory=dict)
    error: str = ""


class Inference:
    """Runs the slot's model on each new radar pair and publishes the summary."""

    def __init__(
        self,
        slot: ModelSlot,
        tap: RadarTap,
        vehicle: str,
        put: Callable[[str, bytes], object] | None = None,
        clock_ns: Callable[[], int] = time.time_ns,
        spool: Spool | None = None,
    ) -> None:
        """``spool``: record each segment's uncertainty in its sidecar (none without it)."""
        self.slot = slot
        self.tap = tap
        self.vehicle = vehicle
        self.key = fleet_key(vehicle, "inference")
        self.put = put
        self.clock_ns = clock_ns
        self.runs = 0
        self.last: dict[str, Any] = {}
        self.last_error = ""
        self._done: tuple[int, str] | None = None
        self.spool = spool
        self._loss = SelfSupervisedLoss() if spool is not None else None
        self._tally: tuple[str, SegmentUncertainty] | None = None

    def step(self) -> InferenceResult:
        """Infer on the latest pair if it (or the model) is new since the last run."""
        loaded = self.slot.current  # one read: this whole step uses one model
        pair = self.tap.latest()
        if loaded is None or pair is None or self._done == (pair.seq, loaded.version):
            return InferenceResult("idle")
        started = time.perf_counter()
        try:
            with torch.no_grad():
                pc1 = torch.from_numpy(subsample(pair.pc1))[None]  # (1, N, 5)
                pc2 = torch.from_numpy(subsample(pair.pc2))[None]  # (1, M, 5)
                out = loaded.network(pc1, pc2, interval=pair.dt_s)
            flow, R, t = out.flow[0], out.R[0].double(), out.t[0].double()  # (N, 3), (3, 3), (3,)
            if not (torch.isfinite(flow).all() and torch.isfinite(R).all()):
                raise ValueError("non-finite flow or rotation")
        except (RuntimeError, ValueError) as err:
            now = self.slot.rollback(loaded.version)
            self.last_error = f"model {loaded.version} failed at inference: {err}"
            event(logger, "model_rolled_back", logging.WARNING, failed=loaded.version,
                  running=now.version if now else "none", error=str(err))  # fmt: skip
            return InferenceResult("failed", error=self.last_error)
        latency_ms = (time.perf_counter() - started) * 1e3
        self._done = (pair.seq, loaded.version)
        dt = max((pair.t2_ns - pair.t1_ns) * 1e-9, 1e-9)
        cos_angle = max(-1.0, min(1.0, (float(torch.trace(R)) - 1.0) / 2.0))
        summary = {
            "v": INFERENCE_SCHEMA_VERSION,
            "vehicle": self.vehicle,
            "model": loaded.manifest.name,
            "version": loaded.version,
            "t_ns": pair.t2_ns,
            "points": int(pc1.shape[1]),
            "latency_ms": round(latency_ms, 2),
            "ego_translation_m": [round(float(x), 4) for x in t],
            "ego_speed_m_s": round(float(torch.linalg.norm(t)) / dt, 3),
            "ego_rotation_deg": round(math.degrees(math.acos(cos_angle)), 3),
            "mean_flow_m": round(float(flow.norm(dim=-1).mean()), 4),
            "static_fraction": round(float(out.is_static[0].float().mean()), 3),
        }
        if self._loss is not None:
            summary.update(self._uncertainty(pc1, pc2, out, pair.dt_s, loaded.version))
        self.runs += 1
        self.last = summary
        if self.put is not None:
            self.put(self.key, encode_json(summary))
        return InferenceResult("ran", summary)

    def _uncertainty(
        self, pc1: torch.Tensor, pc2: torch.Tensor, out: Any, dt_s: float, version: str
    ) -> dict[str, Any]:
        """Tally this pair's uncertainty in the open segment; its fields for the summary."""
        assert self._loss is not None  # only called with a spool
        assert self.spool is not None
        started = time.perf_counter()
        try:
            with torch.no_grad():
                pair = pair_uncertainty(pc1, pc2, out, dt_s, self._loss)
        except (LossInputError, RadarInputError, RuntimeError, ValueError) as err:
            event(logger, "uncertainty_skipped", logging.WARNING, error=str(err))
            return {}
        self._count(self.spool.open_segment(), pair, version)
        return {
            "static_residual_m_s": round(pair.static_residual_m_s, 4),
            "l_self": round(pair.l_self, 4),
            "dynamic_share": round(pair.dynamic_share, 3),
            "ego_disagreement_m_s": None
            if pair.ego_disagreement_m_s is None
            else round(pair.ego_disagreement_m_s, 4),
            "uncertainty_ms": round((time.perf_counter() - started) * 1e3, 2),
        }

    def _count(self, log: str | None, pair: PairUncertainty, version: str) -> None:
        if self._tally is not None and self._tally[0] != log:
            self.flush()
        if log is None:
            return  # not recording (paused, or between segments)
        if self._tally is None:
            self._tally = (log, SegmentUncertainty.first(pair, version))
        else:
            self._tally = (log, self._tally[1].add(pair, version))

    def flush(self) -> bool:
        """Write the tally to its segment's sidecar if that segment is in ``ready/``; whether
        it was written (a segment still open keeps its tally, one gone drops it)."""
        if self._tally is None or self.spool is None:
            return False
        log, record = self._tally
        if self.spool.open_segment() == log:
            return False
        self._tally = None
        try:
            self.spool.update(log, uncertainty=record)
        except LogMissingError:
            return False  # set aside by the salvage or removed: nothing to record on
        except SpoolError as err:
            event(logger, "uncertainty_not_saved", logging.WARNING, log=log, error=str(err))
            return False
        return True
