"""``visc eval labels LOG.mcap --gt GT``: a log's pseudo-labels scored against simulator truth.

Scores the shard given with ``--labels`` (default: ``<log>.labels.npz`` beside the log, made
first when missing, with ``--trajectory`` or the odometry pipeline's). Keys: static_epe_m,
dynamic_epe_m, dynamic_rigid_only_epe_m, dynamic_flow_epe_m, mask_precision, mask_recall,
labelled_share, rte_m, rae_deg (see ``supervision.truth``). ``--figure OUT.png`` also
draws one frame pair (``--pair K``, default the one with most dynamic points) in bird's-eye view:
frame 1, frame 2, frame 1 warped by the pseudo-labels and by the truth, dynamic points ringed.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    """Add ``labels`` under ``visc eval`` (a ``visc.eval`` entry point)."""
    parser = subparsers.add_parser(
        "labels", help="pseudo-label quality against simulator truth", description=__doc__
    )
    parser.add_argument("log", type=Path, help="drive log (.mcap)")
    parser.add_argument("--gt", type=Path, required=True, help="the log's .gt.npz")
    parser.add_argument("--labels", type=Path, help="shard to score (default beside the log)")
    parser.add_argument("--trajectory", type=Path, help="TUM trajectory, when labelling here")
    parser.add_argument("--figure", type=Path, help="also draw a frame pair to this PNG")
    parser.add_argument("--pair", type=int, help="the pair to draw (default: most dynamic)")
    parser.add_argument("--json", action="store_true", help="one JSON object")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Score (labelling first when there is no shard yet) and print."""
    from labeler.commands.label import supervision_config
    from labeler.settings import LabelerSettings
    from shared.cli import settings_from_args
    from shared.labels import read_shard, shard_path
    from supervision import evaluate_shard, label_log
    from supervision.trajectory import read_trajectory

    path = args.labels or shard_path(args.log)
    if path.is_file():
        shard = read_shard(path)
    else:
        trajectory = read_trajectory(args.trajectory) if args.trajectory else None
        config = supervision_config(settings_from_args(args, LabelerSettings), args)
        shard = label_log(args.log, trajectory, config)
    scores = evaluate_shard(shard, args.gt)
    if args.figure is not None:
        from supervision.figure import draw_pair_figure

        scores["figure"] = str(draw_pair_figure(shard, args.gt, args.figure, args.pair))
    if args.json:
        print(json.dumps(scores, indent=2))
    else:
        for key, value in scores.items():
            print(f"{key:28s} {value}")
    return 0
