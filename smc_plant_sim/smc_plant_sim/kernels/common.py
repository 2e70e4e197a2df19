"""The numba options of every kernel of the project, and the scalar helpers they share.

Two kinds of kernel:

* ``@njit(**JIT)``: the default;
* ``@borrowed`` (or ``@borrowed(parallel=True)``): a kernel that takes arrays and creates none. Its arrays are
  borrowed for the call, so it is compiled without numba's runtime (reference counting). With the runtime on,
  numba adds an atomic increment and decrement of a reference count for each array a function is given or binds,
  and its pruning pass leaves them in place across branches and calls: on the closed loops' several kernel calls a
  period that is a large share of the run time (docs/timing.md). A kernel that allocates an array does not
  compile without the runtime, so the decorator cannot be put on a wrong kernel silently.

The switch is numba's private ``_nrt`` option; :func:`borrowed` is the one place that names it
(tests/test_kernels.py fails if a numba upgrade stops accepting it).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from numba import njit

__all__ = ["JIT", "NO_RUNTIME", "borrowed", "clip", "sign"]

JIT: dict[str, Any] = {"cache": True, "nogil": True, "error_model": "numpy"}
"""numba options of every kernel of the project: cached on disk; no fastmath (the rounding of plain Python, so that
NUMBA_DISABLE_JIT=1 gives the same numbers)."""
NO_RUNTIME: dict[str, Any] = {"_nrt": False}
"""numba's private option that compiles a kernel without its runtime (reference counting): :func:`borrowed`."""


def borrowed(fn: Callable[..., Any] | None = None, /, **options: Any) -> Any:
    """``njit`` with :data:`JIT`, without numba's runtime (module docstring), and any further numba ``options``
    (``parallel=True``): ``@borrowed`` or ``@borrowed(parallel=True)``."""
    decorate = njit(**{**JIT, **NO_RUNTIME, **options})
    return decorate if fn is None else decorate(fn)


@njit(**JIT)
def sign(x: float) -> float:
    """sign(x) with sign(0) = 0."""
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@njit(**JIT)
def clip(x: float, lo: float, hi: float) -> float:
    """min(max(x, lo), hi)."""
    m = lo if x < lo else x
    return hi if m > hi else m
