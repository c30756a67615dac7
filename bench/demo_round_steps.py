"""How many local steps should the demo's federated VISC round take? Scored on a validation drive.

``OMP_NUM_THREADS=1 nice -n 5 .venv/bin/python bench/demo_round_steps.py --demo DATA_DIR/demo
--work /tmp/demo-steps [--steps 10 25 50] [--val-seed 9001]``

After a default ``visc demo`` (its work folder kept), takes the fleet model it promoted and each
demo vehicle's on-board label shards (``spool/<vehicle>/labels/*.labels.npz``), and for every
step count trains each vehicle's VISC update as the round would
(:func:`edge_agent.local_visc.visc_update_from_shards`, the demo round's pairs, batch, learning
rate and per-vehicle seed), averages them (:func:`trainer.federated.aggregate.aggregate`) and
scores the base and every aggregate in one ``visc eval flow --compare`` on a *validation* drive
simulated here (urban-car, ``--val-seed``; never the demo's held-out drive, which its gate
scores). Resumable: each aggregate and the drive are kept in ``--work``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import torch
from fed_steps import VISC, compare, weights_of, write_aggregate

from edge_agent.federated import round_seed
from edge_agent.local_training import TrainingPlan
from edge_agent.local_visc import visc_update_from_shards
from shared.catalog import open_catalog
from shared.config import load_settings
from shared.store import open_store
from trainer.federated import VehicleUpdate
from trainer.federated.aggregate import aggregate
from trainer.fleet.scoring import promoted_model
from visc.commands.demo_processes import MODEL_NAME
from visc.commands.demo_round import FED_MAX_PAIRS, FED_MIN_PAIRS


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--demo", type=Path, required=True, help="a kept visc demo work folder")
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--steps", type=int, nargs="+", default=[10, 25, 50])
    parser.add_argument("--val-seed", type=int, default=9001)
    parser.add_argument("--round-id", default="demo-s1", help="seeds local training as the demo")
    args = parser.parse_args()
    torch.set_num_threads(1)
    settings = load_settings(overrides={"data_dir": args.demo})
    with open_catalog(settings.catalog) as catalog:
        record = catalog.latest_promoted(MODEL_NAME)
    if record is None:
        raise SystemExit(f"{args.demo}: no promoted {MODEL_NAME}")
    with open_store(settings.store) as store:
        base = promoted_model(store, record)
    val = args.work / "val" / f"s{args.val_seed}"
    if not val.exists():
        subprocess.run([VISC, "sim", "--scenario", "urban-car", "--seconds", "8", "--seed",
                        str(args.val_seed), "--out", str(val)], check=True)  # fmt: skip
    rows = [("base", args.work / "runs" / "base")]
    if not rows[0][1].exists():
        write_aggregate(rows[0][1], base, weights_of(base), {})
    vehicles = sorted(p.name for p in (args.demo / "spool").iterdir() if (p / "labels").is_dir())
    for steps in args.steps:
        run = args.work / "runs" / f"steps-{steps}"
        if not run.exists():
            updates = []
            for vehicle in vehicles:
                shards = sorted((args.demo / "spool" / vehicle / "labels").glob("*.labels.npz"))
                seed = round_seed(args.round_id, vehicle)
                plan = TrainingPlan(steps=steps, learning_rate=1e-4, batch_pairs=4,
                                    min_pairs=FED_MIN_PAIRS, seed=seed, threads=1)  # fmt: skip
                update = visc_update_from_shards(base, shards, plan, max_pairs=FED_MAX_PAIRS)
                print(f"{steps} steps, {vehicle}: VISC loss {update.loss_before:.4f} -> "
                      f"{update.loss_after:.4f}", flush=True)  # fmt: skip
                state = {k: t.detach().numpy() for k, t in update.state.items()}
                updates.append(VehicleUpdate(vehicle, update.n_pairs, state))
            merged, _ = aggregate(weights_of(base), updates, 10.0)
            write_aggregate(run, base, merged, {"steps": steps})
        rows.append((f"steps-{steps}", run))
    doc = compare(args.work / "eval", rows, val)
    for name, _ in rows:
        m = doc["methods"][name]
        print(f"{name}: EPE {m['epe_m']:.4f} m, AccR {m['acc_r']:.3f}, mIoU {m['miou']:.3f}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(main())
