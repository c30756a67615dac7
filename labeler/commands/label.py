"""``visc label LOG.mcap``: the pseudo-label shard of one log; ``visc label --worker``: the queue.

One log: the trajectory comes from ``--trajectory TRAJ.tum`` (e.g. written by ``visc odometry``)
or, without it, from the odometry pipeline run here (VIO, fused with ``--odometer``). The shard
goes to ``--out`` or beside the log as ``<log>.labels.npz``. A log without radar frames exits
with code 3.

Worker: claims labelling jobs from the catalog, labels each log from the store and writes its
shard to ``labels/{labeler_version}/{vehicle}/{log}.npz``; a segment that abuts the same
vehicle's previous one starts from that segment's end state, stored beside its shard
(``labeler.worker.drives``). SIGTERM or SIGINT stop it after the job in hand. An empty queue
is claimed again after ``labeler.worker.idle_initial_s`` (1 s), doubling to ``idle_max_s``
(15 s). With ``--metrics-port`` (``labeler.worker.metrics_port``; none by default) it serves
``/metrics``, ``/healthz`` and ``/readyz`` (catalog and store).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import socket
import threading
import time
import uuid
from pathlib import Path
from typing import TYPE_CHECKING, Any

from shared.cli import fail, settings_from_args
from shared.health import port_number
from shared.observability import configure_logging, event
from shared.signals import stop_signals

#: supervision.config.SupervisionConfig.flow_preset's values (a literal so that `visc` starts
#: without OpenCV; a test keeps them equal).
FLOW_PRESETS = ("ultrafast", "fast", "medium")

if TYPE_CHECKING:
    from labeler.settings import LabelerSettings, WorkerSection
    from supervision import SupervisionConfig

LOG = logging.getLogger("visc.labeler.label")
#: A worker's stop waits for the job in hand; its stacks come only near the 300 s deploy/ gives it.
WORKER_STACKS_AFTER_S = 270.0


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    """Add ``visc label``."""
    parser = subparsers.add_parser(
        "label",
        help="make the pseudo-label shard of a log, or run a labelling worker",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("log", type=Path, nargs="?", help="drive log (.mcap)")
    parser.add_argument("--out", type=Path, help="shard path (default: <log>.labels.npz)")
    parser.add_argument("--trajectory", type=Path, help="TUM trajectory of the log's body")
    parser.add_argument("--odometer", type=Path, help="learned odometer checkpoint (fusion)")
    parser.add_argument(
        "--oracle-segmenter",
        type=Path,
        metavar="GT",
        help="ablation only: add the simulator's true image masks (.gt.npz) to the dynamic mask",
    )
    parser.add_argument(
        "--flow-preset", choices=FLOW_PRESETS,
        help="DIS optical-flow preset (default: labeler.supervision.flow_preset, ultrafast)",
    )  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print a JSON summary")
    parser.add_argument("--worker", action="store_true", help="label jobs from the catalog")
    parser.add_argument("--until-empty", action="store_true", help="worker: stop when idle")
    parser.add_argument("--worker-id", help="worker: unique id (default host-pid-random)")
    parser.add_argument(
        "--metrics-port",
        type=port_number,
        help="worker: port of /metrics, /healthz and /readyz (labeler.worker.metrics_port; "
        "0 = any free port)",
    )
    parser.add_argument("--metrics-host", help="worker: address it listens on (127.0.0.1)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Label one log, or run the worker."""
    if args.worker:
        return run_worker_command(args)
    if args.log is None:
        raise fail("visc label: give a LOG.mcap, or --worker")
    from labeler.settings import LabelerSettings
    from odometry.timing import compensate_time_offsets
    from shared.labels import shard_path, write_shard
    from shared.logs import read_log
    from supervision import OracleSegmenter, label_log, shard_quality
    from supervision.trajectory import odometry_run, read_trajectory

    started = time.perf_counter()
    settings = settings_from_args(args, LabelerSettings)
    config = supervision_config(settings, args)
    log = read_log(args.log)
    offsets = None
    if args.trajectory is not None:
        trajectory = read_trajectory(args.trajectory)
    elif len(log.radar) < 2:
        trajectory = None  # label_log refuses the log before any odometry is run
    else:
        log, offsets = compensate_time_offsets(log, settings.labeler.odometry)
        trajectory = odometry_run(
            log, _odometer(args.odometer), settings=settings.labeler.odometry
        )[0]
    segmenter = OracleSegmenter(args.oracle_segmenter) if args.oracle_segmenter else None
    shard = label_log(args.log, trajectory, config, segmenter=segmenter, log=log)
    out = write_shard(args.out or shard_path(args.log), shard)
    summary = {"log": str(args.log), "out": str(out), **shard_quality(shard)}
    summary["trajectory"] = trajectory.source if trajectory is not None else None
    summary["time_offsets"] = offsets.to_json() if offsets is not None else None
    summary["seconds"] = round(time.perf_counter() - started, 3)
    if args.json:
        print(json.dumps(summary, indent=2, sort_keys=True))
    else:
        print(f"{args.log}: {summary['pairs']} pairs, {summary['points']} points -> {out}")
    return 0


def supervision_config(settings: LabelerSettings, args: argparse.Namespace) -> SupervisionConfig:
    """``labeler.supervision`` of the settings (file, ``VISC_*`` env), ``--flow-preset`` on top."""
    config = settings.labeler.supervision
    preset = getattr(args, "flow_preset", None)
    return config if preset is None else config.model_copy(update={"flow_preset": preset})


def worker_section(settings: LabelerSettings, args: argparse.Namespace) -> WorkerSection:
    """``labeler.worker`` of the settings, ``--metrics-port``/``--metrics-host`` on top."""
    section = settings.labeler.worker
    update: dict[str, Any] = {}
    if getattr(args, "metrics_port", None) is not None:
        update["metrics_port"] = args.metrics_port
    if getattr(args, "metrics_host", None) is not None:
        update["metrics_host"] = args.metrics_host
    return section.model_copy(update=update) if update else section


def _odometer(path: Path | None) -> Any:
    if path is None:
        return None
    from odometry.odometer import load_odometer

    return load_odometer(path)


def run_worker_command(args: argparse.Namespace) -> int:
    """``visc label --worker``: step until stopped (or the queue is empty)."""
    from labeler.settings import LabelerSettings
    from labeler.worker import LabelerMetrics, LabelWorker, default_labeler, run_worker
    from labeler.worker.drives import DriveStates
    from shared.catalog import open_catalog
    from shared.health import HealthServer, catalog_check, store_check
    from shared.store import open_store
    from supervision.config import LABELER_VERSION

    settings = settings_from_args(args, LabelerSettings)
    configure_logging(settings.log_level, settings.log_format)
    section = worker_section(settings, args)
    worker_id = args.worker_id or f"{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
    stop = threading.Event()
    config = supervision_config(settings, args)
    with (
        stop_signals(stop, ignore_repeats=False, stacks_after_s=WORKER_STACKS_AFTER_S),
        open_catalog(settings.catalog) as catalog,
        open_store(settings.store) as store,
        contextlib.ExitStack() as stack,
    ):
        metrics = LabelerMetrics()
        metrics.watch(catalog, section.queue_refresh_s)
        if section.metrics_port is not None:
            checks = {"catalog": catalog_check(catalog), "store": store_check(store)}
            endpoint = stack.enter_context(HealthServer(metrics.registry, checks))
            port = endpoint.serve(section.metrics_port, section.metrics_host)
            event(LOG, "metrics_serving", port=port, host=section.metrics_host)
        worker = LabelWorker(
            catalog,
            store,
            worker_id,
            labeler=default_labeler(
                config,
                _odometer(args.odometer),
                DriveStates(catalog, store, LABELER_VERSION),
                settings.labeler.odometry,
            ),
            lease_s=settings.catalog.lease_s,
            metrics=metrics,
        )
        event(LOG, "label_worker_start", worker_id=worker_id,
              idle_initial_s=section.idle_initial_s, idle_max_s=section.idle_max_s)  # fmt: skip
        counts = run_worker(
            worker,
            stop,
            until_empty=args.until_empty,
            idle_s=section.idle_initial_s,
            max_idle_s=section.idle_max_s,
        )
    event(LOG, "label_worker_stop", worker_id=worker_id, **counts)
    if args.json:
        print(json.dumps({"worker_id": worker_id, **counts}, sort_keys=True))
    return 0
