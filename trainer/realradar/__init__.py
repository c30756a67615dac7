"""The real-radar check: raflow-demo pairs, evaluation against odometry (and truth), fine-tuning.

:mod:`.pairs` reads the JSON pair files into model input, :mod:`.evaluation` scores a model and
the classical baseline on them, :mod:`.finetune` adapts a simulation-trained checkpoint with
``L_self + L_trans`` (:mod:`.objective`). See docs/real-radar.md.
"""

from trainer.realradar.errors import RealPairError, RealPairNotFoundError
from trainer.realradar.evaluation import (
    MOVING_MPS,
    PairScore,
    RealEvaluation,
    RealMetrics,
    RealPredictor,
    SelfLossMeter,
    as_eval_pair,
    evaluate_real,
    label_check,
    motion_subsets,
    on_real_pairs,
    real_baseline_predictor,
    real_model_predictor,
    score_real,
)
from trainer.realradar.finetune import FinetuneConfig, FinetuneResult, finetune, validation_loss
from trainer.realradar.objective import RealBatch, RealObjective, real_batch
from trainer.realradar.pairs import RealPair, pair_dict, parse_pair, read_pair, read_pairs

__all__ = [
    "MOVING_MPS",
    "FinetuneConfig",
    "FinetuneResult",
    "PairScore",
    "RealBatch",
    "RealEvaluation",
    "RealMetrics",
    "RealObjective",
    "RealPair",
    "RealPairError",
    "RealPairNotFoundError",
    "RealPredictor",
    "SelfLossMeter",
    "as_eval_pair",
    "evaluate_real",
    "finetune",
    "label_check",
    "motion_subsets",
    "on_real_pairs",
    "pair_dict",
    "parse_pair",
    "read_pair",
    "read_pairs",
    "real_baseline_predictor",
    "real_batch",
    "real_model_predictor",
    "score_real",
    "validation_loss",
]
