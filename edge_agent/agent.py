"""``visc edge run``: every edge daemon in one process, each on its own thread.

:meth:`EdgeAgent.daemons` is the one table of the edge's daemons and how each loops. All of them
share the spool; the deleter's ``full`` Event is the recorder's pause switch, and the stop Event
ends every loop (the uploader stops between chunks, the recorder closes its open segment).

A vehicle records whether or not it can reach its router: the recorder and the deleter start at
once, offline. The uploader and the telemetry (liveliness token included) need the Zenoh session,
so they start when it opens: given an open session they start at once; given ``connect``
instead, a connector thread calls it, backing off between failures (the retry policy), until it
opens or the agent stops, and the agent closes that session when it stops.

With ``edge.model_name`` set, two more online daemons run: ``model`` (the model client: check
for a new signed version every ``model_poll_s``, verify, install, hot-swap; see
:mod:`edge_agent.model_client`) and ``inference`` (radar-only inference on the latest radar pair
of the source, tapped on its way to the recorder; see :mod:`edge_agent.inference`). With
``edge.federated`` set too, a ``federated`` daemon answers the model's federated rounds every
``fed_poll_s`` (:mod:`edge_agent.federated`): on its own thread at a lowered priority
(``fed_nice``), training a copy of the running model, so recording, upload and inference go on.

With ``edge.uploads`` false (the no-upload fleet mode, docs/privacy.md) the uploader never
starts, so no log leaves the vehicle; telemetry, liveliness, model fetches and federated updates
go on, and the deleter evicts the oldest logs when the spool is full (none will ever be uploaded).

With ``edge.labelling.enabled`` an offline ``labelling`` daemon labels the spool's closed logs
with the labeler's own functions while no segment is recorded (:mod:`edge_agent.labelling`):
niced by ``edge.labelling.nice`` on its own thread, shards in ``SPOOL/labels``.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import zenoh

from edge_agent.bandwidth import TokenBucket
from edge_agent.deleter import Deleter
from edge_agent.errors import EdgeConfigError
from edge_agent.ingest_client import IngestClient
from edge_agent.installed import MODELS_DIR
from edge_agent.loop import run_loop
from edge_agent.recorder import Recorder, recover
from edge_agent.settings import EdgeSettings
from edge_agent.sources import SensorMessage
from edge_agent.spool import Spool
from edge_agent.telemetry import Telemetry
from edge_agent.uploader import Uploader, UploadStats
from shared.errors import UnavailableError
from shared.observability import event
from shared.protocol import Signer
from shared.retry import Backoff, RetryPolicy
from shared.signals import wait_in_main_thread
from shared.transport.keys import model_manifest_key
from shared.transport.messages import JSON_ENCODING

if TYPE_CHECKING:  # torch loads only when a model runs
    from edge_agent.federated import FederatedClient, FedResult
    from edge_agent.inference import Inference, RadarTap
    from edge_agent.labelling import LabellingResult, SpoolLabeller
    from edge_agent.model_client import ModelClient
    from edge_agent.model_runtime import ModelSlot

logger = logging.getLogger("visc.edge")


@dataclass(frozen=True)
class Daemon:
    """One row of the daemon table: a step and how its loop treats the outcomes."""

    name: str
    step: Callable[[], Any]
    idle_s: float
    idle: tuple[str, ...] = ("idle",)
    finished: tuple[str, ...] = ()
    on_exit: Callable[[], Any] | None = field(default=None, repr=False)


class EdgeAgent:
    """The vehicle daemon: recorder (with a source), deleter, uploader, telemetry, and with
    ``edge.model_name`` set the model client and radar inference."""

    def __init__(
        self,
        settings: EdgeSettings,
        spool_dir: Path,
        session: zenoh.Session | None,
        signer: Signer,
        source: Iterable[SensorMessage] | None = None,
        *,
        connect: Callable[[], zenoh.Session] | None = None,
        retry: RetryPolicy | None = None,
        stop: threading.Event | None = None,
    ) -> None:
        """``session`` open now, or None and ``connect`` to open one (it may raise
        :class:`~shared.errors.UnavailableError`, and is called again after a backoff)."""
        if session is None and connect is None:
            raise ValueError("EdgeAgent needs a session or a connect function")
        self.settings = settings
        self.signer = signer
        self.connect = connect
        self.stop = stop or threading.Event()
        self.retry = retry or RetryPolicy(initial_s=0.2, max_delay_s=10.0)
        self.spool = Spool(spool_dir, settings.vehicle, settings.chunk_size)
        # No-upload mode: no log ever reaches the server, so a full spool evicts the oldest.
        evict = settings.allow_evict_unuploaded or not settings.uploads
        self.deleter = Deleter(self.spool, settings.quota_bytes, evict)
        self.labeller: SpoolLabeller | None = None
        if settings.labelling.enabled:
            from edge_agent.labelling import SpoolLabeller

            self.labeller = SpoolLabeller(self.spool, settings.labelling, stop=self.stop)
        self.session: zenoh.Session | None = None
        self.uploader: Uploader | None = None
        self.telemetry: Telemetry | None = None
        self.online = threading.Event()
        self._owned: zenoh.Session | None = None  # opened by ``connect``: closed by the agent
        self._told_refused: set[str | None] = set()
        self._told_inference: set[str] = set()
        self._announcements: Any = None  # the subscriber to new-manifest announcements
        self._trusted: Any = None  # TrustedKeys, with a model
        self._threads: list[threading.Thread] = []
        self._threads_lock = threading.Lock()
        self.model_slot: ModelSlot | None = None
        self.radar: RadarTap | None = None
        self.model_client: ModelClient | None = None
        self.inference: Inference | None = None
        self.federated: FederatedClient | None = None
        self._fed_told: set[tuple[str, str | None, str]] = set()
        self._fed_niced = False
        if settings.federated and settings.model_name is None:
            raise EdgeConfigError("edge.federated needs edge.model_name: rounds train that model")
        if settings.model_name is not None:
            source = self._model_parts(source)
        self.recorder = (
            Recorder(
                self.spool,
                source,
                segment_s=settings.segment_s,
                flush_s=settings.flush_s,
                topics=settings.topics,
                paused=self.deleter.full,
            )
            if source is not None
            else None
        )
        if session is not None:
            self._attach(session)

    def _model_parts(
        self, source: Iterable[SensorMessage] | None
    ) -> Iterable[SensorMessage] | None:
        """The model slot, and the radar tap around ``source`` (which it returns)."""
        from edge_agent.inference import RadarTap
        from edge_agent.model_runtime import ModelSlot

        if not self.settings.model_keys:
            raise EdgeConfigError(
                f"edge.model_name is {self.settings.model_name} but edge.model_keys is empty: "
                "no model could be verified"
            )
        from shared.releases import TrustedKeys

        self._trusted = TrustedKeys.parse(self.settings.model_keys)  # bad keys fail at start
        self.model_slot = ModelSlot()
        self.radar = RadarTap(source if source is not None else ())
        return self.radar if source is not None else None

    def _attach_models(self, session: zenoh.Session) -> None:
        from edge_agent.inference import Inference
        from edge_agent.model_client import ModelClient

        settings = self.settings
        if settings.model_name is None or self.model_slot is None or self.radar is None:
            return
        self.model_client = ModelClient(
            session,
            settings.model_name,
            self._trusted,
            self.spool.root / MODELS_DIR,
            self.model_slot,
            timeout_s=settings.request_timeout_s,
            poll_s=settings.model_poll_s,
            min_sequence=settings.model_min_release,
        )
        client = self.model_client
        self._announcements = session.declare_subscriber(
            model_manifest_key(settings.model_name), lambda _sample: client.notify()
        )

        def put(key: str, data: bytes) -> None:
            session.put(key, data, encoding=JSON_ENCODING)

        self.inference = Inference(
            self.model_slot, self.radar, settings.vehicle, put, spool=self.spool
        )
        if settings.federated:
            from edge_agent.federated import FederatedClient

            slot = self.model_slot
            self.federated = FederatedClient(
                session, self.signer, settings.model_name, self._trusted, self.spool,
                lambda: slot.current, topics=settings.topics, retry=self.retry,
                round_timeout_s=settings.fed_round_timeout_s,
                request_timeout_s=settings.request_timeout_s, max_pairs=settings.fed_max_pairs,
                threads=settings.fed_threads, stop=self.stop,
            )  # fmt: skip

    def federated_step(self) -> FedResult:
        """One federated-round step (the first lowers this thread's priority); events for what
        it sent, refused or skipped (each skip reason once per round)."""
        from edge_agent.priority import lower_thread_priority

        assert self.federated is not None  # only in the daemon table when it exists
        if not self._fed_niced:
            self._fed_niced = True
            lower_thread_priority(self.settings.fed_nice)
        result = self.federated.step()
        told = (result.outcome, result.round, result.detail)  # each reason, not only the first
        if result.outcome in ("sent", "refused", "skipped") and told not in self._fed_told:
            self._fed_told.add(told)
            level = logging.WARNING if result.outcome == "refused" else logging.INFO
            event(logger, f"fed_{result.outcome}", level, round=result.round or "",
                  detail=result.describe())  # fmt: skip
        return result

    def labelling_step(self) -> LabellingResult:
        """One labelling step on this thread, niced once; an event for each log it finished."""
        assert self.labeller is not None  # only in the daemon table when it exists
        self.labeller.lower_priority()
        result = self.labeller.step()
        if result.log is not None:
            level = logging.INFO if result.outcome == "labelled" else logging.WARNING
            event(logger, f"edge_label_{result.outcome}", level, log=result.log,
                  pairs=result.n_pairs, seconds=round(result.seconds, 2),
                  detail=result.detail)  # fmt: skip
        return result

    def model_step(self) -> Any:
        """One model-client step, with an event when the model changes or is refused."""
        assert self.model_client is not None  # only in the daemon table when it exists
        result = self.model_client.step()
        for name, level, fields in self.model_client.take_events():  # a fallback at start, ...
            event(logger, name, level, **fields)
        if result.outcome == "updated":
            event(logger, "model_updated", model=self.model_client.name, version=result.version)
        elif result.outcome == "refused" and result.version not in self._told_refused:
            self._told_refused.add(result.version)
            event(logger, "model_refused", logging.WARNING, model=self.model_client.name,
                  version=result.version or "", error=result.error)  # fmt: skip
        return result

    def inference_step(self) -> Any:
        """One inference step; the first summary of each model version is an event."""
        assert self.inference is not None  # only in the daemon table when it exists
        result = self.inference.step()
        if result.outcome == "ran" and result.summary["version"] not in self._told_inference:
            self._told_inference.add(result.summary["version"])
            event(logger, "inference", **{k: v for k, v in result.summary.items() if k != "v"})
        return result

    def _attach(self, session: zenoh.Session) -> None:
        """Build the daemons that need the session (uploader, telemetry) on it."""
        settings = self.settings
        cap = settings.bandwidth_bytes_s
        bucket = TokenBucket(cap, burst=max(cap, settings.chunk_size)) if cap else None
        client = IngestClient(session, self.signer, settings.request_timeout_s)
        self.session = session
        self.uploader = Uploader(
            self.spool,
            client,
            in_flight=settings.in_flight,
            bucket=bucket,
            stop=self.stop,
            order=settings.upload_order,
        )
        self.telemetry = Telemetry(session, settings.vehicle, self.report)
        self._attach_models(session)

    def offline_daemons(self) -> list[Daemon]:
        """The daemons that run with or without a session: recorder, deleter."""
        table = [Daemon("deleter", self.deleter.step, 1.0, idle=("ok", "full"))]
        if self.labeller is not None:
            idle = ("idle", "recording", "busy", "stopped")
            table.append(
                Daemon("labelling", self.labelling_step, self.settings.labelling.poll_s, idle)
            )
        if self.recorder is not None:
            recorder = self.recorder
            table.insert(
                0, Daemon("recorder", recorder.step, 0.0, finished=("end",), on_exit=recorder.close)
            )
        return table

    def online_daemons(self) -> list[Daemon]:
        """The daemons that need the session: uploader, telemetry (none before it opens)."""
        if self.uploader is None or self.telemetry is None:
            return []
        table = [
            Daemon("telemetry", self.telemetry.step, self.settings.telemetry_s, idle=("sent",))
        ]
        if self.settings.uploads:  # the no-upload fleet mode never starts the uploader
            table.insert(0, Daemon("uploader", self.uploader.step, 1.0, idle=("idle", "stopped")))
        if self.model_client is not None and self.inference is not None:
            # Steps are cheap while waiting, so an announcement is acted on within a second.
            wake = min(1.0, self.settings.model_poll_s)
            table += [
                Daemon("model", self.model_step, wake, idle=("updated", "current", "refused",
                                                            "none", "waiting")),
                Daemon("inference", self.inference_step, self.settings.inference_s,
                       idle=("idle", "ran")),
            ]  # fmt: skip
        if self.federated is not None:
            idle = ("none", "skipped", "sent", "refused", "stopped")
            table.append(Daemon("federated", self.federated_step, self.settings.fed_poll_s, idle))
        return table

    def daemons(self) -> list[Daemon]:
        """Every daemon of the edge that can run now, and how it loops."""
        return [*self.offline_daemons(), *self.online_daemons()]

    def report(self) -> dict[str, Any]:
        """The telemetry document's body: spool usage, queue, upload counters."""
        states = self.spool.entries()
        stats = self.uploader.stats if self.uploader is not None else UploadStats()
        return {
            "spool_bytes": self.spool.usage_bytes(),
            "quota_bytes": self.settings.quota_bytes,
            "spool_full": self.deleter.full.is_set(),
            "uploads": self.settings.uploads,  # false: the no-upload fleet mode
            "logs": len(states),
            "queue": sum(1 for s in states if s.pending),
            "committed": sum(1 for s in states if s.state == "committed"),
            "bytes_uploaded": stats.bytes_sent,
            "chunks_uploaded": stats.chunks_sent,
            "logs_committed": stats.logs_committed,
            "upload_failures": stats.failures,
            # refused for good by ingest (reasons in the spool state), set aside by it, and
            # replies ignored as not sealed for this vehicle's request by a trusted ingest key
            "rejected": sum(1 for s in states if s.state == "rejected"),
            "quarantined": sum(1 for s in states if s.state == "quarantined"),
            "ignored_replies": self.uploader.client.ignored_replies if self.uploader else 0,
            "recording": self.recorder is not None and not self.deleter.full.is_set(),
            "dropped_messages": self.recorder.dropped if self.recorder is not None else 0,
            **self._labelling_report(),
            **self._model_report(),
        }

    def _labelling_report(self) -> dict[str, Any]:
        """The labelling part of telemetry: how many logs are labelled, pending, failed."""
        if self.labeller is None:
            return {}
        from edge_agent.labelling import labelling_counts

        return {"labelling": labelling_counts(self.spool).model_dump(exclude={"failures"})}

    def _model_report(self) -> dict[str, Any]:
        """The model part of telemetry: what runs, what was refused, the last problem."""
        if self.model_slot is None:
            return {}
        current, previous = self.model_slot.current, self.model_slot.previous
        status = self.model_client.status if self.model_client is not None else None
        inference = self.inference
        errors = [e for e in (status.last_error if status else "",
                              inference.last_error if inference else "") if e]  # fmt: skip
        return {
            "model": {
                "name": self.settings.model_name,
                "version": current.version if current is not None else None,
                "previous": previous.version if previous is not None else None,
                "swaps": self.model_slot.swaps,
                "rollbacks": self.model_slot.rollbacks,
                "refused": dict(status.refused) if status else {},
                "release": status.sequence if status else 0,
                "last_error": errors[-1] if errors else "",
                "inferences": inference.runs if inference is not None else 0,
                **(status.report() if status else {}),  # state, fallback, boot_failed, ...
            },
            **self._fed_report(),
        }

    def _fed_report(self) -> dict[str, Any]:
        """The federated part of telemetry: the last step's outcome, round and reason."""
        if self.federated is None:
            return {}
        last = self.federated.last
        if last is None:
            return {"federated": {"outcome": None, "round": None, "detail": ""}}
        return {"federated": {"outcome": last.outcome, "round": last.round,
                              "detail": last.detail}}  # fmt: skip

    def run(self) -> None:
        """Recover the spool, run every daemon until ``stop`` is set, then shut down cleanly.

        Recorder and deleter start at once; uploader and telemetry once the session is open.
        """
        for item in recover(self.spool):
            event(
                logger,
                "recovered",
                log=item.log,
                outcome=item.outcome,
                messages=item.messages,
                reason=item.reason,
            )
        connector: threading.Thread | None = None
        try:
            self._start(self.offline_daemons())
            event(
                logger,
                "edge_started",
                vehicle=self.settings.vehicle,
                spool=self.spool.root,
                daemons=",".join(t.name for t in self._threads),
                online=self.uploader is not None,
                uploads=self.settings.uploads,
            )
            if self.uploader is not None:
                self._go_online()
            else:
                connector = threading.Thread(
                    target=self._connect_loop, name="edge-connect", daemon=True
                )
                connector.start()
            wait_in_main_thread(self.stop)
        finally:
            self.stop.set()
            if connector is not None:
                connector.join()  # at most one open attempt: every wait is on ``stop``
            with self._threads_lock:
                threads = list(self._threads)
            for t in threads:
                t.join()
            if self.inference is not None:
                self.inference.flush()  # the last closed segment's uncertainty into its sidecar
            if self.uploader is not None:
                self.uploader.close()
            if self.telemetry is not None:
                self.telemetry.close()
            if self._announcements is not None:
                self._announcements.undeclare()
            if self._owned is not None:
                self._owned.close()
            event(logger, "edge_stopped", vehicle=self.settings.vehicle)

    def _start(self, daemons: list[Daemon]) -> None:
        with self._threads_lock:
            for daemon in daemons:
                thread = threading.Thread(
                    target=self._run_daemon, args=(daemon,), name=f"edge-{daemon.name}"
                )
                thread.start()
                self._threads.append(thread)

    def _go_online(self) -> None:
        """Declare the liveliness token and start uploader and telemetry."""
        assert self.telemetry is not None  # set by _attach, which comes first
        self.telemetry.start()
        self._start(self.online_daemons())
        self.online.set()
        event(logger, "edge_online", vehicle=self.settings.vehicle)

    def _connect_loop(self) -> None:
        """Open the session (backing off between failures) until it opens or the agent stops."""
        assert self.connect is not None  # no session was given, so connect was
        backoff = Backoff(self.retry)
        while not self.stop.is_set():
            try:
                session = self.connect()
            except UnavailableError as err:
                delay = backoff.next_delay()
                event(logger, "edge_connect_failed", error=str(err), retry_in_s=round(delay, 2))
                self.stop.wait(delay)
                continue
            except Exception as err:  # a bug must not end the vehicle's recording
                logger.exception("edge_connect_crashed")
                delay = backoff.next_delay()
                event(logger, "edge_connect_failed", error=repr(err), retry_in_s=round(delay, 2))
                self.stop.wait(delay)
                continue
            self._owned = session
            if self.stop.is_set():
                return  # run() closes it
            self._attach(session)
            self._go_online()
            return

    def _run_daemon(self, daemon: Daemon) -> None:
        try:
            run_loop(
                daemon.name,
                daemon.step,
                self.stop,
                Backoff(self.retry),
                idle_s=daemon.idle_s,
                idle=daemon.idle,
                finished=daemon.finished,
            )
        finally:
            if daemon.on_exit is not None:
                daemon.on_exit()
