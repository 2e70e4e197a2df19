"""The bench's lock: one ``smc run`` of this machine per (domain, namespace)."""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from pathlib import Path

__all__ = ["BenchLock"]


class BenchLock:
    """An exclusive lock on (domain, namespace) held by one ``smc run`` of this machine for its whole life.

    Two runs into one namespace on one domain on this machine are refused at once, whatever DDS discovery has
    shown yet (on a loaded machine it can take seconds to show a running bench's nodes). The lock is a
    ``flock`` on a file in the temporary folder, so the kernel releases it when the holder exits or is killed;
    the file says who holds it. Nodes started by other means (``ros2 run``, another machine on the subnet) are
    found by the graph check of :meth:`smc_control.runtime.monitor._Monitor.occupant`.
    """

    FOLDER = Path(tempfile.gettempdir()) / "smc_run_locks"

    def __init__(self, domain_id: int, namespace: str) -> None:
        self.FOLDER.mkdir(mode=0o1777, exist_ok=True)
        tag = namespace.strip("/").replace("/", ".") or "root"
        self.path = self.FOLDER / f"domain{domain_id}.{tag}.lock"
        self._fd: int | None = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = ""
            with contextlib.suppress(OSError):
                holder = os.pread(self._fd, 200, 0).decode(errors="replace").strip()
            self.release()
            raise BlockingIOError(holder or "an smc run of this machine") from None
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, f"smc run pid {os.getpid()}".encode(), 0)

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None
