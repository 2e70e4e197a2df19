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

import hashlib
import importlib.util
import inspect
import types
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from numba import njit

__all__ = ["JIT", "NO_RUNTIME", "borrowed", "clip", "compose", "sign", "source_hash"]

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


def compose(template: Callable[..., Any], names: Mapping[str, Any], stamp: str, **options: Any) -> Any:
    """``template`` compiled with ``names`` (kernels, integer constants) as its globals: a kernel that calls kernels
    chosen at run time (a plugin's plant step and law step in the closed loop) with their code compiled in, as a
    kernel calling module-level kernels is. ``options`` as :func:`borrowed`'s (``parallel=True``).

    numba resolves a kernel's globals when it compiles it and freezes them into its machine code; its disk cache
    keys a kernel by its qualified name and source file only, so each composition gets the name
    ``<template>__<stamp>``: ``stamp`` names the kernels composed and a hash of their sources
    (:func:`source_hash`), and an edit of any of them compiles anew instead of loading stale machine code. (A
    closure over the kernels would not cache: numba keys a closure by its cells' pickles, and a kernel's pickle
    carries a random id.)"""
    fn = types.FunctionType(template.__code__, {**template.__globals__, **names}, template.__name__,
                            template.__defaults__, template.__closure__)
    fn.__qualname__ = f"{template.__qualname__}__{stamp}"
    fn.__module__ = template.__module__
    fn.__doc__ = template.__doc__
    return borrowed(fn, **options)


def source_hash(*kernels: Any) -> str:
    """A short hash of the sources the ``kernels`` (numba dispatchers or functions) come from: every ``.py`` file
    of the top-level package each is defined in (its own file for a module outside a package), so that an edit of
    a helper in another file of a plugin counts too."""
    digest = hashlib.sha1()
    for kernel in kernels:
        fn = getattr(kernel, "py_func", kernel)
        digest.update(getattr(fn, "__qualname__", "").encode())
        for path in _sources(fn):
            digest.update(path.encode())
            try:
                digest.update(open(path, "rb").read())  # noqa: SIM115 (read at once)
            except OSError:
                continue
    return digest.hexdigest()[:12]


def _sources(fn: Any) -> list[str]:
    try:
        own = inspect.getfile(fn)
    except TypeError:
        return []
    spec = importlib.util.find_spec(str(getattr(fn, "__module__", "")).partition(".")[0] or "_")
    roots = list(spec.submodule_search_locations or ()) if spec is not None else []
    return sorted(str(p) for root in roots for p in Path(root).rglob("*.py")) if roots else [own]


@njit(**JIT)
def sign(x: float) -> float:
    """sign(x) with sign(0) = 0."""
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@njit(**JIT)
def clip(x: float, lo: float, hi: float) -> float:
    """min(max(x, lo), hi)."""
    m = lo if x < lo else x
    return hi if m > hi else m
