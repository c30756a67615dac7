"""Radar-only inference on the live sensor stream, published under the vehicle's fleet keys.

:class:`RadarTap` wraps the recorder's source and keeps the two latest radar frames as they go
by (the recorder still gets every message). :class:`Inference` runs the slot's model on the
latest pair once per new pair and puts a small JSON summary at
``visc/v1/fleet/{vehicle}/inference``: model version, the radar's ego-motion between the frames
(translation, speed, rotation angle), mean flow, static share and latency. A model that raises
or gives non-finite output is rolled back to the previous one (:meth:`ModelSlot.rollback`).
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

from edge_agent.model_runtime import ModelSlot
from edge_agent.radar_frames import MIN_POINTS, RadarPair, clean_cloud, subsample
from edge_agent.sources import SensorMessage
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
    ) -> None:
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
                out = loaded.network(pc1, pc2)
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
        self.runs += 1
        self.last = summary
        if self.put is not None:
            self.put(self.key, encode_json(summary))
        return InferenceResult("ran", summary)
