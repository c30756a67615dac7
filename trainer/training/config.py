"""The training run's configuration: one frozen pydantic model, parsed once at the entry point."""

from __future__ import annotations

from typing import Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, model_validator

from radarflow.data import DynLabels
from radarflow.model import ModelConfig, with_inference
from trainer.data import BUCKETS, Supervision
from trainer.training.stopping import EarlyStopping

SCHEMA_VERSION = 1
# Early stopping's defaults, chosen on the validation curves of training drives only
# (docs/training.md, "Choosing the early-stopping defaults").
PATIENCE = 4
MIN_DELTA = 0.01
MIN_STEPS = 200
MAX_STEPS = 2000
# The inference setting a new run's model is built under (``visc train flow --inference``):
# its manifest carries it, so every scorer of the run uses it. Chosen on validation drives only
# (BENCHMARKS, "Radar flow training at its defaults").
INFERENCE = "refined"
Device = Literal["auto", "cpu", "cuda"]
DEVICES: tuple[str, ...] = get_args(Device)  # the --device choices of the training commands
# Fields a resumed run may change; every other field must equal the checkpoint's.
RESUMABLE_CHANGES = frozenset(
    {"steps", "epochs", "device", "log_every", "resume"}
    | {"patience", "min_delta", "min_steps", "max_steps", "max_minutes", "drop_steps"}
)
# ``visc train flow``'s drop phase under early stopping (issue 17; ``--no-lr-drop`` turns it
# off): when the first phase stops, 300 steps from its best at a tenth of the rate, L_dyn on the
# radar-tracked movers only (``visc`` supervision; the oracle's labels are the truth and stay).
# Chosen on the validation drive arterial-car s104 only (BENCHMARKS, "Radar scene flow on the
# realistic radar"). TrainConfig's own defaults stay off (a manifest without them: no drop).
LR_DROP = 0.1
DROP_STEPS = 300
DROP_DYN_LABELS: DynLabels = "tracked"
# Opt-in fields (issue 17): a manifest names them only when they are not their default, so the
# manifests of runs that do not use them keep their bytes.
OPT_IN = {"dyn_labels": "all", "lr_drop": None, "drop_steps": None, "drop_dyn_labels": None}


class TrainConfig(BaseModel):
    """Everything that decides a training run (the model and loss configs travel beside it).

    Attributes:
        data: folder of ``<vehicle>/<log>.mcap`` logs with their side files.
        supervision: ``visc`` (label shards), ``self``, ``depth`` or ``oracle``.
        out: run folder: checkpoints ``last.*`` and ``best.*``.
        steps: a fixed budget of optimiser steps (early stopping off).
        epochs: a fixed budget of passes over the training pairs when ``steps`` is None.
        patience: with neither budget, stop after this many validations in a row without an
            improvement of ``min_delta`` (:class:`~trainer.training.stopping.EarlyStopping`).
        min_delta: relative fall of the validation loss that counts as an improvement.
        min_steps: early stopping never stops before this many steps.
        max_steps: early stopping's cap in steps.
        max_minutes: early stopping's optional cap in wall-clock minutes (not reproducible).
        batch_size: pairs per step and process.
        lr: Adam learning rate.
        weight_decay: Adam weight decay.
        grad_clip: gradient-norm clip (0: none).
        seed: model initialisation, shuffling and the log split.
        val_fraction: share of logs held out for validation (whole logs).
        val_every: steps between validations (None: once per epoch).
        max_points: points kept per cloud (the radar lists them by SNR).
        log_every: steps between progress lines.
        device: ``auto`` (CUDA when present), ``cpu`` or ``cuda``.
        resume: continue the run in ``out`` from its ``last`` checkpoint.
        dyn_labels: L_dyn's targets (``visc`` supervision): ``all`` (the shards'), ``tracked``
            (only the radar-tracked movers': :func:`radarflow.data.with_dyn_labels`), in
            training and validation alike.
        lr_drop: with early stopping, when patience ends the run, go on once from the ``best``
            checkpoint (its weights and Adam state) at its learning rate times ``lr_drop`` until
            patience ends it again (or the cap); None: stop at once.
        drop_steps: with ``lr_drop``, the phase after the drop is a fixed budget of this many
            steps instead (neither patience nor the cap ends it), and the drop is made when
            patience or the cap ends the first phase; ``best`` is then the lowest validation
            of the phase after the drop (its losses are under ``drop_dyn_labels``). None: the
            drop phase runs until patience or the cap.
        drop_dyn_labels: with ``drop_steps``, L_dyn's targets after the drop (training and
            validation), as ``dyn_labels``; None: ``dyn_labels``'.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    schema_version: int = SCHEMA_VERSION
    data: str
    supervision: Supervision
    out: str
    steps: int | None = Field(None, ge=1)
    epochs: int | None = Field(None, ge=1)
    patience: int = Field(PATIENCE, ge=1)
    min_delta: float = Field(MIN_DELTA, ge=0, lt=1)
    min_steps: int = Field(MIN_STEPS, ge=0)
    max_steps: int = Field(MAX_STEPS, ge=1)
    max_minutes: float | None = Field(None, gt=0)
    batch_size: int = Field(8, ge=1)
    lr: float = Field(1e-3, gt=0)
    weight_decay: float = Field(0.0, ge=0)
    grad_clip: float = Field(10.0, ge=0)
    seed: int = 0
    val_fraction: float = Field(0.2, ge=0, lt=1)
    val_every: int | None = Field(None, ge=1)
    max_points: int = Field(BUCKETS[-1], ge=8)
    log_every: int = Field(10, ge=1)
    device: Device = "auto"
    resume: bool = False
    dyn_labels: DynLabels = "all"
    lr_drop: float | None = Field(None, gt=0, lt=1)
    drop_steps: int | None = Field(None, ge=1)
    drop_dyn_labels: DynLabels | None = None

    @model_validator(mode="after")
    def _version(self) -> TrainConfig:
        if self.schema_version != SCHEMA_VERSION:
            raise ValueError(f"schema_version {self.schema_version} is not {SCHEMA_VERSION}")
        if self.min_steps > self.max_steps:
            raise ValueError(f"min_steps {self.min_steps} exceeds max_steps {self.max_steps}")
        if self.lr_drop is not None and (self.steps is not None or self.epochs is not None):
            raise ValueError("lr_drop applies to early stopping, not beside steps/epochs")
        if self.drop_steps is not None and self.lr_drop is None:
            raise ValueError("drop_steps needs lr_drop")
        if self.drop_dyn_labels is not None and self.drop_steps is None:
            raise ValueError("drop_dyn_labels needs drop_steps")
        return self

    @property
    def labels_after_drop(self) -> DynLabels:
        """L_dyn's targets after the lr drop."""
        return self.dyn_labels if self.drop_dyn_labels is None else self.drop_dyn_labels

    def manifest_dump(self) -> dict[str, object]:
        """The fields as a manifest stores them (:data:`OPT_IN` fields only when set)."""
        dump = self.model_dump(mode="json")
        return {k: v for k, v in dump.items() if k not in OPT_IN or v != OPT_IN[k]}

    def early_stopping(self) -> EarlyStopping | None:
        """The early-stopping rule, or None when ``steps`` or ``epochs`` fixes the budget."""
        if self.steps is not None or self.epochs is not None:
            return None
        return EarlyStopping(self.patience, self.min_delta, self.min_steps, self.max_steps)

    def differences(self, other: TrainConfig) -> list[str]:
        """Fields (other than :data:`RESUMABLE_CHANGES`) where ``other`` differs."""
        a, b = self.model_dump(), other.model_dump()
        return sorted(k for k in a if k not in RESUMABLE_CHANGES and a[k] != b[k])


def model_config_for(inference: str | None = None) -> ModelConfig:
    """The default model under ``inference`` (one of ``radarflow.model.INFERENCES``; None:
    :data:`INFERENCE`), as ``visc train flow`` builds a new run's; an unknown name raises
    ``ModelConfigError``."""
    return with_inference(ModelConfig(), INFERENCE if inference is None else inference)
