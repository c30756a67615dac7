"""Joining the ``torchrun`` process group, and leaving it before the interpreter exits.

A process that exits with its gloo group still alive can abort (SIGABRT, "terminate called
without an active exception"): the group's worker threads are torn down during interpreter
finalization. So whoever joins registers the leave with :mod:`atexit`, which runs while the
interpreter is still whole, whatever path the command leaves by. Under gloo the ranks first
meet at a bounded barrier, so none closes its connections while a peer's last collective (rank
0's result broadcast) is still being torn down; a peer that is gone already costs the timeout
and the leave goes on.
"""

from __future__ import annotations

import atexit
import contextlib
from datetime import timedelta

import torch.distributed as dist

LEAVE_BARRIER_TIMEOUT = timedelta(seconds=30)


def join_process_group(use_cuda: bool) -> bool:
    """Join the group ``torchrun`` describes (NCCL on CUDA, else gloo) unless joined already;
    return whether this process runs under ``torchrun``."""
    if not dist.is_torchelastic_launched():
        return False
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if use_cuda else "gloo")
        atexit.register(leave_process_group)
    return True


def leave_process_group() -> None:
    """Destroy the default group if it is still there (a no-op otherwise)."""
    if not dist.is_initialized():
        return
    if dist.get_backend() == "gloo" and dist.get_world_size() > 1:
        with contextlib.suppress(RuntimeError):  # a peer left or died first: nobody to wait for
            dist.monitored_barrier(timeout=LEAVE_BARRIER_TIMEOUT)
    dist.destroy_process_group()
