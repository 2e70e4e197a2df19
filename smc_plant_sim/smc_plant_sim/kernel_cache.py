"""Where numba caches the compiled kernels: a folder per version of the kernels' sources.

numba checks a cached kernel against the file its function is defined in, and nothing else. A kernel that calls
kernels of other files (the closed loop calls the plants' steps and the laws) has their code compiled in, so after
an edit of a callee's file the caller's cache would still load the old machine code. The cache therefore lives in
a folder named for a hash of every source file of the project's packages that uses numba (and numba's version):
any edit of them gives a new folder, and an unchanged checkout finds its kernels again.

The base folder is ``NUMBA_CACHE_DIR`` when set (``make`` and the tests set ``.venv/numba_cache``), else
``$XDG_CACHE_HOME/smc-actuators/numba`` (``~/.cache/...``); the kernels go to ``<base>/src-<hash>``. It must be set
before the first kernel module is decorated: both packages call :func:`apply` when they are imported.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
from pathlib import Path

__all__ = ["PACKAGES", "apply", "source_stamp"]

PACKAGES = ("smc_plant_sim", "smc_control")
"""The packages whose numba kernels are cached (found by location, not imported)."""

PREFIX = "src-"


def source_stamp() -> str:
    """A hash of numba's version and of every ``.py`` file of :data:`PACKAGES` that mentions numba."""
    digest = hashlib.sha1()
    try:
        from importlib.metadata import version

        digest.update(version("numba").encode())
    except Exception:
        pass
    for name in PACKAGES:
        spec = importlib.util.find_spec(name)
        if spec is None or not spec.submodule_search_locations:
            continue
        root = Path(next(iter(spec.submodule_search_locations)))
        for path in sorted(root.rglob("*.py")):
            data = path.read_bytes()
            if b"numba" in data:
                digest.update(str(path.relative_to(root)).encode())
                digest.update(data)
    return digest.hexdigest()[:12]


def apply() -> str:
    """Point numba's cache at this version's folder (once per process); returns it."""
    current = os.environ.get("NUMBA_CACHE_DIR", "")
    base = Path(current) if current else Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / \
        "smc-actuators" / "numba"
    if base.name.startswith(PREFIX):  # inherited from a parent process that applied it
        base = base.parent
    folder = str(base / f"{PREFIX}{source_stamp()}")
    if current != folder:
        os.environ["NUMBA_CACHE_DIR"] = folder
        numba = sys.modules.get("numba")
        if numba is not None:  # imported already: numba read its configuration then
            numba.config.CACHE_DIR = folder
    return folder
