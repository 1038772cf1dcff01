"""What the fuzz tests share: :func:`bounded`, a case that may not hang."""

from __future__ import annotations

import contextlib
import signal
import time
from collections.abc import Iterator
from typing import Any

#: A blocked case (waiting, using no CPU) is stopped after this many times its CPU budget of wall clock: far
#: beyond any stall of a loaded machine, so no case fails because the machine was slow.
WALL_FACTOR = 10.0


@contextlib.contextmanager
def bounded(what: Any, timeout_s: float) -> Iterator[None]:
    """No hang: ``TimeoutError`` once the case has used ``timeout_s`` s of this process's CPU time (a loop that does
    not end; SIGPROF), or after ``WALL_FACTOR`` x ``timeout_s`` s of wall clock (a case blocked on a wait; SIGALRM).
    The budget is CPU time, not wall clock, so a machine that stalls the process (another tenant, a loaded CI
    runner) does not fail a case that ends: a case that ends in time but used more CPU than its budget fails too."""

    def _hang(signum, frame):
        kind = "CPU" if signum == signal.SIGPROF else "wall-clock"
        raise TimeoutError(f"hang ({kind} budget): {what!r}")

    old = {s: signal.signal(s, _hang) for s in (signal.SIGPROF, signal.SIGALRM)}
    signal.setitimer(signal.ITIMER_PROF, timeout_s)
    signal.setitimer(signal.ITIMER_REAL, WALL_FACTOR * timeout_s)
    t0 = time.process_time()
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.setitimer(signal.ITIMER_REAL, 0)
        for s, h in old.items():
            signal.signal(s, h)
    assert time.process_time() - t0 < timeout_s
