"""The node executables' start (what ``ros2 run`` and ``ros2 launch`` run): a stop signal that arrives while the node
is still importing its modules (a launch shutting down during start-up, Ctrl-C right after ``ros2 run``) ends it
quietly with exit 0, as the same signal does once the node runs, instead of a ``KeyboardInterrupt`` traceback from
inside an import. The node's own handlers (rclpy's, the spinning loop's) replace this one when it starts.

Only the standard library is imported before the handler is set."""

from __future__ import annotations

import importlib
import signal
from types import FrameType

__all__ = ["STOP_SIGNALS", "node_main"]

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def _stop_quietly(signum: int, frame: FrameType | None) -> None:
    raise SystemExit(0)


def node_main(module: str) -> int:
    """Set the quiet stop, import the node ``module`` and run its ``main()``."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, _stop_quietly)
    return int(importlib.import_module(module).main() or 0)
