"""Where the truly moving points' flow errors come from: segmentation, line of sight, label origin.

``python bench/moving_errors.py --data DIR [--compare NAME=RUN ...] [--near 20] [--json]``

For every ``<vehicle>/<log>.mcap`` of ``DIR`` with its ``.gt.npz`` and VISC label shard, the
truly moving points only (simulator truth), for the shard's labels and for each model (its best
checkpoint under its manifest's inference setting, as ``visc eval flow`` scores it):

- ``static %``: the share the source calls static (a model's ``is_static``; a label without a
  dynamic flow, which then trains on its static flow), and the EPE of those and of the others;
- the error split along each frame-1 point's line of sight from the radar: ``radial`` (the
  mean ``|e . d|``, what the Doppler measures) and ``tangential`` (the mean ``|e - (e . d) d|``);
- for models, the EPE per origin of the point's label in the shard: ``optical`` (a dynamic flow
  with an optical-flow target: the camera solved it), ``radar`` (a dynamic flow without one: the
  tracks of :mod:`supervision.tracking`, or the Doppler alone) and ``static`` (no dynamic flow).

Rows for all moving points, for those within ``--near`` metres of the radar and those beyond.
A diagnosis for validation or training drives (never to choose anything on evaluation drives).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from arterial_breakdown import model_under
from numpy.typing import NDArray

from radarflow.model import RadarFlowNet
from shared.labels import LabelShard, read_shard
from supervision.truth import truth_flows
from trainer.data import find_logs
from trainer.evaluation import EvalPair, eval_pairs, model_predictor

ORIGINS = ("optical", "radar", "static")  # the label origin of a moving point


@dataclass(frozen=True)
class Moving:
    """Per truly moving point of one source: flow error, frame-1 position, called static, and
    the origin of its label (an index into :data:`ORIGINS`, -1 where unknown)."""

    err: NDArray[np.float64]  # (N, 3) prediction minus truth
    xyz: NDArray[np.float64]  # (N, 3)
    static: NDArray[np.bool_]  # (N,)
    origin: NDArray[np.int8]  # (N,)


@dataclass(frozen=True)
class Row:
    """One source's figures over one range class of the truly moving points."""

    source: str
    ranges: str
    points: int
    epe_m: float
    static_share: float
    epe_called_static_m: float
    epe_called_dynamic_m: float
    radial_m: float
    tangential_m: float
    epe_by_origin_m: dict[str, float]
    origin_share: dict[str, float]


def split_los(err: NDArray[np.float64], xyz: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    """Per point, ``|e . d|`` and ``|e - (e . d) d|`` with ``d`` the unit line of sight."""
    d = xyz / np.maximum(np.linalg.norm(xyz, axis=1, keepdims=True), 1e-9)
    along = (err * d).sum(axis=1)
    return np.abs(along), np.linalg.norm(err - along[:, None] * d, axis=1)


def origins(arrays: Mapping[str, NDArray[Any]]) -> NDArray[np.int8]:
    """Per point of a shard's ``arrays``, the index in :data:`ORIGINS` of its label's origin."""
    a = arrays
    dyn = a["dynamic_flow_valid"]
    return np.where(dyn & a["optical_flow_valid"], 0, np.where(dyn, 1, 2)).astype(np.int8)


def label_moving(shard: LabelShard, truth: Path) -> Moving:
    """The truly moving points of one shard, its labels against the truth."""
    gt = truth_flows(shard, truth)
    a = shard.arrays
    label = np.where(
        a["dynamic_flow_valid"][:, None], np.nan_to_num(a["dynamic_flow"]), a["static_flow"]
    ).astype(np.float64)
    m = gt["dynamic"]
    return Moving(
        label[m] - gt["flow"][m],
        a["pc1"][m, :3].astype(np.float64),
        ~a["dynamic_flow_valid"][m],
        origins(a)[m],
    )


def pair_origins(shards: list[LabelShard]) -> dict[bytes, NDArray[np.int8]]:
    """Label origins of every shard pair, keyed by its frame-1 cloud's bytes (to join pairs)."""
    keyed = {}
    for shard in shards:
        o = origins(shard.arrays)
        off = shard.arrays["pc1_offsets"]
        pc1 = shard.arrays["pc1"]
        for i in range(len(off) - 1):
            keyed[np.ascontiguousarray(pc1[off[i] : off[i + 1]]).tobytes()] = o[off[i] : off[i + 1]]
    return keyed


def model_moving(
    model: RadarFlowNet, pairs: list[EvalPair], keyed: dict[bytes, NDArray[np.int8]]
) -> Moving:
    """The truly moving points of every pair, the model's flow against the truth."""
    predict = model_predictor(model)
    errs, xyz, static, origin = [], [], [], []
    for pair in pairs:
        m = pair.dynamic
        if not len(pair.pc1) or not m.any():
            continue
        p = predict(pair)
        errs.append(np.asarray(p.flow, np.float64)[m] - pair.flow[m].astype(np.float64))
        xyz.append(pair.pc1[m, :3].astype(np.float64))
        static.append(~np.asarray(p.dynamic, bool)[m])
        o = keyed.get(np.ascontiguousarray(pair.pc1).tobytes())
        origin.append(o[m] if o is not None else np.full(int(m.sum()), -1, np.int8))
    return Moving(
        np.concatenate(errs), np.concatenate(xyz), np.concatenate(static), np.concatenate(origin)
    )


def _mean(x: NDArray[np.float64]) -> float:
    return float(x.mean()) if len(x) else math.nan


def rows(source: str, mv: Moving, near: float) -> list[Row]:
    """The figures of ``mv`` over all its points, those within ``near`` m and those beyond."""
    epe = np.linalg.norm(mv.err, axis=1)
    radial, tangential = split_los(mv.err, mv.xyz)
    rng = np.linalg.norm(mv.xyz, axis=1)
    out = []
    for name, sel in (
        ("all", np.ones(len(epe), bool)),
        (f"0-{near:g} m", rng < near),
        (f"{near:g}+ m", rng >= near),
    ):
        n = int(sel.sum())
        by_origin = {o: _mean(epe[sel & (mv.origin == k)]) for k, o in enumerate(ORIGINS)}
        share = {
            o: float((sel & (mv.origin == k)).sum()) / max(n, 1) for k, o in enumerate(ORIGINS)
        }
        out.append(
            Row(
                source,
                name,
                n,
                _mean(epe[sel]),
                float(mv.static[sel].sum()) / max(n, 1),
                _mean(epe[sel & mv.static]),
                _mean(epe[sel & ~mv.static]),
                _mean(radial[sel]),
                _mean(tangential[sel]),
                by_origin,
                share,
            )
        )
    return out


HEAD = (
    "| source | range | moving pts | EPE m | static % | EPE called static | EPE called dynamic "
    "| radial m | tangential m | EPE label optical / radar / static (share %) |\n"
    "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |"
)


def markdown(table: list[Row]) -> str:
    """One line per source and range class."""
    lines = [HEAD]
    for r in table:
        origin = " / ".join(
            f"{r.epe_by_origin_m[o]:.3f} ({100 * r.origin_share[o]:.0f})" for o in ORIGINS
        )
        lines.append(
            f"| {r.source} | {r.ranges} | {r.points} | {r.epe_m:.3f} | {100 * r.static_share:.1f} "
            f"| {r.epe_called_static_m:.3f} | {r.epe_called_dynamic_m:.3f} | {r.radial_m:.3f} "
            f"| {r.tangential_m:.3f} | {origin} |"
        )
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--data", type=Path, required=True, help="<vehicle>/<log>.mcap + truth")
    parser.add_argument("--compare", nargs="*", default=[], metavar="NAME=RUN")
    parser.add_argument("--near", type=float, default=20.0, help="metres")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    logs = find_logs(args.data)
    shards = [read_shard(f.labels) for f in logs]
    table: list[Row] = []
    labels = [
        label_moving(s, f.mcap.with_name(f.log + ".gt.npz"))
        for s, f in zip(shards, logs, strict=True)
    ]
    joined = Moving(
        *(np.concatenate([getattr(m, k) for m in labels]) for k in Moving.__annotations__)
    )
    table += rows("VISC labels", joined, args.near)
    pairs = eval_pairs(logs)
    keyed = pair_origins(shards)
    for spec in args.compare:
        name, _, run = spec.partition("=")
        model, _ = model_under(Path(run), "manifest")
        table += rows(name, model_moving(model, pairs, keyed), args.near)
    if args.json:
        print(json.dumps([asdict(r) for r in table], indent=1))
    else:
        print(markdown(table))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
