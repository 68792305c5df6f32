"""How many torch threads a command gives the tracker: one rule for `statrack fly`, `eval`,
`replay` and `bench`, in a module without torch so that the CLI can state it without importing it.

All cores but one. The int8 network gains ~10% from a second thread on two cores, but beside any
other busy process (the simulator, the recorder and the link in a flight; another engineer's job
on a shared machine) a second thread's OpenMP barriers wait on whichever core that process
holds: on a loaded two-core machine the mission's frame rate fell from 5-10 to 0.5-2 per second,
and `statrack eval` ran about ten times slower with two threads than with one (2026-12-17).
"""

from __future__ import annotations

import logging
import os

log = logging.getLogger(__name__)


def default_threads(cpu_count: int | None = None) -> int:
    """The default torch thread count on a machine with `cpu_count` cores (this one's if None):
    one less than the cores, at least 1."""
    if cpu_count is None:
        cpu_count = os.cpu_count()
    return max(1, (cpu_count or 1) - 1)


def check_threads(threads: int) -> int:
    """`threads` if it is a usable count; ValueError otherwise (0 would mean torch's own default,
    every core, which is what the rule exists to avoid)."""
    if threads < 1:
        raise ValueError(f"--threads must be at least 1, got {threads}")
    return threads


def threads_per_worker(threads: int, workers: int) -> int:
    """Each of `workers` processes' share of `threads` torch threads, at least one each: the
    command's thread budget is for all its tracker processes together."""
    return max(1, check_threads(threads) // max(1, workers))


def set_torch_threads(threads: int) -> int:
    """Set this process's torch intra-op threads and return the count. Call it before the
    tracker is built, so that building (the int8 path's fitting, torch.compile) and every timed
    frame run with the count the report records."""
    import torch

    torch.set_num_threads(check_threads(threads))
    log.debug("torch threads: %d", threads)
    return threads
