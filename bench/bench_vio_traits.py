"""VIO start and accuracy per real sensor trait, side by side with the clear drive:
``python bench/bench_vio_traits.py DIR [--drive SCENARIO:SEED ...] [--sets NAME ...] --json``.

For each drive and trait set (:data:`SETS`: ``clear``, ``lines``, ``gyro-bias``, ``imu`` = lines
+ gyro-bias, ``sparse``, ``rolling-blur`` = 30 ms readout + 10 ms exposure, ``lens``; the
``--trait`` names of ``bench/bench_odometry.py``) it simulates the drive into
``DIR/<scenario>-<seed>-<set>/`` unless a log is already there (``bench_odometry.py --simulate``
writes the same bytes), then runs ``bench_odometry.py LOG --core -1 --json`` (the labeler's
default odometry) in a child process twice: with the radar's Doppler and without
(``VISC_LABELER__ODOMETRY__USE_DOPPLER=false``); ``--causal`` runs the paper's causal VIO
instead (``bench_odometry.py --causal``, what ``visc eval odometry --causal [--without-doppler]``
runs), whose IMU-only row is dead-reckoned from the causal VIO's first state (its start's).
Each row gives the VIO's start (its kind, the time of its first pose and that time less the
first motion of the truth, negative for a start before it), VIO RTE and ATE, IMU-only ATE, and
VIO RTE and ATE over those of the clear drive of the same scenario, seed and Doppler setting.
The child's CPU seconds are in the JSON (``cpu_s``); each row also goes to stderr as one JSON
line when measured, so a long run that stops early keeps what it measured. Held-out seeds are
the default (urban-car 601, campus-drone 611): never used to tune anything.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from shared.truth import DriveTruth

BENCH = Path(__file__).resolve().parent

#: trait sets: their ``bench_odometry.py --trait`` names
SETS: dict[str, tuple[str, ...]] = {
    "clear": (),
    "lines": ("lines",),
    "gyro-bias": ("gyro-bias",),
    "imu": ("lines", "gyro-bias"),
    "sparse": ("sparse",),
    "rolling-blur": ("rolling", "blur"),
    "lens": ("lens",),
}
#: m/s; the truth's body speed above which the vehicle moves
MOVING_SPEED = 0.05


@dataclass(frozen=True)
class TraitRow:
    """One drive's VIO start and accuracy with or without Doppler (metres, seconds); a drive
    whose odometry fails has ``init_mode`` ``failed``, the error's class in ``error`` and no
    figures."""

    drive: str  # <scenario>-<seed>
    traits: str  # a name of SETS
    doppler: bool
    first_motion_s: float
    init_mode: str = "failed"
    vio_start_s: float | None = None
    start_after_motion_s: float | None = None  # negative: started before the first motion
    vio_rte_m: float | None = None
    vio_ate_m: float | None = None
    imu_ate_m: float | None = None
    rte_vs_clear: float | None = None
    ate_vs_clear: float | None = None
    cpu_s: float = 0.0
    error: str = ""


def first_motion_s(t_ns: np.ndarray, velocity: np.ndarray, start_ns: int) -> float:
    """Seconds from the log start to the first truth sample faster than :data:`MOVING_SPEED`
    (the log's length when it never moves)."""
    moving = np.flatnonzero(np.linalg.norm(velocity, axis=1) > MOVING_SPEED)
    at = int(t_ns[moving[0]]) if len(moving) else int(t_ns[-1])
    return (at - start_ns) / 1e9


def start_after_motion(vio_start_s: float, motion_s: float) -> float:
    """Seconds from the first motion to the VIO's first pose (negative: before it)."""
    return round(vio_start_s - motion_s, 2)


def with_clear_ratios(rows: list[TraitRow]) -> list[TraitRow]:
    """Each row with its RTE and ATE over those of the ``clear`` row of the same drive and
    Doppler setting (unchanged where there is none)."""
    clear = {(r.drive, r.doppler): r for r in rows if r.traits == "clear"}
    out = []
    for r in rows:
        base = clear.get((r.drive, r.doppler))
        if base is None or r.vio_rte_m is None or r.vio_ate_m is None:
            out.append(r)
            continue
        if base.vio_rte_m is None or base.vio_ate_m is None:
            out.append(r)
            continue
        fields = asdict(r)
        fields["rte_vs_clear"] = round(r.vio_rte_m / base.vio_rte_m, 2)
        fields["ate_vs_clear"] = round(r.vio_ate_m / base.vio_ate_m, 2)
        out.append(TraitRow(**fields))
    return out


def drive_log(root: Path, scenario: str, seed: int, name: str, seconds: float) -> Path:
    """The drive's MCAP under ``root``, simulated first when it is not there."""
    folder = root / f"{scenario}-{seed}-{name}"
    found = sorted(folder.glob("*/*.mcap"))
    if found:
        return found[0]
    sys.path.insert(0, str(BENCH))
    from bench_odometry import simulate

    return simulate(folder, scenario, seed, 0.0, seconds, False, (), SETS[name])


def measure(log: Path, drive: str, traits: str, doppler: bool, causal: bool = False) -> TraitRow:
    """``bench_odometry.py LOG --core -1 --json`` (``--causal``: the paper's causal VIO) in a
    child with Doppler on or off; a child that fails gives a ``failed`` row with its error's
    last line."""
    env = {**os.environ, "VISC_LABELER__ODOMETRY__USE_DOPPLER": str(doppler).lower()}
    env.setdefault("OMP_NUM_THREADS", "1")
    truth = _truth(log)
    motion = first_motion_s(truth["body_t_ns"], truth["body_velocity"], int(truth["start_ns"]))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    cmd = [sys.executable, str(BENCH / "bench_odometry.py"), str(log), "--core", "-1", "--json"]
    cmd += ["--causal"] if causal else []
    done = subprocess.run(cmd, env=env, check=False, capture_output=True, text=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = round((after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime), 1)
    if done.returncode != 0:
        lines = done.stderr.strip().splitlines() or [f"exit status {done.returncode}"]
        return TraitRow(drive, traits, doppler, round(motion, 2), cpu_s=cpu, error=lines[-1])
    row = json.loads(done.stdout)[0]
    metrics = row["metrics"]
    return TraitRow(
        drive=drive,
        traits=traits,
        doppler=doppler,
        first_motion_s=round(motion, 2),
        init_mode=row["init_mode"],
        vio_start_s=row["vio_start_s"],
        start_after_motion_s=start_after_motion(row["vio_start_s"], motion),
        vio_rte_m=metrics["vio"]["rte_m"],
        vio_ate_m=metrics["vio"]["ate_m"],
        imu_ate_m=metrics["imu"]["ate_m"],
        cpu_s=cpu,
    )


def _truth(log: Path) -> DriveTruth:
    from shared.truth import load_truth

    return load_truth(log.with_name(log.name.replace(".mcap", ".gt.npz")))


def markdown(rows: list[TraitRow]) -> str:
    """The rows as the BENCHMARKS table."""
    lines = [
        "| drive | traits | Doppler | VIO start | start − first motion, s | VIO RTE mm/frame "
        "| VIO ATE m | IMU-only ATE m | RTE / ATE vs clear |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        doppler = "yes" if r.doppler else "no"
        if r.vio_start_s is None or r.vio_rte_m is None or r.vio_ate_m is None:
            error = r.error.split(":", 1)[0].rsplit(".", 1)[-1]
            failed = f"| {r.drive} | {r.traits} | {doppler} | **failed** ({error}) |"
            lines.append(failed + 5 * " – |")
            continue
        after = "–" if r.start_after_motion_s is None else f"{r.start_after_motion_s:+.2f}"
        ratio = "–" if r.rte_vs_clear is None else f"{r.rte_vs_clear:.2f} / {r.ate_vs_clear:.2f}"
        lines.append(
            f"| {r.drive} | {r.traits} | {doppler} "
            f"| {r.init_mode}, {r.vio_start_s:.2f} s | {after} | {r.vio_rte_m * 1e3:.2f} "
            f"| {r.vio_ate_m:.3f} | {r.imu_ate_m:.3f} | {ratio} |"
        )
    return "\n".join(lines)


def _drive(text: str) -> tuple[str, int]:
    scenario, _, seed = text.rpartition(":")
    try:
        return scenario, int(seed)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"{text!r}: expected SCENARIO:SEED") from err


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", type=Path, help="folder of the drives (simulated when missing)")
    parser.add_argument(
        "--drive",
        type=_drive,
        action="append",
        help="SCENARIO:SEED (repeatable; default urban-car:601 and campus-drone:611)",
    )
    parser.add_argument("--sets", nargs="+", choices=list(SETS), default=list(SETS))
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument(
        "--doppler", choices=["both", "yes", "no"], default="both", help="which runs (both)"
    )
    parser.add_argument(
        "--causal", action="store_true", help="the paper's causal VIO, not the labeler's"
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    drives = args.drive or [("urban-car", 601), ("campus-drone", 611)]
    dopplers = {"both": (True, False), "yes": (True,), "no": (False,)}[args.doppler]
    rows = []
    for scenario, seed in drives:
        for name in args.sets:
            log = drive_log(args.root, scenario, seed, name, args.seconds)
            for doppler in dopplers:
                rows.append(measure(log, f"{scenario}-{seed}", name, doppler, args.causal))
                print(json.dumps(asdict(rows[-1])), file=sys.stderr, flush=True)  # progress
    rows = with_clear_ratios(rows)
    if args.json:
        print(json.dumps([asdict(r) for r in rows], indent=2))
    else:
        print(f"load {os.getloadavg()[0]:.1f}")
        print(markdown(rows))


if __name__ == "__main__":
    main()
