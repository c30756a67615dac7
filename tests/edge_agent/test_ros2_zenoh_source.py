"""``--ros2-zenoh``: samples put on a real Zenoh router as rmw_zenoh publishes them (key, CDR
payload, attachment) become contract sensor messages; hostile ones are counted and dropped; the
recorder's close ends the source's session."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import pytest
import zenoh

from edge_agent.recorder import Recorder
from edge_agent.ros2_zenoh import Reorder, Ros2ZenohSource, subscriptions
from edge_agent.sources import SensorMessage
from edge_agent.spool import Spool
from shared.logs import BODY_FRAME, CAMERA_FRAME, RADAR_FRAME, TopicNames
from tests.edge_agent.conftest import client_session
from tests.edge_agent.ros2_messages import (
    CAMERA_Z,
    CLOUD_TYPE,
    IMAGE_TOPIC,
    IMAGE_TYPE,
    IMU_TOPIC,
    IMU_TYPE,
    INFO_TOPIC,
    INFO_TYPE,
    MAPPING,
    NS,
    RADAR_TOPIC,
    RADAR_X,
    T0,
    TF_TOPIC,
    TF_TYPE,
    camera_info,
    cloud,
    image,
    imu,
    publish,
    tf_static,
    typestore,
)
from tests.waiting import wait_until


@dataclass
class Running:
    """A source iterated on its own thread, as the recorder iterates it."""

    source: Ros2ZenohSource
    stop: threading.Event
    got: list[SensorMessage] = field(default_factory=list)

    def roles(self) -> list[str]:
        return [m.role for m in self.got]


@pytest.fixture
def publisher(endpoint: str) -> Iterator[zenoh.Session]:
    session = client_session(endpoint)
    try:
        yield session
    finally:
        session.close()


def run_source(endpoint: str, pause_s: float = 0.0, **kw: object) -> Iterator[Running]:
    """The source on its own thread (``pause_s`` after each message: a slow recorder)."""
    stop = threading.Event()
    subs = subscriptions(TopicNames(), MAPPING)
    source = Ros2ZenohSource(subs, lambda: client_session(endpoint), stop=stop, **kw)  # type: ignore[arg-type]
    running = Running(source, stop)

    def collect() -> None:
        for message in source:
            running.got.append(message)
            stop.wait(pause_s)

    thread = threading.Thread(target=collect, daemon=True)
    thread.start()
    try:
        yield running
    finally:
        stop.set()
        thread.join(timeout=10)


@pytest.fixture
def running(endpoint: str) -> Iterator[Running]:
    yield from run_source(endpoint, max_sample_bytes=4096)


def wait_live(publisher: zenoh.Session, running: Running) -> None:
    """Put /tf_static until the source sees one: its subscription has reached the router."""

    def seen() -> bool:
        publish(publisher, TF_TOPIC, TF_TYPE, tf_static(T0), 0)
        time.sleep(0.05)
        return running.source.received > 0

    wait_until(seen, timeout_s=20.0, message="the source's subscription is live")


def test_rmw_zenoh_samples_become_contract_messages(
    publisher: zenoh.Session, running: Running
) -> None:
    wait_live(publisher, running)
    for i in range(30):
        t = T0 + i * 10_000_000
        publish(publisher, IMU_TOPIC, IMU_TYPE, imu(t, i), i + 1)
        if i % 10 == 0:
            publish(publisher, RADAR_TOPIC, CLOUD_TYPE, cloud(t + 1, i), i + 1)
            publish(publisher, IMAGE_TOPIC, IMAGE_TYPE, image(t + 2, i), i + 1)
            publish(publisher, INFO_TOPIC, INFO_TYPE, camera_info(t + 2), i + 1)
    wait_until(lambda: running.roles().count("imu") == 30, timeout_s=20.0, message="30 IMU")
    wait_until(lambda: running.roles().count("camera_info") == 3, timeout_s=20.0, message="info")
    by_role: dict[str, list[SensorMessage]] = {}
    for m in running.got:
        by_role.setdefault(m.role, []).append(m)
    assert [m.t_ns for m in by_role["imu"]] == [T0 + i * 10_000_000 for i in range(30)]
    assert {m.record.frame_id for m in by_role["imu"]} == {BODY_FRAME}
    assert {m.record.frame_id for m in by_role["radar"]} == {RADAR_FRAME}
    assert {m.record.frame_id for m in by_role["image"]} == {CAMERA_FRAME}
    radar = by_role["radar"][0].record
    assert radar.points.shape == (8, 5)
    assert (radar.points[:, 4] == 0).all()  # the cloud has no rcs: 0, as the importers write it
    last_tf = {t.child: t.T for t in by_role["tf_static"][-1].record}
    assert set(last_tf) == {RADAR_FRAME, CAMERA_FRAME}
    assert np.allclose(last_tf[RADAR_FRAME][:3, 3], [RADAR_X, 0, 0])
    assert np.allclose(last_tf[CAMERA_FRAME][:3, 3], [0, 0, CAMERA_Z])
    assert {t.parent for t in by_role["tf_static"][-1].record} == {BODY_FRAME}
    assert running.source.dropped == {}


def test_wrong_type_hash_oversize_and_malformed_cdr_are_counted_and_dropped(
    publisher: zenoh.Session, running: Running, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.WARNING, "visc.edge.ros2")
    wait_live(publisher, running)
    ts = typestore()
    wrong = ts.hash_rihs01("std_msgs/msg/String")
    publish(publisher, IMU_TOPIC, IMU_TYPE, imu(T0, 0), 1, type_hash=wrong)
    publish(publisher, IMU_TOPIC, "std_msgs/msg/String", None, 2, type_hash=wrong,
            payload=b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00")  # fmt: skip
    publish(publisher, RADAR_TOPIC, CLOUD_TYPE, cloud(T0, 0, n=400), 3)  # 6.5 kB > 4096
    good = bytes(ts.serialize_cdr(imu(T0, 0), IMU_TYPE))
    publish(publisher, IMU_TOPIC, IMU_TYPE, None, 4, payload=good[:40])  # cut short
    publish(publisher, IMU_TOPIC, IMU_TYPE, None, 5, payload=b"\x00\x01")  # header only
    publish(publisher, IMU_TOPIC, IMU_TYPE, imu(T0 + 1, 1), 6, domain_id=3)  # not our domain
    session_key = f"0/{IMU_TOPIC.strip('/')}/sensor_msgs::msg::dds_::Imu_/"
    digest = next(iter(_hashes(IMU_TYPE)))
    publisher.put(session_key + digest, good, attachment=b"\x09broken")  # data fine: recorded
    publish(publisher, IMU_TOPIC, IMU_TYPE, imu(T0 + 2, 2), 7)
    wait_until(lambda: running.roles().count("imu") == 2, timeout_s=20.0, message="2 good IMU")
    assert running.source.dropped == {"wrong_type": 2, "oversize": 1, "malformed_cdr": 2}
    assert running.source.ignored == {"malformed_attachment": 1}
    reasons = {getattr(r, "fields", {}).get("reason") for r in caplog.records} - {None}
    events = {r.getMessage() for r in caplog.records}
    assert "ros2_sample_dropped" in events
    assert "ros2_attachment_ignored" in events
    assert reasons >= {"wrong_type", "oversize", "malformed_cdr", "malformed_attachment"}


def test_a_stamp_from_the_future_is_dropped_and_later_messages_are_still_recorded(
    publisher: zenoh.Session, running: Running
) -> None:
    # In one time order across topics, a message an hour ahead, handed on, would make every
    # later one late: it is dropped as ``future`` instead (a clock fault, not a drive).
    wait_live(publisher, running)
    an_hour_ahead = time.time_ns() + 3600 * NS
    for i in range(20):
        stamp = an_hour_ahead if i == 10 else T0 + i * 10_000_000
        publish(publisher, IMU_TOPIC, IMU_TYPE, imu(stamp, i), i + 1)
    wait_until(lambda: running.roles().count("imu") == 19, timeout_s=20.0, message="19 IMU")
    imu_stamps = [m.t_ns for m in running.got if m.role == "imu"]
    assert imu_stamps == [T0 + i * 10_000_000 for i in range(20) if i != 10]
    assert running.source.dropped == {"future": 1}


def _hashes(ros_type: str) -> frozenset[str]:
    from edge_agent.rmw_zenoh import type_hashes

    return type_hashes(ros_type)


def test_a_full_queue_drops_and_counts_instead_of_blocking_zenoh(
    publisher: zenoh.Session, endpoint: str
) -> None:
    for running in run_source(endpoint, pause_s=0.3, queue_size=2):
        wait_live(publisher, running)
        sent = 0

        def flood() -> bool:
            """50 IMU messages more. Stamped 1 ns apart they wait in the source's reorder
            window, so the source drains its queue without the consumer's pauses: one burst
            fills the 2 places only if it comes faster than the source decodes."""
            nonlocal sent
            for _ in range(50):
                publish(publisher, IMU_TOPIC, IMU_TYPE, imu(T0 + sent, sent), sent)
                sent += 1
            return running.source.dropped.get("queue_full", 0) > 0  # noqa: B023 (runs once)

        wait_until(flood, timeout_s=20.0, message="the queue filled")
        assert running.roles().count("imu") + running.source.dropped["queue_full"] <= sent


def test_reorder_hands_on_in_time_order_across_topics_and_drops_what_is_late() -> None:
    now = [0]
    reorder = Reorder(100, clock_ns=lambda: now[0])

    def m(role: str, t: int) -> SensorMessage:
        return SensorMessage(role, t, None)

    for message in (m("imu", 1000), m("image", 950), m("imu", 1010)):
        assert reorder.push(message)
    assert reorder.pop() == []  # all within the window of the newest (1010)
    assert reorder.push(m("imu", 1100))
    assert [(x.role, x.t_ns) for x in reorder.pop()] == [("image", 950), ("imu", 1000)]
    assert not reorder.push(m("imu", 990))  # older than an IMU already handed on
    assert not reorder.push(m("radar", 999))  # older than a message of another topic
    assert reorder.push(m("radar", 1000))  # the same stamp as one handed on: in order
    assert reorder.push(m("tf_static", 1000))
    now[0] = 100  # held a window of wall time, but samples wait to be pushed: only what is
    got = [(x.role, x.t_ns) for x in reorder.pop(idle=False)]  # a window older than the newest
    assert got == [("radar", 1000), ("tf_static", 1000)]
    got = [(x.role, x.t_ns) for x in reorder.pop()]  # nothing waits: due by wall time
    assert got == [("imu", 1010), ("imu", 1100)]
    assert reorder.push(m("tf_static", 900))  # a late extrinsics update moves to the newest
    assert reorder.push(m("image", 1100))
    assert [(x.role, x.t_ns) for x in reorder.pop(flush=True)] == [
        ("tf_static", 1100),
        ("image", 1100),
    ]


def test_closing_the_recorder_closes_the_sources_session(
    publisher: zenoh.Session, endpoint: str, spool: Spool
) -> None:
    sessions: list[zenoh.Session] = []

    def open_one() -> zenoh.Session:
        sessions.append(client_session(endpoint))
        return sessions[-1]

    source = Ros2ZenohSource(subscriptions(TopicNames(), MAPPING), open_one, reorder_s=0.1)
    recorder = Recorder(spool, source)
    done = threading.Event()

    def vehicle() -> None:
        i = 0
        while not done.wait(0.02):
            publish(publisher, IMU_TOPIC, IMU_TYPE, imu(T0 + i * 10_000_000, i), i)
            i += 1

    thread = threading.Thread(target=vehicle, daemon=True)
    thread.start()
    try:
        assert recorder.step().outcome == "wrote"  # blocks until an IMU sample is handed on
    finally:
        done.set()
        thread.join(timeout=10)
    assert not sessions[0].is_closed()
    assert recorder.close() is not None
    assert sessions[0].is_closed()
