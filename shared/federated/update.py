"""A vehicle's weights for a round: parsed from safetensors bytes and checked against the base.

Ingest runs :func:`check_update` on arrival and the trainer runs it again before aggregating
(defence in depth: an object in the store is trusted no more than the request that brought it).
An update is the vehicle's whole state dict, not a delta; it must have exactly the base's tensor
names, shapes and dtypes, only finite values, and lie within ``max_delta_norm`` (the L2 norm over
all tensors of ``update - base``) of the base, so one vehicle cannot drag the average anywhere.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from safetensors import SafetensorError
from safetensors.numpy import load, save

from shared.federated.errors import UpdateRejectedError


@dataclass(frozen=True)
class UpdateStats:
    """What :func:`check_update` measured: the L2 norm of the delta and the parameter count."""

    delta_norm: float
    n_params: int


def load_update(data: bytes, what: str = "update") -> dict[str, np.ndarray]:
    """The tensors of safetensors ``data``; UpdateRejectedError for anything else."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise UpdateRejectedError(f"{what}: expected bytes, got {type(data).__name__}")
    try:
        tensors = load(bytes(data))
    except (SafetensorError, ValueError, TypeError, OverflowError) as err:
        raise UpdateRejectedError(f"{what}: not a valid safetensors file: {err}") from err
    if not tensors:
        raise UpdateRejectedError(f"{what}: the safetensors file holds no tensors")
    return tensors


def dump_update(tensors: Mapping[str, np.ndarray]) -> bytes:
    """``tensors`` as safetensors bytes (contiguous copies; the inverse of :func:`load_update`)."""
    return save({name: np.ascontiguousarray(value) for name, value in tensors.items()})


def check_update(
    base: Mapping[str, np.ndarray],
    update: Mapping[str, np.ndarray],
    max_delta_norm: float,
    what: str = "update",
) -> UpdateStats:
    """Check ``update`` against ``base``; its delta norm and parameter count.

    Raises:
        UpdateRejectedError: other tensor names, a shape or dtype that differs, a NaN or
            infinity, or a delta norm above ``max_delta_norm`` — naming the tensor.
    """
    missing, extra = sorted(set(base) - set(update)), sorted(set(update) - set(base))
    if missing or extra:
        raise UpdateRejectedError(
            f"{what}: tensor names differ from the base: missing {missing[:8]}, "
            f"unexpected {extra[:8]}"
        )
    squared = 0.0
    n_params = 0
    for name in sorted(base):
        ref, new = np.asarray(base[name]), np.asarray(update[name])
        if new.shape != ref.shape:
            raise UpdateRejectedError(
                f"{what}: tensor {name!r} has shape {new.shape}, the base has {ref.shape}"
            )
        if new.dtype != ref.dtype:
            raise UpdateRejectedError(
                f"{what}: tensor {name!r} has dtype {new.dtype}, the base has {ref.dtype}"
            )
        if new.dtype.kind == "f" and not np.all(np.isfinite(new)):
            bad = int(np.count_nonzero(~np.isfinite(new)))
            raise UpdateRejectedError(f"{what}: tensor {name!r} has {bad} NaN or infinite values")
        delta = new.astype(np.float64) - ref.astype(np.float64)
        squared += float(np.sum(delta * delta))
        n_params += int(new.size)
    norm = math.sqrt(squared)
    if not math.isfinite(norm) or norm > max_delta_norm:
        raise UpdateRejectedError(
            f"{what}: the weights are {norm:.6g} (L2) from the base, over the round's "
            f"max_delta_norm {max_delta_norm:g}"
        )
    return UpdateStats(delta_norm=norm, n_params=n_params)
