"""Publish a trained checkpoint: sign its manifest, store it write-once, register and gate it.

Order, so a crash at any point leaves nothing half-published that an edge could fetch: the
weights are stored, then the signed manifest (``models/{name}/{version}/...``, DESIGN §3), then
the version is registered as a ``candidate``; the gate then promotes it or rejects it, and a
promotion issues a signed release record with the model's next sequence number (what the model
servers hand out, :mod:`trainer.publishing.release`). A rejected version's objects stay in the
store for inspection; nothing serves them.

Publishing is idempotent: the same weights under the same name give back the version already
published (a scheduled run with nothing new), a publish that crashed after storing its manifest
but before the catalog finishes with that stored manifest when run again with the same version,
and a version name is never reused for other weights (the store and the catalog both refuse).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from safetensors.torch import save as save_tensors

from shared.catalog import Catalog, ReleaseRecord
from shared.catalog.errors import CatalogNotFoundError
from shared.catalog.records import ModelRecord, ModelState
from shared.ids import model_version, sha256_bytes
from shared.releases import ModelManifest, WeightsInfo, sign_manifest, utc_stamp
from shared.store import ObjectStore, model_key, model_manifest_key
from trainer.publishing.errors import ModelGateError, PublishConflictError
from trainer.publishing.gate import GateDecision, GateRule, decide
from trainer.publishing.release import ensure_release
from trainer.training import Checkpoint, load_model


@dataclass(frozen=True)
class PublishResult:
    """What a publish did: the signed manifest, the catalog row, the gate's verdict.

    ``created`` is False when these weights were already published under this name (then
    ``decision`` is None: the earlier verdict stands, see ``record.state``). ``release`` is the
    latest release record of the name afterwards (None when nothing is promoted).
    """

    manifest: ModelManifest
    record: ModelRecord
    decision: GateDecision | None
    created: bool
    release: ReleaseRecord | None = None


def json_safe(value: Any) -> Any:
    """``value`` with non-finite floats as None, tuples as lists, other leaves as strings."""
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, bool | int | str):
        return value
    return str(value)


def default_version(now_s: float, sha256: str) -> str:
    """``YYYYMMDDTHHMMSS-<8 hex of the weights' sha256>``: sortable and tied to the weights."""
    stamp = datetime.fromtimestamp(now_s, UTC).strftime("%Y%m%dT%H%M%S")
    return model_version(f"{stamp}-{sha256[:8]}")


def training_summary(ckpt: Checkpoint, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The manifest's ``training`` record: checkpoint, step, supervision, data summary."""
    manifest = ckpt.manifest
    train_config = manifest.get("train_config") or {}
    summary = {
        "checkpoint": ckpt.path.name,
        "step": ckpt.step,
        "val_loss": manifest.get("val_loss"),
        "supervision": train_config.get("supervision"),
        "code_version": manifest.get("code_version"),
        "data": manifest.get("data", {}),
        **(extra or {}),
    }
    return dict(json_safe(summary))


def publish(
    run: Path,
    *,
    name: str,
    private_key: bytes,
    store: ObjectStore,
    catalog: Catalog,
    metrics: Mapping[str, Any],
    rule: GateRule | None = None,
    version: str | None = None,
    checkpoint: str = "best",
    training: Mapping[str, Any] | None = None,
    ttl_s: float | None = None,
    now: Callable[[], float] = time.time,
    baseline_metrics: Mapping[str, Any] | None = None,
) -> PublishResult:
    """Sign, store, register and gate checkpoint ``checkpoint`` of run folder ``run``.

    Args:
        run: a training run folder (or a checkpoint manifest path).
        name: the model's name (one line of models, e.g. ``radar-flow``).
        private_key: the 32-byte ed25519 signing key.
        store: where ``model.safetensors`` and ``manifest.json`` go.
        catalog: where the version is registered and promoted or rejected.
        metrics: the candidate's evaluation figures (the gate reads ``rule.metric``).
        rule: the gate (default: EPE must not regress).
        version: the version name; default :func:`default_version`.
        checkpoint: which checkpoint of the run (``best`` or ``last``).
        training: more fields for the manifest's ``training`` record (e.g. ``eval_data``).
        ttl_s: the release record expires this long after it is issued (default: never).
        now: the clock, epoch seconds.
        baseline_metrics: figures of the latest promoted model that the caller measured
            itself, like for like with ``metrics`` (they replace the ones the catalog recorded
            for it when the gate judges; the catalog's record is unchanged).

    Raises:
        ModelGateError: the gate refused the candidate (it is recorded as ``rejected``).
        ObjectExistsError, ModelConflictError: ``version`` is taken by other weights.
    """
    rule = rule or GateRule()
    model, ckpt = load_model(run, checkpoint)  # checks sha256s and that the weights fit
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    weights = save_tensors(state)
    sha = sha256_bytes(weights)
    earlier = [r for r in catalog.list_models(name) if r.sha256 == sha]
    if earlier and version in (None, earlier[-1].version):
        done = _already(store, earlier[-1])  # a crash may have come before its release
        release = ensure_release(catalog, store, name, private_key, ttl_s=ttl_s, now=now)
        return PublishResult(done.manifest, done.record, None, False, release)
    version = model_version(version or default_version(now(), sha))
    key, manifest_key = model_key(name, version), model_manifest_key(name, version)
    manifest = _stored(store, manifest_key, sha)  # a publish that crashed before the catalog
    if manifest is None:
        manifest = sign_manifest(
            ModelManifest(
                name=name,
                version=version,
                weights=WeightsInfo(sha256=sha, size=len(weights)),
                model_config=ckpt.model_config.to_dict(),
                training=training_summary(ckpt, training),
                metrics=dict(json_safe(metrics)),
                created_at=utc_stamp(now()),
            ),
            private_key,
        )
    store.put_bytes(key, weights, sha256=sha)
    store.put_bytes(manifest_key, manifest.to_json(), content_type="application/json")
    clean_metrics = dict(manifest.metrics)
    catalog.add_model(name, version, sha, key, clean_metrics, manifest.to_dict())
    latest = catalog.latest_promoted(name)
    if latest is not None and baseline_metrics:
        latest = replace(latest, metrics={**latest.metrics, **baseline_metrics})
    decision = decide(rule, clean_metrics, latest)
    if not decision.passed:
        catalog.set_model_state(name, version, ModelState.REJECTED)
        raise ModelGateError(f"model {name} {version} rejected by the gate: {decision.reason}")
    record = catalog.promote_model(name, version)
    release = ensure_release(catalog, store, name, private_key, ttl_s=ttl_s, now=now)
    return PublishResult(manifest, record, decision, created=True, release=release)


def _stored(store: ObjectStore, key: str, sha256: str) -> ModelManifest | None:
    """The manifest already stored under ``key`` for these weights (None: nothing stored).

    Raises:
        PublishConflictError: the key holds the manifest of other weights.
    """
    if not store.exists(key):
        return None
    manifest = ModelManifest.from_json(store.get_bytes(key), f"stored manifest {key}")
    if manifest.weights.sha256 != sha256:
        raise PublishConflictError(
            f"{key} is the manifest of weights {manifest.weights.sha256[:12]}, not {sha256[:12]}: "
            "choose another version"
        )
    return manifest


def _already(store: ObjectStore, record: ModelRecord) -> PublishResult:
    """The earlier publish of the same weights; a rejected one is refused again."""
    manifest = ModelManifest.from_json(
        store.get_bytes(model_manifest_key(record.name, record.version)),
        f"stored manifest of {record.name} {record.version}",
    )
    if record.state == ModelState.REJECTED:
        raise ModelGateError(
            f"model {record.name}: these weights were published as {record.version} and "
            "rejected by the gate"
        )
    return PublishResult(manifest, record, None, created=False)


@dataclass(frozen=True)
class RollbackResult:
    """The rolled-back version and the release record that now tells vehicles what to run
    (None when no promoted version is left)."""

    record: ModelRecord
    release: ReleaseRecord | None


def rollback(
    catalog: Catalog,
    name: str,
    version: str | None = None,
    *,
    store: ObjectStore,
    private_key: bytes,
    ttl_s: float | None = None,
    now: Callable[[], float] = time.time,
) -> RollbackResult:
    """Roll back ``version`` (default: the latest promoted); the one promoted before it is
    served again, under a new release record (a higher sequence than the withdrawn one's, so
    vehicles accept going back)."""
    if version is None:
        latest = catalog.latest_promoted(name)
        if latest is None:
            raise CatalogNotFoundError(f"model {name} has no promoted version to roll back")
        version = latest.version
    record = catalog.set_model_state(name, version, ModelState.ROLLED_BACK)
    release = ensure_release(catalog, store, name, private_key, ttl_s=ttl_s, now=now)
    return RollbackResult(record, release)
