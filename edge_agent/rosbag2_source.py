"""Live capture from rosbag2 splits: ``visc edge run --rosbag2 DIR``.

``ros2 bag record -s mcap --max-bag-duration 60 -o DIR/NAME ...`` writes a bag folder of splits
``NAME_0.mcap``, ``NAME_1.mcap``, ... and, when the bag closes, ``metadata.yaml``. ``DIR`` is
one bag folder or a folder of bag folders (one per ``ros2 bag record`` run).

A split is **closed** once the next split exists, ``metadata.yaml`` lists it, or a newer bag
was started after it was last written; it is **complete** when it ends with an MCAP footer.
A closed, complete split is adopted. A closed split without a footer is adopted only after it
has been untouched ``settle_s`` (rosbag2 opens the next split before it finishes the previous
one), then salvaged (:func:`shared.logs.salvage`, as the recorder salvages its own cut segments).
A split that is not closed is never read: it may still be being written.

Adoption converts the split into the log contract with the importers of ``visc log import``
(:func:`shared.logs.importers.import_log`: the same topic mapping, stamps, frames and bounds)
and plays the result to the recorder with the bag's own stamps, so the splits become the edge's
own segments. Which splits were adopted is kept in ``<state_dir>/rosbag2-adopted.json``: a split
is marked once its last message went to the recorder (a crash mid-split records it again). The
state also keeps the last ``/tf_static``: rosbag2 records a latched topic in the first split
only, so after a restart the later splits' segments still carry the extrinsics.
"""

from __future__ import annotations

import json
import logging
import re
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from edge_agent.errors import SourceError
from edge_agent.sources import ReplaySource, SensorMessage
from shared.errors import VISCError
from shared.files import write_text_atomic
from shared.logs import LogError, StaticTransform, salvage
from shared.logs.container import McapFile
from shared.logs.importers import ImportOptions, import_log
from shared.observability import event

logger = logging.getLogger("visc.edge.rosbag2")

STATE_FILE = "rosbag2-adopted.json"
STATE_VERSION = 1
#: metadata.yaml is small (topics and file names); a larger one is not rosbag2's.
METADATA_BYTES = 4 << 20
#: Transforms kept for later splits at most (a real tree has tens).
MAX_TRANSFORMS = 256
_SPLIT = re.compile(r"^(?P<stem>.+)_(?P<index>\d{1,9})\.mcap$")


@dataclass(frozen=True)
class Split:
    """One split file of a bag and what the folder says about it."""

    path: Path
    index: int
    closed: bool
    complete: bool
    mtime: float


def bag_folders(root: Path) -> list[Path]:
    """``root`` itself when it holds splits, else its sub-folders that do, oldest first."""
    if any(root.glob("*.mcap")):
        return [root]
    bags = [p for p in root.iterdir() if p.is_dir() and any(p.glob("*.mcap"))]
    return sorted(bags, key=lambda p: (_first_mtime(p), p.name))


def _first_mtime(bag: Path) -> float:
    return min((f.stat().st_mtime for f in bag.glob("*.mcap")), default=0.0)


def listed_files(bag: Path) -> set[str]:
    """File names ``metadata.yaml`` lists (empty when it is absent or unreadable)."""
    import yaml

    path = bag / "metadata.yaml"
    try:
        with path.open("rb") as f:
            text = f.read(METADATA_BYTES + 1)
        if len(text) > METADATA_BYTES:
            return set()
        doc = yaml.safe_load(text)
        info = doc["rosbag2_bagfile_information"]
        return {Path(str(name)).name for name in info["relative_file_paths"]}
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return set()


def has_footer(path: Path) -> bool:
    """Whether ``path`` is an MCAP file that ends with its footer (False for any other bytes)."""
    try:
        with McapFile(path) as f:
            return f.has_footer
    except (LogError, OSError):
        return False


def check_chunks(f: McapFile) -> None:
    """LogError when the chunk index claims more than the log package's decompression limits
    allow (rosbags, which converts the split, trusts the claims): a bomb is refused unread."""
    if f.summary is None:
        return
    limits = f.limits
    sizes = [c.uncompressed_size for c in f.summary.chunk_indexes]
    if any(n > limits.chunk_bytes for n in sizes) or sum(sizes) > limits.log_budget(f.size):
        raise LogError(
            f"{f.path}: chunks claim {sum(sizes)} bytes decompressed (largest "
            f"{max(sizes)}), over the limits ({limits.chunk_bytes} per chunk)"
        )


def scan(root: Path, skip: Callable[[Path], bool] = lambda _path: False) -> list[Split]:
    """Every split under ``root`` but those ``skip`` names, bag by bag (oldest first), in split
    order (a skipped split is not opened: its footer is not read)."""
    out: list[Split] = []
    bags = bag_folders(root)
    starts = [_first_mtime(b) for b in bags]
    for n, bag in enumerate(bags):
        files = []
        for path in bag.glob("*.mcap"):
            match = _SPLIT.match(path.name)
            if match is not None:
                files.append((int(match["index"]), path))
        files.sort()
        listed = listed_files(bag) if (bag / "metadata.yaml").exists() else set()
        newer = max(starts[n + 1 :], default=0.0)
        for i, (index, path) in enumerate(files):
            if skip(path):
                continue
            try:
                mtime = path.stat().st_mtime
            except OSError:
                continue  # deleted while scanned
            closed = i + 1 < len(files) or path.name in listed or newer > mtime
            out.append(Split(path, index, closed, closed and has_footer(path), mtime))
    return out


class Rosbag2Source:
    """The messages of every closed split under ``root``, as they close, until ``stop``.

    Args:
        root: the bag folder, or the folder of bag folders.
        state_dir: where the list of adopted splits is kept (the spool's root).
        options: how splits are converted (topic mapping, calibration, bounds).
        poll_s: how often the folder is looked at while no split is ready.
        settle_s: how long a closed split without a footer must be untouched to be salvaged.
        delete_adopted: delete each split once its messages went to the recorder.
    """

    def __init__(
        self,
        root: Path,
        state_dir: Path,
        options: ImportOptions | None = None,
        *,
        poll_s: float = 1.0,
        settle_s: float = 10.0,
        delete_adopted: bool = False,
        clock: Callable[[], float] = time.time,
        stop: threading.Event | None = None,
    ) -> None:
        self.root = Path(root)
        self.state_path = Path(state_dir) / STATE_FILE
        self.options = options or ImportOptions(format="rosbag2")
        self.poll_s = poll_s
        self.settle_s = settle_s
        self.delete_adopted = delete_adopted
        self.clock = clock
        self.stop = stop or threading.Event()
        self.tf_static: tuple[StaticTransform, ...] = ()
        self.adopted: dict[str, str] = self._load()
        self.messages = 0
        self._tf_sent = False  # the recorder latches /tf_static once it has seen one

    def _key(self, path: Path) -> str:
        return str(path.relative_to(self.root))

    def _load(self) -> dict[str, str]:
        try:
            doc = json.loads(self.state_path.read_text())
        except FileNotFoundError:
            return {}
        except (OSError, ValueError) as err:
            raise SourceError(f"{self.state_path}: unreadable rosbag2 state: {err}") from err
        if not isinstance(doc, dict) or doc.get("v") != STATE_VERSION:
            raise SourceError(f"{self.state_path}: not a version {STATE_VERSION} rosbag2 state")
        adopted = doc.get("adopted")
        if not isinstance(adopted, dict):
            raise SourceError(f"{self.state_path}: no 'adopted' object")
        try:
            self.tf_static = tuple(
                StaticTransform(str(t["parent"]), str(t["child"]), np.array(t["T"], float))
                for t in doc.get("tf_static", [])[:MAX_TRANSFORMS]
            )
        except (LogError, KeyError, TypeError, ValueError) as err:
            raise SourceError(f"{self.state_path}: unreadable tf_static: {err}") from err
        return {str(k): str(v) for k, v in adopted.items()}

    def _mark(self, split: Split, outcome: str) -> None:
        self.adopted[self._key(split.path)] = outcome
        doc = {
            "v": STATE_VERSION,
            "adopted": dict(sorted(self.adopted.items())),
            "tf_static": [
                {"parent": t.parent, "child": t.child, "T": t.T.tolist()} for t in self.tf_static
            ],
        }
        self.state_path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(self.state_path, json.dumps(doc, indent=1))
        if self.delete_adopted and outcome != "refused":  # a refused split stays to look at
            split.path.unlink(missing_ok=True)

    def ready(self) -> list[Split]:
        """The splits to adopt now, in order: closed, not adopted, complete or settled."""
        if not self.root.is_dir():
            return []
        now = self.clock()
        splits = scan(self.root, lambda path: self._key(path) in self.adopted)
        return [s for s in splits if s.closed and (s.complete or now - s.mtime >= self.settle_s)]

    def __iter__(self) -> Iterator[SensorMessage]:
        while not self.stop.is_set():
            splits = self.ready()
            if not splits:
                self.stop.wait(self.poll_s)
                continue
            for split in splits:
                if self.stop.is_set():
                    return
                yield from self.adopt(split)

    def adopt(self, split: Split) -> Iterator[SensorMessage]:
        """Validate and convert one split, then yield its messages; mark it adopted after."""
        with tempfile.TemporaryDirectory(prefix="visc-rosbag2-") as tmp:
            source, how = split.path, "complete"
            if not split.complete:
                source, how = Path(tmp) / split.path.name, "salvaged"
                try:
                    report = salvage(split.path, source)
                except (LogError, OSError) as err:
                    self._refuse(split, f"cannot salvage: {err}")
                    return
                if report.messages == 0:
                    self._refuse(split, f"no complete message ({report.reason})")
                    return
                event(logger, "rosbag2_split_salvaged", logging.WARNING, split=split.path,
                      messages=report.messages, reason=report.reason)  # fmt: skip
            out = Path(tmp) / "contract.mcap"
            try:
                imported = import_log(source, out, self._options_for(source))
            except (VISCError, LogError, OSError) as err:
                self._refuse(split, str(err))
                return
            event(logger, "rosbag2_split_adopted", split=split.path, how=how,
                  messages=sum(imported.counts.values()), dropped=_total(imported.dropped),
                  notes="; ".join(imported.notes))  # fmt: skip
            replay = ReplaySource([out], retime=False, realtime=False, stop=self.stop)
            for message in replay:
                if message.role == "tf_static":
                    self.tf_static, self._tf_sent = tuple(message.record), True
                elif not self._tf_sent and self.tf_static:
                    # rosbag2 records a latched topic in its first split only: after a restart
                    # the extrinsics come from the state, once (the recorder latches them).
                    self._tf_sent = True
                    yield SensorMessage("tf_static", message.t_ns, self.tf_static)
                self.messages += 1
                yield message
            if not self.stop.is_set():
                self._mark(split, how)

    def _options_for(self, path: Path) -> ImportOptions:
        """The options with only the mapped topics this split holds: rosbag2 records a latched
        topic (``/tf_static``, often ``camera_info``) in the first split alone."""
        with McapFile(path) as f:
            present = {c.topic for c in f.channels.values()}
            check_chunks(f)
        topics = {role: t for role, t in self.options.topics.items() if t in present}
        return replace(self.options, topics=topics)

    def _refuse(self, split: Split, reason: str) -> None:
        event(logger, "rosbag2_split_refused", logging.ERROR, split=split.path, reason=reason)
        self._mark(split, "refused")


def _total(counts: dict[str, Any]) -> int:
    return sum(int(v) for v in counts.values())
