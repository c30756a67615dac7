"""``import_log``: a ROS 1 bag, rosbag2 folder or EuRoC/ASL folder into a drive log."""

from __future__ import annotations

from pathlib import Path

from shared.files import atomic_path
from shared.logs.importers.calibration import SourceCalibration, read_calibration
from shared.logs.importers.errors import ImportNotFoundError, ImportSourceError
from shared.logs.importers.euroc import import_euroc, mav_root
from shared.logs.importers.options import ImportOptions, Progress
from shared.logs.importers.output import TimeWindow
from shared.logs.importers.report import ImportReport
from shared.logs.importers.ros import import_ros


def detect_format(path: Path) -> str:
    """rosbag1 (a ``.bag`` file), rosbag2 (a folder with ``metadata.yaml``, ``.db3`` or
    ``.mcap`` files) or euroc (a folder with ``mav0/``); ImportSourceError otherwise."""
    if not path.exists():
        raise ImportNotFoundError(f"{path}: no such file or folder")
    if path.is_file():
        if path.suffix == ".bag":
            return "rosbag1"
        raise ImportSourceError(
            f"{path}: a file that is not a .bag; a rosbag2 source is its folder (give --format "
            "to read it anyway)"
        )
    if mav_root(path) is not None:
        return "euroc"
    if (path / "metadata.yaml").is_file() or any(path.glob("*.db3")) or any(path.glob("*.mcap")):
        return "rosbag2"
    entries = sorted(p.name for p in path.iterdir())[:10]
    raise ImportSourceError(
        f"{path}: neither a rosbag2 folder (metadata.yaml) nor a EuRoC folder (mav0/); it holds "
        f"{', '.join(entries) or 'nothing'}"
    )


def import_log(
    source: Path | str,
    out: Path | str,
    options: ImportOptions | None = None,
    progress: Progress | None = None,
) -> ImportReport:
    """Convert ``source`` into the drive log ``out`` (written atomically: a failed import
    leaves no file). ImportSourceError names what the source lacks or holds twice."""
    source, out = Path(source), Path(out)
    options = options or ImportOptions()
    fmt = detect_format(source) if options.format == "auto" else options.format
    if not source.exists():
        raise ImportNotFoundError(f"{source}: no such file or folder")
    calibration = SourceCalibration()
    if options.calibration is not None:
        calibration = read_calibration(options.calibration, options.limits.text_bytes)
    window = TimeWindow(options.start_s, options.duration_s)
    metadata = {"imported_from": source.name, "import_format": fmt}
    truth = None
    with atomic_path(out) as tmp:
        if fmt == "euroc":
            log, sources, notes, truth = import_euroc(
                source, tmp, options, calibration, window, metadata, progress
            )
        else:
            log, ros = import_ros(source, tmp, options, calibration, window, metadata, progress)
            sources, notes = ros.topics.by_role(), ros.notes
            if ros.topics.radar is None:
                notes.append("no PointCloud2 topic: the log has no radar")
            if ros.topics.image is None:
                notes.append("no Image/CompressedImage topic: the log has no camera")
    if truth is not None:
        keep = (truth.t_ns >= log.start_ns) & (truth.t_ns <= log.end_ns)
        truth = type(truth)(truth.t_ns[keep], truth.T_world_body[keep])
    return ImportReport(
        str(source),
        fmt,
        str(out),
        sources,
        log.writer.counts,
        dict(sorted(log.dropped.items())),
        notes,
        truth,
        log.start_ns,
        log.end_ns,
    )
