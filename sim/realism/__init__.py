"""How real the simulated radar looks: per-quantity distances between frame sets (``visc sim
realism``).

Read frames with :func:`read_mcap_frames` (simulated logs), :func:`from_pairs` (frame pairs such
as raflow-demo's, read by the caller) or :func:`read_tj4d_frames` (TJ4DRadSet binaries), then
:func:`compare` them: 1-D Wasserstein and KS per quantity (:data:`QUANTITIES`), printed by
:func:`table`, drawn by :func:`realism_figure`.
"""

from sim.realism.distances import ks_statistic, nearest_distances, wasserstein_1d
from sim.realism.errors import RealismInputError, RealismNotFoundError
from sim.realism.figure import realism_figure
from sim.realism.frames import (
    FrameLimits,
    FrameSet,
    checked_files,
    from_pairs,
    from_sequences,
    read_mcap_frames,
    read_tj4d_frames,
)
from sim.realism.quantities import QUANTITIES, Quantity, samples
from sim.realism.report import (
    SCHEMA_VERSION,
    Comparison,
    QuantityDistance,
    RealismReport,
    SetSummary,
    compare,
    table,
)

__all__ = [
    "QUANTITIES",
    "SCHEMA_VERSION",
    "Comparison",
    "FrameLimits",
    "FrameSet",
    "Quantity",
    "QuantityDistance",
    "RealismInputError",
    "RealismNotFoundError",
    "RealismReport",
    "SetSummary",
    "checked_files",
    "compare",
    "from_pairs",
    "from_sequences",
    "ks_statistic",
    "nearest_distances",
    "read_mcap_frames",
    "read_tj4d_frames",
    "realism_figure",
    "samples",
    "table",
    "wasserstein_1d",
]
