"""Does a trained model fit its moving points' labels, and which loss terms pull them where?

``python bench/mover_fit.py --data DIR --run RUN [--batches 20] [--json]``

For the training pairs of every ``<vehicle>/<log>.mcap`` of ``DIR`` with its ``.gt.npz`` and
VISC label shard, cut to the run's ``max_points`` and batched as the run trained (its batch
size, in order), at the run's best weights in training mode (the forward pass its loss saw):

- counts: the truly moving points (simulator truth), how many the truncation to ``max_points``
  drops, and by the origin of their label (``optical``: a dynamic flow with an optical-flow
  target; ``radar``: a dynamic flow without one, the tracked movers; ``none``: no dynamic
  flow), with their mean confidence; per batch the share of real points in L_dyn;
- per origin, the coarse flow's error against its label and against the truth (radial and
  tangential along the line of sight) and the share the head scores static (in training those
  take the rigid flow, so L_self reaches their coarse flow only through the rigid fit); the
  same for the truly static points that carry a dynamic flow label (``static, ... label``);
- on the first ``--batches`` batches, per loss term (weighted as in the objective), the
  gradient of the term with respect to the flow head's output at those points: its mean norm
  and its mean component along ``label - coarse`` (positive: towards the label) and along
  ``truth - coarse``; and the norm of each term's gradient over all parameters.

A diagnosis for training or validation drives (never to choose anything on evaluation drives).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from moving_errors import split_los
from numpy.typing import NDArray
from torch import Tensor

from radarflow.data import Batch, PairSample, collate, shard_samples
from radarflow.losses import LossConfig, VISCObjective
from radarflow.model import FlowOutput, RadarFlowNet
from shared.labels import read_shard
from supervision.truth import truth_flows
from trainer.data import LogFiles, find_logs
from trainer.training import TrainConfig
from trainer.training.checkpoint import load_model

ORIGINS = ("optical", "radar", "none")


@dataclass(frozen=True)
class Truthed:
    """A training sample with its points' truth: flow (N, 3) and truly moving (N,)."""

    sample: PairSample
    flow: NDArray[np.float64]
    moving: NDArray[np.bool_]


def log_pairs(files: LogFiles, max_points: int) -> tuple[list[Truthed], int, int]:
    """The log's non-gap pairs cut to ``max_points`` with their truth; and the truly moving
    points of frame 1 before and after the cut."""
    shard = read_shard(files.labels)
    gt = truth_flows(shard, files.mcap.with_name(files.log + ".gt.npz"))
    off = shard.arrays["pc1_offsets"]
    out, before, after = [], 0, 0
    for i, s in enumerate(shard_samples(shard, files.log)):
        moving = gt["dynamic"][off[i] : off[i + 1]]
        flow = gt["flow"][off[i] : off[i + 1]]
        if s.gap:
            continue
        t = s.truncated(max_points)
        n = len(t.pc1)
        before += int(moving.sum())
        after += int(moving[:n].sum())
        out.append(Truthed(t, flow[:n], moving[:n]))
    return out, before, after


def origin_of(sample: PairSample) -> NDArray[np.int8]:
    """Per point, its label's origin as an index into :data:`ORIGINS`."""
    t = sample.targets
    if t is None:
        return np.full(len(sample.pc1), 2, np.int8)
    return np.where(t.dyn_valid & t.optical_valid, 0, np.where(t.dyn_valid, 1, 2)).astype(np.int8)


def _terms(objective: VISCObjective, loss_terms: dict[str, Tensor]) -> dict[str, Tensor]:
    """Each term of the total loss with the weight the objective gives it."""
    cfg, ss = objective.config, objective.config.self_supervised
    return {
        "dyn": loss_terms["dyn"],
        "opt": cfg.lambda_opt * loss_terms["opt"],
        "chamfer": ss.chamfer_weight * loss_terms["chamfer"],
        "smooth": ss.smooth_weight * loss_terms["smooth"],
        "radial": ss.radial_weight * loss_terms["radial"],
        "trans": cfg.trans_weight * loss_terms["trans"],
        "seg": cfg.seg_weight * loss_terms["seg"],
    }


@dataclass
class Acc:
    """Sums of per-point figures of one origin."""

    n: int = 0
    static: int = 0
    conf: float = 0.0
    err_label: float = 0.0
    err_truth: float = 0.0
    radial: float = 0.0
    tangential: float = 0.0
    label_truth: float = 0.0
    along: float = 0.0
    motion: float = 0.0
    label_tangential: float = 0.0

    def add(
        self,
        coarse: NDArray[np.float64],
        label: NDArray[np.float64],
        truth: NDArray[np.float64],
        xyz: NDArray[np.float64],
        static: NDArray[np.bool_],
        conf: NDArray[np.float64],
        rigid: NDArray[np.float64],
    ) -> None:
        """Add points (each argument per point; ``rigid`` the ego motion's flow there)."""
        self.n += len(coarse)
        self.static += int(static.sum())
        self.conf += float(conf.sum())
        self.err_label += float(np.linalg.norm(coarse - label, axis=1).sum())
        self.err_truth += float(np.linalg.norm(coarse - truth, axis=1).sum())
        r, t = split_los(coarse - truth, xyz)
        self.radial += float(r.sum())
        self.tangential += float(t.sum())
        self.label_truth += float(np.linalg.norm(label - truth, axis=1).sum())
        self.label_tangential += float(split_los(label - truth, xyz)[1].sum())
        own = truth - rigid  # the point's own motion
        size = np.linalg.norm(own, axis=1)
        unit = own / np.maximum(size, 1e-9)[:, None]
        self.along += float(((coarse - rigid) * unit).sum())
        self.motion += float(size.sum())

    def means(self) -> dict[str, float]:
        """The per-point means (nan without points)."""
        n = self.n or math.nan
        return {
            "points": self.n,
            "static_share": self.static / n,
            "confidence": self.conf / n,
            "coarse_vs_label_m": self.err_label / n,
            "coarse_vs_truth_m": self.err_truth / n,
            "coarse_radial_m": self.radial / n,
            "coarse_tangential_m": self.tangential / n,
            "label_vs_truth_m": self.label_truth / n,
            "label_tangential_m": self.label_tangential / n,
            "own_motion_m": self.motion / n,
            "coarse_along_own_m": self.along / n,
        }


def _capture(model: RadarFlowNet) -> tuple[list[Tensor], Callable[[], None]]:
    """The flow head's output of each forward pass (kept in a list), and a remover."""
    seen: list[Tensor] = []

    def hook(_m: torch.nn.Module, _i: Any, out: Tensor) -> None:
        seen.append(out)

    handle = model.flow_head.register_forward_hook(hook)
    return seen, handle.remove


@dataclass(frozen=True)
class Steps:
    """One batch's forward pass, its weighted loss terms, and per term (when asked) the descent
    step on the flow head's output (minus the gradient, (B, L, 3)) and the gradient's norm over
    the parameters."""

    out: FlowOutput
    terms: dict[str, float]
    head: dict[str, NDArray[np.float64]]
    param_norm: dict[str, float]


def term_steps(
    model: RadarFlowNet, objective: VISCObjective, batch: Batch, gradients: bool
) -> Steps:
    """The model's output on ``batch`` in its current mode and each term's pull (see
    :class:`Steps`); without ``gradients`` no backward pass (``head`` and ``param_norm`` empty)."""
    seen, remove = _capture(model)
    try:
        with torch.set_grad_enabled(gradients):
            out = model(batch.pc1, batch.pc2, batch.mask1, batch.mask2, interval=batch.dt)
            loss = objective(out, batch.pc1, batch.pc2, batch.targets, batch.mask1, batch.mask2)
    finally:
        remove()
    terms = _terms(objective, loss.terms)
    head: dict[str, NDArray[np.float64]] = {}
    norms: dict[str, float] = {}
    if gradients:
        params = [p for p in model.parameters() if p.requires_grad]
        for k, v in terms.items():
            if not v.requires_grad:
                continue
            g = torch.autograd.grad(v, [seen[0], *params], retain_graph=True, allow_unused=True)
            gh = g[0] if g[0] is not None else torch.zeros_like(seen[0])
            head[k] = -gh.detach().double().numpy()
            norms[k] = sum(float(x.square().sum()) for x in g[1:] if x is not None) ** 0.5
    return Steps(out, {k: float(v.detach()) for k, v in terms.items()}, head, norms)


def diagnose(run: Path, data: Path, batches: int) -> dict[str, Any]:
    """The figures of the module docstring for ``run``'s best weights on ``data``'s logs."""
    model, ckpt = load_model(run)
    tc = TrainConfig.model_validate(ckpt.manifest["train_config"])
    objective = VISCObjective(LossConfig.from_dict(ckpt.manifest["loss_config"]))
    logs = [f for f in find_logs(data) if f.labels.is_file()]
    pairs: list[Truthed] = []
    counts: dict[str, Any] = {"moving_before_cut": 0, "moving_after_cut": 0}
    for f in logs:
        p, before, after = log_pairs(f, tc.max_points)
        pairs += p
        counts["moving_before_cut"] += before
        counts["moving_after_cut"] += after
    accs = {o: Acc() for o in ORIGINS}
    wrong = {o: Acc() for o in ORIGINS[:2]}  # truly static points with a dynamic flow label
    grads: dict[str, dict[str, list[float]]] = {}
    param_norms: dict[str, list[float]] = {}
    dyn_shares: list[float] = []
    loss_sums: dict[str, list[float]] = {}
    model.train()
    for b, i in enumerate(range(0, len(pairs), tc.batch_size)):
        group = pairs[i : i + tc.batch_size]
        batch = collate([g.sample for g in group])
        want_grad = b < batches
        step = term_steps(model, objective, batch, want_grad)
        out, terms, term_grads = step.out, step.terms, step.head
        tg = batch.targets
        if tg.dyn_selected is None or tg.dyn_flow is None:
            continue  # a batch without label targets
        real = batch.mask1
        dyn_shares.append(float(tg.dyn_selected.sum()) / float(real.sum()))
        for k, v in terms.items():
            loss_sums.setdefault(k, []).append(v)
        for k, v in step.param_norm.items():
            param_norms.setdefault(k, []).append(v)
        coarse = out.coarse_flow.detach().double().numpy()
        static = out.is_static.detach().numpy()
        label = tg.dyn_flow.double().numpy()
        conf = (tg.confidence if tg.confidence is not None else real.float()).double().numpy()
        for j, g in enumerate(group):
            n = len(g.sample.pc1)
            m = g.moving
            org = origin_of(g.sample)
            xyz = g.sample.pc1[:, :3].astype(np.float64)
            T = g.sample.targets.T_21 if g.sample.targets is not None else np.eye(4)
            rig = xyz @ (T[:3, :3] - np.eye(3)).T + T[:3, 3]
            for o, name in enumerate(ORIGINS[:2]):
                sel = ~m & (org == o)
                if sel.any():
                    c = coarse[j, :n][sel]
                    wrong[name].add(
                        c, label[j, :n][sel], g.flow[sel], xyz[sel], static[j, :n][sel],
                        conf[j, :n][sel], rig[sel],
                    )  # fmt: skip
            for o, name in enumerate(ORIGINS):
                sel = m & (org == o)
                if not sel.any():
                    continue
                lab = label[j, :n][sel] if name != "none" else g.flow[sel]
                c = coarse[j, :n][sel]
                accs[name].add(
                    c,
                    lab,
                    g.flow[sel],
                    xyz[sel],
                    static[j, :n][sel],
                    conf[j, :n][sel],
                    rig[sel],
                )
                if name == "none":
                    continue
                to_label = lab - c
                to_truth = g.flow[sel] - c
                ul = to_label / np.maximum(np.linalg.norm(to_label, axis=1, keepdims=True), 1e-9)
                ut = to_truth / np.maximum(np.linalg.norm(to_truth, axis=1, keepdims=True), 1e-9)
                for term, gh in term_grads.items():
                    down = gh[j, :n][sel]
                    rec = grads.setdefault(
                        f"{name}:{term}", {"norm": [], "to_label": [], "to_truth": []}
                    )
                    rec["norm"] += np.linalg.norm(down, axis=1).tolist()
                    rec["to_label"] += (down * ul).sum(axis=1).tolist()
                    rec["to_truth"] += (down * ut).sum(axis=1).tolist()
    counts["pairs"] = len(pairs)
    counts["dyn_share_per_batch"] = float(np.mean(dyn_shares))
    return {
        "run": str(run),
        "step": ckpt.step,
        "counts": counts,
        "by_origin": {
            **{o: a.means() for o, a in accs.items()},
            **{f"static, {o} label": a.means() for o, a in wrong.items()},
        },
        "loss_terms": {k: float(np.mean(v)) for k, v in loss_sums.items()},
        "param_grad_norm": {k: float(np.mean(v)) for k, v in param_norms.items()},
        "head_grad": {
            k: {s: float(np.mean(x)) if x else math.nan for s, x in v.items()}
            for k, v in grads.items()
        },
    }


def markdown(report: dict[str, Any]) -> str:
    """The report as short tables."""
    lines = [f"run {report['run']} step {report['step']}: {json.dumps(report['counts'])}", ""]
    lines.append(
        "| origin | moving pts | static % | conf | coarse-label m | coarse-truth m "
        "| radial m | tangential m | label-truth m | its tangential m | own motion m "
        "| coarse along it m |"
    )
    lines.append("| --- |" + " ---: |" * 11)
    for o, r in report["by_origin"].items():
        lines.append(
            f"| {o} | {r['points']} | {100 * r['static_share']:.1f} | {r['confidence']:.2f} "
            f"| {r['coarse_vs_label_m']:.3f} | {r['coarse_vs_truth_m']:.3f} "
            f"| {r['coarse_radial_m']:.3f} | {r['coarse_tangential_m']:.3f} "
            f"| {r['label_vs_truth_m']:.3f} | {r['label_tangential_m']:.3f} "
            f"| {r['own_motion_m']:.3f} "
            f"| {r['coarse_along_own_m']:.3f} |"
        )
    lines += ["", "| term | loss | param grad norm |", "| --- | ---: | ---: |"]
    for k, v in report["loss_terms"].items():
        lines.append(f"| {k} | {v:.4f} | {report['param_grad_norm'].get(k, math.nan):.4f} |")
    lines += [
        "",
        "| origin:term | mean step norm | towards label | towards truth |",
        "| --- | ---: | ---: | ---: |",
    ]
    for k, v in report["head_grad"].items():
        lines.append(f"| {k} | {v['norm']:.2e} | {v['to_label']:+.2e} | {v['to_truth']:+.2e} |")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--data", type=Path, required=True, help="<vehicle>/<log>.mcap + truth")
    parser.add_argument("--run", type=Path, required=True, help="a visc train flow run")
    parser.add_argument("--batches", type=int, default=20, help="batches with gradients")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    report = diagnose(args.run, args.data, args.batches)
    print(json.dumps(report, indent=1) if args.json else markdown(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
