"""What the fuzz tests share: :func:`bounded`, a case that may not hang."""

from __future__ import annotations

import contextlib
import signal
import time
from collections.abc import Iterator
from typing import Any


@contextlib.contextmanager
def bounded(what: Any, timeout_s: float) -> Iterator[None]:
    """No hang: ``TimeoutError`` (SIGALRM) after ``timeout_s`` s; a case that ends in time but took longer fails too."""

    def _hang(signum, frame):
        raise TimeoutError(f"hang: {what!r}")

    old = signal.signal(signal.SIGALRM, _hang)
    signal.setitimer(signal.ITIMER_REAL, timeout_s)
    t0 = time.perf_counter()
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    assert time.perf_counter() - t0 < timeout_s
