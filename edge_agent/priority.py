"""Lowering one thread's CPU priority: the vehicle's background work (labelling, local training)
runs niced while recording, uploading and inference keep theirs."""

from __future__ import annotations

import os
import threading


def lower_thread_priority(increment: int) -> bool:
    """Add ``increment`` to the calling thread's niceness (Linux: per thread); False if unable."""
    if increment <= 0:
        return False
    try:
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid) + increment)
    except (AttributeError, OSError):
        return False
    return True
