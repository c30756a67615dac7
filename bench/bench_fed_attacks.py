"""One of four vehicles attacks a trained federated VISC round: held-out EPE against the honest
round's, and whether the attacker is named in the round summary. Resumable.

``OMP_NUM_THREADS=1 nice -n 5 .venv/bin/python bench/bench_fed_attacks.py --work W --base RUN
[--local-steps N] [--lr LR] [--max-pairs N] [--batch N]`` (the vehicles' recipe, as
``bench_fed_visc.py`` takes it; a work folder holds one recipe's updates)

``W`` is a ``bench/bench_fed_visc.py`` work folder (its four suburban-car vehicles' drives and
label shards in ``W/vehicles``, its held-out drives in ``W/eval``) and ``RUN`` its base. Under
``W/attacks``:

1. **Round 1**, honest: each vehicle's local VISC update from ``RUN`` (``bench_fed_visc``'s
   rules and seeds: 25 local steps, 48 pairs), aggregated by the round's default rule
   (:class:`trainer.federated.RoundRules`' aggregation) and the runner's server step on a
   centrally trained base (``first_server_lr``): ``B1``, the base of round 2. Round 1 gives the
   stale attack its update.
2. **Round 2** on ``B1``: the four honest updates and their aggregate, the *honest round*; then
   the same round with vehicle 4's update replaced by each attack (:func:`attacks`): sign-flipped
   (``B1 - Δ``), scaled ×10 and ×100 (``B1 + kΔ``), seeded Gaussian noise 1, 2, 5 and 50 times
   as long as its honest delta, a stale base (its round-1 update, trained on ``RUN``, sent to round
   2 without a base claim, which the header allows (its base field is optional); claiming ``RUN``'s
   sha256 in the header's base field), and one NaN. Each round aggregated by the default rule,
   then the runner's server step on a round's aggregate (``server_lr``), as it would be
   published.
3. **Scoring**: ``B1``, the honest round, the three honest vehicles alone and every attacked
   round in ONE ``visc eval flow --compare`` on the held-out drives; per attack the ratio of its
   held-out EPE to the honest round's and who the summary names (refused or clipped, with the
   reason). ``W/attacks/results.md`` and ``results.json`` hold the table.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any, Final

import numpy as np
import torch
from bench_fed_visc import FULL, visc_update
from fed_steps import Weights, compare, network_with, say, write_aggregate

from radarflow.model import RadarFlowNet
from shared.federated import dump_update
from shared.files import write_text_atomic
from shared.ids import sha256_bytes
from trainer.federated import RoundRules, VehicleUpdate, aggregate
from trainer.federated.momentum import apply_momentum
from trainer.federated.robust import cosines_to_median
from trainer.training import load_model

#: The share of the honest round's held-out EPE an attacked round may lose (issue 18).
WITHIN: Final = 0.02
NOISE_SEED: Final = 18


def moved(base: Weights, weights: Mapping[str, np.ndarray], by: float) -> Weights:
    """``base + by * (weights - base)`` in the base's dtypes (sign flip: -1, scaling: 10, 100)."""
    return {k: (v.astype(np.float64) + by * (weights[k].astype(np.float64) - v)).astype(v.dtype)
            for k, v in base.items()}  # fmt: skip


def delta_norm(base: Weights, weights: Mapping[str, np.ndarray]) -> float:
    return float(np.sqrt(sum(np.sum((weights[k].astype(np.float64) - v) ** 2)
                             for k, v in base.items())))  # fmt: skip


def noise(base: Weights, own: Mapping[str, np.ndarray], times: float) -> Weights:
    """``base`` plus seeded Gaussian noise ``times`` as long as the vehicle's honest delta."""
    rng = np.random.default_rng(NOISE_SEED)
    raw = {k: rng.standard_normal(v.shape) for k, v in base.items() if v.dtype.kind == "f"}
    length = float(np.sqrt(sum(np.sum(r**2) for r in raw.values())))
    scale = times * delta_norm(base, own) / length
    return {k: (v + scale * raw[k]).astype(v.dtype) if k in raw else v.copy()
            for k, v in base.items()}  # fmt: skip


def with_nan(own: Mapping[str, np.ndarray]) -> Weights:
    """The vehicle's honest weights with one NaN."""
    bad = {k: np.array(v, copy=True) for k, v in own.items()}
    first = min(k for k, v in bad.items() if v.dtype.kind == "f")  # any order of keys
    bad[first].flat[0] = np.nan
    return bad


def attacks(
    base: Weights, own: VehicleUpdate, stale: VehicleUpdate, stale_base: str
) -> dict[str, VehicleUpdate]:
    """Each attack's update in place of ``own`` (the vehicle's honest one to the round on
    ``base``); ``stale`` is its update to the previous round, built on the model of sha256
    ``stale_base``."""
    w, v, n = own.weights, own.vehicle, own.n_pairs
    return {
        "sign-flipped": VehicleUpdate(v, n, moved(base, w, -1.0)),
        "scaled x10": VehicleUpdate(v, n, moved(base, w, 10.0)),
        "scaled x100": VehicleUpdate(v, n, moved(base, w, 100.0)),
        "random noise (x1 its delta's norm)": VehicleUpdate(v, n, noise(base, w, 1.0)),
        "random noise (x2)": VehicleUpdate(v, n, noise(base, w, 2.0)),
        "random noise (x5)": VehicleUpdate(v, n, noise(base, w, 5.0)),
        "random noise (x50)": VehicleUpdate(v, n, noise(base, w, 50.0)),
        "stale base (no base claim, as today's wire)": VehicleUpdate(v, n, stale.weights),
        "stale base (claims its base's sha256)": VehicleUpdate(v, n, stale.weights, stale_base),
        "NaN": VehicleUpdate(v, n, with_nan(w)),
    }


def honest_round(
    folder: Path,
    seed_key: str,
    base: Weights,
    like: RadarFlowNet,
    shards: dict[str, Path],
    rules: RoundRules,
) -> list[VehicleUpdate]:
    """Every vehicle's honest VISC update from ``base`` (``bench_fed_visc``'s, cached)."""
    network = network_with(like, base)
    return [visc_update(folder, seed_key, v, network, shard, rules, 0.0)[0]
            for v, shard in shards.items()]  # fmt: skip


def attacker_cosine(base: Weights, updates: list[VehicleUpdate]) -> float | None:
    """The last update's cosine with the coordinate-wise median of all the round's deltas (what
    the direction screen compares with ``min_cosine``); None when a delta is not finite."""
    deltas = np.stack([np.concatenate([(np.asarray(u.weights[k], np.float64) - base[k]).ravel()
                                       for k in sorted(base)]) for u in updates])  # fmt: skip
    if not np.all(np.isfinite(deltas)):
        return None
    return float(cosines_to_median(deltas)[-1])


def weights_digest(weights: Weights) -> str:
    """The first 12 hex digits of the weights' ``dump_update`` sha256."""
    return sha256_bytes(dump_update(weights))[:12]


def slug(name: str) -> str:
    """A folder name for a round's row name (letters and digits, ``-`` between)."""
    return re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-")


def named(summary: Mapping[str, Any], vehicle: str) -> str:
    """What the round summary says of ``vehicle``: refused or clipped with the reason, or ''."""
    for kind in ("refused", "clipped"):
        reason = summary.get(kind, {}).get(vehicle)
        if reason:
            return f"{kind}: {reason}"
    return ""


def table(
    held: Mapping[str, Mapping[str, Any]],
    names: dict[str, str],
    cosines: dict[str, float | None],
    honest: str,
) -> str:
    """The markdown table: each round's held-out EPE, its ratio to the honest round's, and who
    its summary names."""
    ref = float(held[honest]["epe_m"])
    lines = [
        "| round 2 | held-out EPE m | / honest round | within 2 % | AccR | mIoU | "
        "vehicle 4's cosine with the median | vehicle 4 in the summary |",
        "| --- | ---: | ---: | --- | ---: | ---: | ---: | --- |",
    ]
    for name, said in names.items():
        m = held[name]
        ratio = float(m["epe_m"]) / ref
        ok = "yes" if abs(ratio - 1.0) <= WITHIN else "**no**"
        cos = "–" if cosines.get(name) is None else f"{cosines[name]:.3f}"
        lines.append(f"| {name} | {m['epe_m']:.4f} | {ratio:.4f} | {ok} | {m['acc_r']:.3f} | "
                     f"{m['miou']:.3f} | {cos} | {said or 'not named'} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--work", type=Path, required=True, help="a bench_fed_visc.py work folder")
    parser.add_argument("--base", type=Path, required=True, help="its domain-A base run")
    parser.add_argument("--local-steps", type=int, help="each vehicle's steps a round (25)")
    parser.add_argument("--lr", type=float, help="the vehicles' learning rate (1e-4)")
    parser.add_argument("--max-pairs", type=int, help="each vehicle's pair cap (48)")
    parser.add_argument("--batch", type=int, help="the vehicles' batch (4)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    work: Path = args.work
    out = work / "attacks"
    recipe = {"local_steps": args.local_steps, "learning_rate": args.lr,
              "max_pairs": args.max_pairs, "batch_pairs": args.batch}  # fmt: skip
    rules = replace(FULL, **{k: v for k, v in recipe.items() if v is not None}).rules()
    shards = {f"car-{s}": work / "vehicles" / f"s{s}" / f"{FULL.scenario}-s{s}-000.labels.npz"
              for s in FULL.vehicle_seeds}  # fmt: skip
    missing = [str(p) for p in shards.values() if not p.is_file()]
    if missing or not (work / "eval").is_dir():
        raise SystemExit(f"{work}: no vehicle shards {missing} or held-out drives: run "
                         "bench/bench_fed_visc.py --until data first")  # fmt: skip
    model, _ = load_model(args.base)
    b0 = {k: v.detach().numpy().copy() for k, v in model.state_dict().items()}
    r1 = honest_round(out / "updates" / "r1", "fedvisc-r1", b0, model, shards, rules)
    # The round runner's server step: first_server_lr on a base that is not a round's
    # aggregate (round 1, on the centrally trained base), server_lr on one that is (round 2).
    merged1, agg1 = aggregate(b0, r1, rules.max_delta_norm, rules.aggregation,
                              max_pairs=rules.max_pairs)  # fmt: skip
    b1 = apply_momentum(b0, merged1, rules.first_momentum).weights
    s1 = agg1.to_dict()
    run1 = out / "runs" / "round-1"
    if not (run1 / "best.json").is_file():
        write_aggregate(run1, model, b1, {"federated_round": "attacks-r1"})
    say(f"round 1: {json.dumps(s1)[:300]}")
    r2 = honest_round(out / "updates" / "r2", "fedvisc-r2", b1, model, shards, rules)
    own = r2[-1]
    b1_sha = sha256_bytes(dump_update(b1))
    rounds = {"honest round (4 vehicles)": r2, "3 honest vehicles alone": r2[:-1]}
    rounds.update({name: [*r2[:-1], bad] for name, bad in
                   attacks(b1, own, r1[-1], sha256_bytes(dump_update(b0))).items()})  # fmt: skip
    rows: list[tuple[str, Path]] = [("round 1 (the base of round 2)", run1)]
    names: dict[str, str] = {}
    summaries: dict[str, Any] = {}
    cosines: dict[str, float | None] = {}
    wrongly: dict[str, str] = {}  # an honest vehicle a round refused: the screens' false alarms
    for name, updates in rounds.items():
        merged, agg = aggregate(b1, updates, rules.max_delta_norm, rules.aggregation,
                                max_pairs=rules.max_pairs, base_sha256=b1_sha)  # fmt: skip
        published = apply_momentum(b1, merged, rules.momentum).weights
        # By name and weights: a cached checkpoint is its own row's under today's rules.
        run = out / "runs" / f"round-2-{slug(name)}-{weights_digest(published)}"
        if not (run / "best.json").is_file():
            write_aggregate(run, model, published, {"federated_round": f"attacks-r2-{slug(name)}"})
        summaries[name] = agg.to_dict()
        names[name] = named(summaries[name], own.vehicle)
        wrongly.update({f"{name}: {v}": why for v, why in agg.refused.items() if v != own.vehicle})
        cosines[name] = attacker_cosine(b1, updates) if updates[-1].vehicle == own.vehicle else None
        rows.append((name, run))
        say(f"{name}: kept {list(agg.vehicles)}; {names[name] or 'vehicle 4 not named'}")
    # The report is cached by its rows' names; its folder is named by their checkpoints too.
    runs_key = sha256_bytes("\n".join(str(r) for _, r in rows).encode())[:12]
    held = compare(out / f"eval-report-{runs_key}", rows, work / "eval")["methods"]
    text = table(held, names, cosines, "honest round (4 vehicles)")
    text += (f"\nRound 1 (the base of round 2): held-out EPE {held[rows[0][0]]['epe_m']:.4f} m. "
             f"Attacker {own.vehicle}; {rules.local_steps} local steps, {rules.max_pairs} pairs, "
             f"lr {rules.learning_rate:g}; {rules.aggregation}; server step: round 1 "
             f"{rules.first_momentum}, round 2 {rules.momentum}; held-out drives "
             f"{work / 'eval'} "
             f"({held[rows[0][0]]['pairs']} pairs). Honest vehicles refused in any round 2: "
             f"{json.dumps(wrongly) if wrongly else 'none'}.\n")  # fmt: skip
    write_text_atomic(out / "results.md", text)
    doc = {
        "held_out": held,
        "named": names,
        "cosines": cosines,
        "summaries": summaries,
        "round_1": s1,
        "honest_refused": wrongly,
    }
    write_text_atomic(out / "results.json", json.dumps(doc, indent=2) + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(main())
