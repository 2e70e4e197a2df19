"""What every node's ``main()`` does the same way: :func:`run_node`.

The Jazzy-style main: project environment defaults (DDS on localhost) before ``rclpy.init()``, the node built,
spun until Ctrl-C, SIGTERM or SIGHUP (each sets a flag the loop checks: :class:`smc_msgs_py.supervision.StopFlag`)
or an external ``rclpy.shutdown()`` (``ExternalShutdownException``), then ``destroy_node()`` and
``rclpy.try_shutdown()`` in ``finally``. Before rclpy starts, the process is set up for its loop: it dies with its
supervisor, waits at ``smc run``'s start gate (:mod:`smc_msgs_py.supervision`), takes the real-time priority it is
given (:mod:`smc_msgs_py.realtime`) and keeps freed memory for the next large message (:mod:`smc_msgs_py.memory`).

A parameter refused at start-up (:class:`~smc_msgs_py.schema.ParameterError`) ends the process with exit code 2
and one line on stderr, no traceback; so do ROS arguments rcl refuses, a ``--params-file`` that cannot be read
first among them (:func:`init_or_exit`, which the recorder and the composed bench call too).
"""

from __future__ import annotations

import gc
import sys
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

from smc_msgs_py.environment import apply_defaults
from smc_msgs_py.memory import keep_freed_memory
from smc_msgs_py.rclpy_private import guard_clock_messages
from smc_msgs_py.realtime import apply_realtime_priority
from smc_msgs_py.schema import ParameterError
from smc_msgs_py.spinning import make_executor, spin_nodes
from smc_msgs_py.supervision import StopFlag, die_with_supervisor, wait_for_go

__all__ = ["REFUSED_EXIT", "init_or_exit", "params_files", "run_node"]

REFUSED_EXIT = 2
"""Exit code of a node whose start-up input is refused (one line on stderr)."""

MAX_LINE_CHARS = 300
"""Longest refusal line printed (rcl's messages name the file and the parser's position)."""


def params_files(argv: Sequence[str]) -> list[str]:
    """The files given with ``--params-file`` among the ROS arguments of ``argv`` (after ``--ros-args``, up to a
    ``--``), in order."""
    out: list[str] = []
    ros = False
    items = iter(argv)
    for arg in items:
        if arg == "--ros-args":
            ros = True
        elif arg == "--":
            ros = False
        elif ros and arg == "--params-file":
            path = next(items, None)
            if path is not None:
                out.append(path)
    return out


def init_or_exit(args: Sequence[str] | None = None, **kwargs: Any) -> None:
    """``rclpy.init(args=args, **kwargs)``, or the process ends with :data:`REFUSED_EXIT` and one line on stderr.

    Refused: a parameters file given with ``--params-file`` that cannot be read (missing, a folder, no permission)
    or is not YAML, checked first (:func:`smc_msgs_py.params_file.load_yaml`: rcl logs a line of its own and rclpy
    raises a traceback, exit code 1), and any other ROS argument rcl refuses (a file that is not a parameters file,
    a malformed remapping; after rcl's own log line): the user's input, not a failure of the node.
    """
    import rclpy

    from smc_msgs_py.params_file import load_yaml

    argv = list(sys.argv if args is None else args)
    for path in params_files(argv):
        try:
            load_yaml(path)
        except ParameterError as err:
            _refuse(str(err))
    try:
        rclpy.init(args=argv, **kwargs)
    except RuntimeError as err:  # rclpy's RCLError, for arguments rcl refuses
        _refuse(f"ROS arguments refused: {' '.join(str(err).split())}")


def _refuse(text: str) -> NoReturn:
    print(text[:MAX_LINE_CHARS], file=sys.stderr, flush=True)
    raise SystemExit(REFUSED_EXIT)


def run_node(make_node: Callable[[], Any], args: Sequence[str] | None = None, *, executor: str = "events",
             on_exit: Callable[[Any], None] | None = None) -> int:
    """Build the node with ``make_node()`` and spin it until a signal; returns the process exit code.

    rclpy's own signal handlers are not installed: they shut the context down at once, possibly while a timer
    callback is publishing (which then fails). Here SIGINT, SIGTERM and SIGHUP only set a flag; the loop sees it after
    the callback in progress, and the node is destroyed before the context is shut down. Under ``smc run``'s start
    gate (:func:`wait_for_go`) rclpy starts only after the go; a process told not to go returns 0.
    """
    apply_defaults()
    die_with_supervisor()
    apply_realtime_priority()
    keep_freed_memory()
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    if not wait_for_go():
        return 0
    guard_clock_messages()
    stop = StopFlag()
    stop.install()
    init_or_exit(args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    code = 0
    try:
        node = make_node()
        ex = make_executor(executor)
        ex.add_node(node)
        # Everything built so far lives as long as the node: collect once, then move it out of the
        # cyclic collector's sight, so that a full collection during the 1 kHz loop scans only what
        # the loop made (a full collection of a node here: 5 to 8 ms idle, more under load).
        gc.collect()
        gc.freeze()
        spin_nodes(ex, [node], lambda: rclpy.ok() and not stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParameterError as err:
        print(f"parameter refused: {err}", file=sys.stderr)
        code = REFUSED_EXIT
    finally:
        if node is not None:
            if on_exit is not None:
                on_exit(node)
            node.destroy_node()
        rclpy.try_shutdown()
        stop.stopped()
    return code
