"""How a node process is stopped and supervised: the stop signals, death with its supervisor, the start gate.

Stop: SIGINT, SIGTERM and SIGHUP set a flag (:class:`StopFlag`) the node's loop checks; SIGUSR1 dumps every
thread's stack to stderr.

Supervision: a node started by ``smc run`` dies with its supervisor (:func:`die_with_supervisor`, Linux
``PR_SET_PDEATHSIG``), even when the supervisor is killed with SIGKILL: no orphan loop survives it.

Start gate: ``smc run`` starts its nodes while it still watches the graph for another experiment, and gives them
``SMC_START_GATE`` (:func:`wait_for_go`): such a process imports everything (rclpy, the core, its compiled
kernels), then waits for ``go`` on its stdin before ``rclpy.init()``, so it is on no graph until the watch is over.
A node started any other way (``ros2 run``, ``ros2 launch``) has no such variable and starts at once.
"""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
import time
from collections.abc import Mapping
from typing import Any

__all__ = [
    "STACK_DUMP_SIGNAL",
    "START_GATE_ENV",
    "STOP_BURST_S",
    "STOP_SIGNALS",
    "SUPERVISOR_ENV",
    "StopFlag",
    "die_with_supervisor",
    "wait_for_go",
]

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""What stops a node cleanly: Ctrl-C, a kill or a supervisor's stop, a closed terminal."""


STOP_BURST_S = 1.0
"""Stop signals this soon after the first are the same request: Ctrl-C on ``ros2 launch`` (or on a shell pipeline)
sends SIGINT to every process of the terminal's group, and launch forwards one more to each node."""


STACK_DUMP_SIGNAL = signal.SIGUSR1
"""A node's threads' stacks to its stderr, on this signal (:meth:`StopFlag.install`)."""


class StopFlag:
    """Set by SIGINT/SIGTERM/SIGHUP. ``count`` is how many stop requests came: signals within
    :data:`STOP_BURST_S` of the first are one request (the terminal's and launch's SIGINT of one Ctrl-C); a later
    one is a second request, which with ``escalate`` raises KeyboardInterrupt (a stuck loop can still be stopped).
    Raising at the first duplicate aborted plant and controller on every Ctrl-C of ``ros2 launch``: the handler runs
    inside an executor callback, where the exception reaches C++ ("terminate called ... KeyboardInterrupt",
    exit -6, no clean stop)."""

    def __init__(self, *, escalate: bool = True) -> None:
        self.signal: int | None = None
        self.count = 0
        self.escalate = escalate
        self._first_s = 0.0

    def __call__(self, signum: int, frame: Any) -> None:
        now = time.monotonic()
        if self.signal is None:
            self.signal, self.count, self._first_s = signum, 1, now
            return
        if now - self._first_s < STOP_BURST_S:
            return
        self.count += 1
        if self.escalate:
            raise KeyboardInterrupt

    def install(self) -> None:
        for sig in STOP_SIGNALS:
            signal.signal(sig, self)
        # SIGUSR1 writes every thread's Python stack to stderr (the node's log), from C, without the GIL: what a
        # supervisor sends a node that did not stop on SIGINT, to see where it is stuck (a DDS call holding the
        # GIL runs no Python signal handler)
        faulthandler.register(STACK_DUMP_SIGNAL, all_threads=True)

    @staticmethod
    def stopped() -> None:
        """The node is cleaned up: later stop signals are ignored. The interpreter's exit puts the default
        handlers back, so a signal of the same Ctrl-C arriving then would kill a process that stopped cleanly
        (exit -2, which launch reports as a died process)."""
        for sig in STOP_SIGNALS:
            signal.signal(sig, signal.SIG_IGN)

    def __bool__(self) -> bool:
        return self.signal is not None



SUPERVISOR_ENV = "SMC_SUPERVISOR"
"""Environment variable ``<pid>:<signal name>`` a supervisor (``smc run``) gives its node processes."""

_PR_SET_PDEATHSIG = 1


def die_with_supervisor(env: Mapping[str, str] | None = None) -> int:
    """Ask Linux to send this process a signal when its supervisor dies (``$SMC_SUPERVISOR`` = ``pid:SIGNAME``).

    ``prctl(PR_SET_PDEATHSIG)`` through ctypes; if the supervisor is already gone (it died between the fork and
    here), the signal is sent at once. Returns the signal number set (0: no supervisor named, or not Linux).
    The setting survives the wheels' re-exec of Python (execve keeps it) and is dropped by a fork.
    """
    text = (os.environ if env is None else env).get(SUPERVISOR_ENV, "").strip()
    pid_text, _, sig_name = text.partition(":")
    if not pid_text.isdigit() or not sys.platform.startswith("linux"):
        return 0
    try:
        sig = signal.Signals[sig_name or "SIGTERM"]
    except KeyError:
        print(f"{SUPERVISOR_ENV}={text!r}: unknown signal; SIGTERM used", file=sys.stderr)
        sig = signal.SIGTERM
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:
        print(f"prctl(PR_SET_PDEATHSIG) failed (errno {ctypes.get_errno()}): this node may outlive its supervisor",
              file=sys.stderr)
        return 0
    if os.getppid() != int(pid_text):  # the supervisor died before the prctl: do now what it would have done
        os.kill(os.getpid(), sig)
    return int(sig)



START_GATE_ENV = "SMC_START_GATE"
"""Environment variable set by ``smc run`` (to ``1``) for the node processes it starts before its graph watch ends:
they wait for :func:`wait_for_go` before joining the graph."""


def wait_for_go(env: Mapping[str, str] | None = None) -> bool:
    """Whether to go on: True at once without ``$SMC_START_GATE``; with it, wait for one line on stdin and go on if
    it is ``go``. End of input (the supervisor closed the pipe: another experiment occupies the namespace, or the
    supervisor died), another line or a stop signal (SIGINT, SIGTERM, SIGHUP) while waiting: False, and the caller
    ends with exit code 0, quietly, having never joined the graph (rclpy not initialized)."""
    if not (os.environ if env is None else env).get(START_GATE_ENV, "").strip():
        return True

    class _StopError(Exception):
        pass

    def stop(signum: int, frame: Any) -> None:
        raise _StopError

    old = {sig: signal.signal(sig, stop) for sig in STOP_SIGNALS}
    try:
        line = sys.stdin.readline()
    except (_StopError, OSError, ValueError):
        return False
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    return line.strip() == "go"
