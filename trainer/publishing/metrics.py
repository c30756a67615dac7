"""The candidate's metrics: scored on held-out drives with truth, or read from a JSON file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from trainer.data import find_logs
from trainer.evaluation import eval_pairs, evaluate, model_predictor
from trainer.publishing.errors import CandidateMetricsError
from trainer.training import load_model


def evaluate_run(run: Path, data: Path, checkpoint: str = "best") -> dict[str, Any]:
    """The harness's figures (``epe_m``, ``acc_s``, ...) of a run's checkpoint on ``data``."""
    model, _ = load_model(run, checkpoint)
    pairs = eval_pairs(find_logs(data))
    return dict(evaluate(model_predictor(model), pairs).to_dict())


def read_metrics(path: Path) -> dict[str, Any]:
    """A JSON object of figures, e.g. the output of ``visc eval flow --model RUN --json``."""
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise CandidateMetricsError(f"{path}: cannot read metrics JSON: {err}") from err
    if not isinstance(doc, dict):
        raise CandidateMetricsError(f"{path}: metrics must be a JSON object")
    return doc
