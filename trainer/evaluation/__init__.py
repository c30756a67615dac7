"""Evaluation of scene-flow methods on simulated drives with truth, and the classical baseline.

:func:`eval_pairs` reads the held-out pairs, :func:`model_predictor` / :func:`baseline_predictor`
answer them, :func:`evaluate` scores with :mod:`shared.metrics`, :mod:`.report` prints tables.
"""

from trainer.evaluation.doppler import (
    BaselinePrediction,
    DopplerConfig,
    EgoEstimate,
    classical_flow,
    doppler_velocity,
    pair_transform,
)
from trainer.evaluation.harness import (
    BASELINE,
    EvalMetrics,
    EvalPair,
    Prediction,
    Predictor,
    baseline_predictor,
    eval_pairs,
    evaluate,
    model_predictor,
    score,
)
from trainer.evaluation.report import markdown, render, report_dict, write_report

__all__ = [
    "BASELINE",
    "BaselinePrediction",
    "DopplerConfig",
    "EgoEstimate",
    "EvalMetrics",
    "EvalPair",
    "Prediction",
    "Predictor",
    "baseline_predictor",
    "classical_flow",
    "doppler_velocity",
    "eval_pairs",
    "evaluate",
    "markdown",
    "model_predictor",
    "pair_transform",
    "render",
    "report_dict",
    "score",
    "write_report",
]
