"""The vehicle labels its own spooled logs (issue 18): shards beside the logs, for local training.

:class:`SpoolLabeller` (one log per step, idle only, niced and thread-bounded by its daemon,
resumable) writes ``labels/<log>.labels.npz`` and ``labels/<log>.json`` in the spool;
:func:`labelled_logs` lists the shards in place (what local training reads), and
:func:`labelling_counts` how many logs are labelled, pending and failed. Imports no torch.
"""

from edge_agent.labelling.labeller import LabellingResult, RecordingStartedError, SpoolLabeller
from edge_agent.labelling.records import (
    LabelledLog,
    LabellingCounts,
    LabelStatus,
    LogLabels,
    LogLabelState,
    labelled_logs,
    labelling_counts,
    read_label_state,
    spool_labels,
)

__all__ = [
    "LabelStatus",
    "LabelledLog",
    "LabellingCounts",
    "LabellingResult",
    "LogLabelState",
    "LogLabels",
    "RecordingStartedError",
    "SpoolLabeller",
    "labelled_logs",
    "labelling_counts",
    "read_label_state",
    "spool_labels",
]
