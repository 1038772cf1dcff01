"""Optional JIT compilation of the plant's numeric kernels (numba), with a pure-Python fallback.

The motor model, the speed loop and the sensor models are written once, as plain Python functions over
numpy arrays (loops over robots and motors, float arithmetic only). :func:`kernel` compiles them with numba
when it is installed (``nopython``, no fast-math: IEEE double arithmetic in source order, so results are the
same numbers the interpreter gives) and returns the function unchanged otherwise. The robot runtime therefore
runs the very same speed-loop code with or without numba.

``ODD_GYM_NO_JIT=1`` in the environment turns compilation off (the tests use it to check both routes agree).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

try:  # numba is part of the sim extra; the robot install may lack it
    import numba as _numba
except ImportError:  # pragma: no cover - exercised by the robot install
    _numba = None

#: True when the kernels run compiled.
ENABLED: bool = _numba is not None and os.environ.get("ODD_GYM_NO_JIT", "") not in ("1", "true", "yes")


def kernel(fn: F) -> F:
    """Compile ``fn`` with ``numba.njit(cache=True, nogil=True)`` when available, else return it as is."""
    if not ENABLED:
        return fn
    return _numba.njit(cache=True, nogil=True)(fn)  # type: ignore[union-attr]
