"""Sensor sources: where the recorder's messages come from.

A source is an iterator of :class:`SensorMessage` in time order. :class:`ReplaySource` plays
existing ROS 2 MCAP files (real users' bags, or earlier drives), re-timed so the first message
is "now" or with their own stamps; :class:`SimSource` simulates a drive with :mod:`sim`
into a scratch folder (its ground-truth side files stay there, never in the spool) and plays
it back as if live. With ``realtime`` on, playback sleeps to keep the recorded pace. A vehicle
running ROS 2 is recorded live by :class:`edge_agent.rosbag2_source.Rosbag2Source` (the closed
splits ``ros2 bag record`` writes) or :class:`edge_agent.ros2_zenoh.Ros2ZenohSource` (its topics
over rmw_zenoh), both built from the settings by :mod:`edge_agent.ros2_capture`.
"""

from __future__ import annotations

import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from edge_agent.errors import SourceError
from shared.logs import LogError, TopicNames, iter_messages

ClockNs = Callable[[], int]
#: Waits the given seconds (``time.sleep``, or an Event's ``wait`` so a stop cuts it short).
Sleep = Callable[[float], object]


@dataclass(frozen=True)
class SensorMessage:
    """One decoded message: its role (``imu``, ``image``, ...), its time and its record."""

    role: str
    t_ns: int
    record: Any


class ReplaySource:
    """Messages of MCAP files, one file after the other.

    Args:
        paths: the files, played in this order.
        topics: which topic plays which role (messages of other topics are skipped).
        retime: shift stamps so the first message of the first file is ``clock_ns()`` at the
            start (each later file continues where the previous one ended); off keeps stamps.
        realtime: sleep so messages come at their recorded pace.
        stop: an Event that ends the playback early.
    """

    def __init__(
        self,
        paths: Sequence[Path],
        topics: TopicNames | None = None,
        *,
        retime: bool = True,
        realtime: bool = False,
        clock_ns: ClockNs = time.time_ns,
        sleep: Sleep = time.sleep,
        stop: threading.Event | None = None,
    ) -> None:
        self.paths = [Path(p) for p in paths]
        self.topics = topics or TopicNames()
        self.retime = retime
        self.realtime = realtime
        self.clock_ns = clock_ns
        self.sleep = sleep
        self.stop = stop or threading.Event()
        self.messages = 0

    def __iter__(self) -> Iterator[SensorMessage]:
        roles = {topic: role for role, topic in self.topics.by_role().items()}
        offset: int | None = None
        last_out = 0
        started_wall = 0
        for path in self.paths:
            try:
                stream = iter_messages(path, self.topics)
            except (LogError, OSError) as err:
                raise SourceError(f"{path}: cannot replay: {err}") from err
            file_offset: int | None = None
            for message in stream:
                if self.stop.is_set():
                    return
                role = roles.get(message.topic)
                if role is None:
                    continue
                if file_offset is None:  # each file starts where the previous one ended
                    if offset is None:
                        started_wall = self.clock_ns()
                        start = started_wall if self.retime else message.log_time_ns
                        last_out = start
                    else:
                        start = last_out + 1 if self.retime else message.log_time_ns
                    file_offset = start - message.log_time_ns if self.retime else 0
                    offset = file_offset
                t = message.log_time_ns + file_offset
                if self.realtime and self.retime:
                    ahead = (t - self.clock_ns()) / 1e9
                    if ahead > 0:
                        self.sleep(ahead)
                last_out = max(last_out, t)
                self.messages += 1
                yield SensorMessage(role, t, message.record)


class SimSource:
    """A simulated drive of ``seconds`` played back as a live sensor stream.

    The drive is rendered first (``sim.simulate_drive``, which needs OpenGL through EGL)
    into ``work_dir`` or a temporary folder, then replayed re-timed to now.
    """

    def __init__(
        self,
        sim_fields: dict[str, Any],
        work_dir: Path | None = None,
        *,
        realtime: bool = True,
        clock_ns: ClockNs = time.time_ns,
        sleep: Sleep = time.sleep,
        stop: threading.Event | None = None,
    ) -> None:
        self.sim_fields = sim_fields
        self.work_dir = work_dir
        self.realtime = realtime
        self.clock_ns = clock_ns
        self.sleep = sleep
        self.stop = stop or threading.Event()

    def __iter__(self) -> Iterator[SensorMessage]:
        from sim import make_config, simulate_drive  # heavy (OpenGL); only when used

        with tempfile.TemporaryDirectory(prefix="visc-edge-sim-") as tmp:
            out = self.work_dir or Path(tmp)
            result = simulate_drive(make_config(**self.sim_fields), out)
            yield from ReplaySource(
                [result.mcap],
                retime=True,
                realtime=self.realtime,
                clock_ns=self.clock_ns,
                sleep=self.sleep,
                stop=self.stop,
            )
