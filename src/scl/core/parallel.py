"""How many worker processes a job really gets."""

from __future__ import annotations

import os
import sys


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def worker_count(requested: int, tasks: int, *, quiet: bool = False) -> int:
    """``requested`` workers, capped at the number of ``tasks`` and at the CPUs: more processes
    than either would only wait (and a thousand of them exhaust the machine's semaphores). Says
    so on stderr when it caps, unless ``quiet``."""
    cpus = available_cpus()
    count = max(1, min(requested, tasks, cpus))
    if count < requested and not quiet:
        print(
            f"note: --workers {requested} capped to {count} ({tasks} task(s), {cpus} CPU(s))",
            file=sys.stderr,
        )
    return count
