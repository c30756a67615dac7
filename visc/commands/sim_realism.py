"""``visc sim realism``: how far simulated radar frames are from real ones, quantity by quantity.

``visc sim realism --real DIR --sim DIR [--sim DIR ...] [--json] [--figure OUT.png]`` prints,
per quantity (range, azimuth, elevation, z, v_r, RCS, points per frame, spacing, displacement),
the 1-D Wasserstein distance and the KS statistic of each ``--sim`` set against ``--real``, with
percentiles; with two or more sets, how many times closer the last is than the first.

A folder's kind is found from its files: ``*.json`` frame pairs (raflow-demo, read by the
trainer's pair reader), ``*.bin`` TJ4DRadSet frames, or ``*.mcap`` logs anywhere below it (as
``visc sim --out`` writes them, in ``<vehicle>/`` folders).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sim.realism import (
    FrameLimits,
    FrameSet,
    RealismNotFoundError,
    checked_files,
    compare,
    from_pairs,
    read_mcap_frames,
    read_tj4d_frames,
    realism_figure,
    samples,
    table,
)

MiB = 1 << 20
# one raflow-demo pair is about 80 kB; the trainer's reader keeps every pair it parses
PAIR_LIMITS = FrameLimits(max_file_bytes=64 * MiB, max_total_bytes=1024 * MiB)


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    """Add ``visc sim realism`` under ``visc sim``'s subcommands."""
    p = subparsers.add_parser(
        "realism", help="distances between simulated and real radar frames, per quantity"
    )
    p.add_argument("--real", type=Path, required=True, help="real frames: pairs, .bin or .mcap")
    p.add_argument(
        "--sim",
        type=Path,
        action="append",
        required=True,
        help="simulated frames (repeat to compare several; the first is the baseline)",
    )
    p.add_argument("--json", action="store_true", help="machine-readable report")
    p.add_argument("--figure", type=Path, metavar="OUT.png", help="write the histograms here")
    p.set_defaults(func=run)


def read_frames(folder: Path) -> FrameSet:
    """The frames of ``folder``, by the kind of file it holds (pairs, TJ4D .bin, MCAP)."""
    if not folder.is_dir():
        raise RealismNotFoundError(f"{folder}: no such folder")
    if any(folder.glob("*.json")):
        from trainer.realradar import read_pairs  # the one reader of the pair format

        checked_files(folder, "*.json", PAIR_LIMITS)  # bounded before any file is parsed
        pairs = read_pairs(folder)
        return from_pairs(str(folder), [(p.pc1, p.pc2) for p in pairs])
    if any(folder.glob("*.bin")):
        return read_tj4d_frames(folder)
    return read_mcap_frames(folder)


def run(args: argparse.Namespace) -> int:
    """Compare each ``--sim`` folder's frames with ``--real``'s and report."""
    real = read_frames(args.real)
    sims = [read_frames(folder) for folder in args.sim]
    report = compare(real, sims)
    if args.figure is not None:
        labels = [f"[{k + 1}] {Path(s.name).name}" for k, s in enumerate(sims)]
        realism_figure(args.figure, samples(real), [samples(s) for s in sims], labels)
    if args.json:
        print(json.dumps(report.as_dict(), indent=2))
    else:
        print(table(report))
        if args.figure is not None:
            print(f"\nwrote {args.figure}")
    return 0
