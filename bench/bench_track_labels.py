"""Pseudo-labels of movers with and without the track fit, against the simulator's truth.

``python bench/bench_track_labels.py --data DIR [DIR ...] [--variant NAME=KEY=VAL,KEY=VAL ...]
[--bins 0 20 40 70] [--json]``

Each ``<vehicle>/<log>.mcap`` under each ``DIR`` (with its ``.gt.npz`` and the VIO trajectory
``<log>.traj.vio.tum`` that ``visc odometry LOG --out <log>.traj.tum`` writes) is labelled once
in-process with ``label_log`` and the tracks off (the default ``SupervisionConfig`` otherwise),
then :func:`supervision.tracking.tracked_pairs` (what ``label_log`` runs when
``track.enabled``) is applied to those pairs with each variant's ``TrackConfig``. Printed per
variant: the label EPE of the truly moving points per range bin (what ``bench/
arterial_breakdown.py`` calls "VISC labels, moving"), all moving points, those without an
optical-flow target, the static points, and the share of moving points whose label the tracks
gave. For training and development drives only (never to choose anything on evaluation seeds).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from shared.labels import LabelShard
from shared.logs import read_log
from supervision import SupervisionConfig, label_log
from supervision.config import TrackConfig
from supervision.rigid import radar_poses, radar_velocities
from supervision.sources import rig_of
from supervision.tracking import tracked_pairs
from supervision.trajectory import read_trajectory
from trainer.data import find_logs

sys.path.insert(0, str(Path(__file__).resolve().parent))
from arterial_breakdown import BINS, bin_names, shard_errors


def parse_variant(spec: str) -> tuple[str, TrackConfig]:
    """``NAME=KEY=VAL,KEY=VAL`` (``NAME`` alone: the defaults) as a TrackConfig, enabled."""
    name, _, body = spec.partition("=")
    fields: dict[str, Any] = {"enabled": True}
    for item in filter(None, body.split(",")):
        key, _, value = item.partition("=")
        fields[key] = json.loads(value)
    return name, TrackConfig(**fields)


def drive_rows(mcap: Path, variants: list[tuple[str, TrackConfig]]) -> dict[str, dict[str, Any]]:
    """Per variant (and ``base``) the per-point arrays of one drive."""
    stem = mcap.name.removesuffix(".mcap")
    log = read_log(mcap)
    traj = read_trajectory(mcap.with_name(stem + ".traj.vio.tum"))
    config = SupervisionConfig(track=TrackConfig(enabled=False))
    base = label_log(mcap, traj, config, log=log)
    pairs = [base.pair(i) for i in range(len(base))]
    rig = rig_of(log)
    t1 = np.array([p.t1_ns for p in pairs], np.int64)
    t2 = np.array([p.t2_ns for p in pairs], np.int64)
    T1 = radar_poses(traj.t_ns, traj.T_world_body, t1, rig.T_body_radar)
    T2 = radar_poses(traj.t_ns, traj.T_world_body, t2, rig.T_body_radar)
    v = radar_velocities(traj.t_ns, traj.T_world_body, t1, rig.T_body_radar)
    truth = mcap.with_name(stem + ".gt.npz")
    optical = base.arrays["optical_flow_valid"]
    out: dict[str, dict[str, Any]] = {}
    for name, track in [("base", None), *variants]:
        if track is None:
            shard = base
        else:
            new = tracked_pairs(pairs, T1, T2, v, track, config.cluster_radius_m)
            shard = LabelShard.from_pairs(
                new, labeler_version=base.labeler_version, config_hash="bench",
                log_id=base.log_id, vehicle_id=base.vehicle_id,
            )  # fmt: skip
        err, rng, moving = shard_errors(shard, truth)
        new_flow, old_flow = shard.arrays["dynamic_flow"], base.arrays["dynamic_flow"]
        changed = ~np.all(np.nan_to_num(new_flow) == np.nan_to_num(old_flow), axis=1)
        out[name] = {
            "err": err, "rng": rng, "moving": moving, "optical": optical, "tracked": changed
        }  # fmt: skip
    return out


def summarise(rows: list[dict[str, Any]], bins: tuple[float, ...]) -> dict[str, float | int]:
    """Mean EPE per bin of the moving points, and the pooled figures of the module docstring."""
    err = np.concatenate([r["err"] for r in rows])
    rng = np.concatenate([r["rng"] for r in rows])
    mov = np.concatenate([r["moving"] for r in rows])
    opt = np.concatenate([r["optical"] for r in rows])
    tracked = np.concatenate([r["tracked"] for r in rows])
    which = np.digitize(rng, bins[1:])
    out: dict[str, float | int] = {}
    for b, name in enumerate(bin_names(bins)):
        m = mov & (which == b)
        out[f"moving {name}"] = float(err[m].mean()) if m.any() else float("nan")
    out["moving"] = float(err[mov].mean())
    out["moving, no optical target"] = float(err[mov & ~opt].mean())
    out["static"] = float(err[~mov].mean())
    out["tracked share of moving"] = float(tracked[mov].mean())
    out["tracked static points"] = int((tracked & ~mov).sum())
    out["moving points"] = int(mov.sum())
    return out


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--data", type=Path, nargs="+", required=True)
    parser.add_argument("--variant", nargs="*", default=["tracks"], metavar="NAME=K=V,...")
    parser.add_argument("--bins", type=float, nargs="+", default=list(BINS))
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    bins = tuple(args.bins)
    variants = [parse_variant(s) for s in args.variant]
    per: dict[str, list[dict[str, Any]]] = {}
    for data in args.data:
        for files in find_logs(data):
            for name, row in drive_rows(files.mcap, variants).items():
                per.setdefault(name, []).append(row)
    table = {name: summarise(rows, bins) for name, rows in per.items()}
    if args.json:
        print(json.dumps(table, indent=1))
        return 0
    keys = list(next(iter(table.values())))
    print("| variant | " + " | ".join(keys) + " |")
    print("| --- | " + " | ".join("---:" for _ in keys) + " |")
    for name, figures in table.items():
        cells = (f"{v:.4f}" if isinstance(v, float) else str(v) for v in figures.values())
        print(f"| {name} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
