"""CPU time for the tests that bound the work a run does.

A test that says "this input no longer takes minutes" must not fail because the machine
is busy: wall time grows with the load (a 2-core machine at load 14 stretched a 15 s run
past 120 s), CPU time does not. :func:`cpu_seconds` counts this process and its waited-for
children (the cut's worker processes, a CLI subprocess), user and system.
"""
from __future__ import annotations

import resource


def cpu_seconds() -> float:
    """User + system CPU seconds of this process and of its children that have ended."""
    total = 0.0
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        r = resource.getrusage(who)
        total += r.ru_utime + r.ru_stime
    return total
