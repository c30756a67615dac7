"""The ground-truth side files of a simulated log, a contract between the simulator (writer,
:mod:`sim`) and evaluation (readers in the labeler and the trainer), so that readers need not
import the simulator.

``<log>.gt.npz`` and ``<log>.depth.npz`` (every key is listed in docs/simulator.md):
:func:`write_npz` (deterministic bytes, atomic), :func:`load_truth` (checked, a
:class:`DriveTruth`) and :func:`load_depth`; :class:`TruthError` and
:class:`TruthNotFoundError` on anything wrong.
"""

from shared.truth.errors import TruthError, TruthNotFoundError
from shared.truth.io import REQUIRED, SCHEMA_VERSION, DriveTruth, load_depth, load_truth, write_npz

__all__ = [
    "REQUIRED",
    "SCHEMA_VERSION",
    "DriveTruth",
    "TruthError",
    "TruthNotFoundError",
    "load_depth",
    "load_truth",
    "write_npz",
]
