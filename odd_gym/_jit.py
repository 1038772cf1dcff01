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

_NUMBA: Any = None
_LOADED = False


def _numba() -> Any:
    """numba, imported on first need (the robot runtime imports this module without loading it), or None."""
    global _NUMBA, _LOADED
    if not _LOADED:
        _LOADED = True
        if os.environ.get("ODD_GYM_NO_JIT", "") not in ("1", "true", "yes"):
            try:  # numba is part of the sim extra; the robot install may lack it
                import numba  # noqa: PLC0415 (numba is optional: without it the kernels run interpreted)
            except ImportError:  # pragma: no cover - exercised by the robot install
                numba = None
            _NUMBA = numba
    return _NUMBA


def __getattr__(name: str) -> Any:
    if name == "ENABLED":  # True when the kernels run compiled (imports numba to find out)
        return _numba() is not None
    raise AttributeError(name)


def kernel(fn: F) -> F:
    """Compile ``fn`` with ``numba.njit(cache=True, nogil=True)`` when available, else return it as is."""
    nb = _numba()
    if nb is None:
        return fn
    return nb.njit(cache=True, nogil=True)(fn)  # type: ignore[no-any-return]


def compile_in_place(namespace: dict[str, Any], names: list[str]) -> None:
    """Replace the plain functions ``names`` of a module's ``namespace`` (its ``globals()``) by their compiled
    kernels, in place, when numba is available. For laws a light module defines plain and compiles on first use
    (:mod:`policies.pid`: the robot runtime imports it without numba): since a kernel looks the kernels it calls up in
    its module's globals when it first compiles, every name is replaced before any is called."""
    if _numba() is None:
        return
    for name in names:
        namespace[name] = kernel(namespace[name])
