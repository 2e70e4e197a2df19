"""What every node's ``main()`` does the same way.

:func:`run_node` is the Jazzy-style main: project environment defaults (DDS on localhost) before
``rclpy.init()``, the node built, spun until Ctrl-C, SIGTERM or SIGHUP (each sets a flag the loop checks; see
:func:`run_node`) or an external ``rclpy.shutdown()`` (``ExternalShutdownException``), then ``destroy_node()`` and
``rclpy.try_shutdown()`` in ``finally``.

Executor: ``rclpy.experimental.EventsExecutor`` driven by ``spin_once(timeout_sec=...)`` (environment.md: it held
995 Hz with a p99 period of 1.7 ms where the SingleThreadedExecutor gave 970 to 980 Hz; its ``spin()`` without a
timeout does not dispatch in this rclpy, so it is never called). ``executor="single"`` picks the
SingleThreadedExecutor instead.

Supervision: a node started by ``smc run`` dies with its supervisor (:func:`die_with_supervisor`, Linux
``PR_SET_PDEATHSIG``), even when the supervisor is killed with SIGKILL: no orphan loop survives it.

Start gate: ``smc run`` starts its nodes while it still watches the graph for another experiment, and gives them
``SMC_START_GATE`` (:func:`wait_for_go`): such a process imports everything (rclpy, the core, its compiled
kernels), then waits for ``go`` on its stdin before ``rclpy.init()``, so it is on no graph until the watch is over.
A node started any other way (``ros2 run``, ``ros2 launch``) has no such variable and starts at once.

A parameter refused at start-up (:class:`~smc_msgs_py.schema.ParameterError`) ends the process with exit code 2
and one line on stderr, no traceback.
"""

from __future__ import annotations

import faulthandler
import gc
import os
import signal
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from smc_msgs_py.environment import apply_defaults
from smc_msgs_py.schema import ParameterError

__all__ = [
    "RT_PRIORITY_ENV",
    "SPIN_TIMEOUT_S",
    "STACK_DUMP_SIGNAL",
    "START_GATE_ENV",
    "STOP_BURST_S",
    "STOP_SIGNALS",
    "SUPERVISOR_ENV",
    "LatestReader",
    "PhaseClock",
    "StopFlag",
    "apply_realtime_priority",
    "die_with_supervisor",
    "guard_clock_messages",
    "keep_freed_memory",
    "make_executor",
    "run_node",
    "spin_nodes",
    "spin_until",
    "wait_for_go",
]

SPIN_TIMEOUT_S = 0.1


def make_executor(kind: str = "events") -> Any:
    """An executor by name: ``events`` (default) or ``single``."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    if kind == "single":
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor()
    raise ValueError(f"executor {kind!r}: accepted events, single")


class LatestReader:
    """A subscription no executor runs: its reader's history (best effort, depth 1) keeps the newest message as
    bytes, and the owner takes it when it wants it (:meth:`take`: once per tick for the plant's commands).

    Why (measured here, docs/safety.md): ``rclpy.experimental.EventsExecutor`` dispatches every message event of
    a subscription before the timer's next tick gets its turn. Under a flood on the subscribed topic (about
    100 k messages/s from one process) a node with a 1 kHz timer and a subscription doing nothing but keeping the
    bytes ticked at 6 to 780 Hz, with gaps up to 0.72 s, and once never came back (100 % CPU, deaf to SIGTERM);
    callback groups do not change that (this executor ignores them). The same node taking the newest message
    itself at each tick held 658 to 958 Hz, gaps under 74 ms. The reader stays in the graph as the node's own
    subscription (DDS matches it, ``get_subscriptions_info_by_topic`` shows it); only the executor does not see
    it. Taken out of the node's list of subscriptions (``Node._subscriptions``, which executors walk), it is
    destroyed by :meth:`destroy`.

    No ``message_lost`` event handler (DDS's count of samples that never arrived whole): with rmw_fastrtps (jazzy)
    taking that event locks the event's mutex and then the reader's, while Fast DDS reports a loss holding the
    reader's and then waits for the event's. Under a flood the executor takes the event again and again, and a
    plant node froze in ``take_event`` (holding the GIL: no tick, deaf to SIGTERM) in 1 run of 3 of
    tests/test_fresh_commands.py's flood test. A message that never arrived is a gap in the publisher's sequence
    numbers instead (:meth:`take`'s info).
    """

    def __init__(self, node: Any, msg_type: Any, topic: str, qos_profile: Any) -> None:
        self.node = node
        self.msg_type = msg_type
        self.sub = node.create_subscription(msg_type, topic, self._never_called, qos_profile, raw=True)
        node._subscriptions.remove(self.sub)
        self.topic_name: str = self.sub.topic_name

    @staticmethod
    def _never_called(_: Any) -> None:  # pragma: no cover - no executor runs this subscription
        raise AssertionError("LatestReader's subscription is not run by an executor")

    def take(self) -> tuple[bytes, dict[str, Any]] | None:
        """The newest message not taken yet, as (CDR bytes, message info), or None. The info has
        ``received_timestamp`` (ns, system clock: when DDS received it) and ``publication_sequence_number``
        (the publisher's count: a gap says how many it sent that were never taken)."""
        with self.sub.handle:
            got = self.sub.handle.take_message(self.msg_type, True)
        if got is None:
            return None
        return got[0], got[1]

    def destroy(self) -> None:
        """Destroy the subscription (call it before the node's ``destroy_node``)."""
        self.sub.destroy()


MAX_CATCH_UP_PERIODS = 10
"""How far behind (in periods) a :class:`PhaseClock` still catches up tick by tick; further behind (the process was
stopped, or the machine could not run it for 10 ms), it resumes at the current phase and counts the periods it
skipped."""


class PhaseClock:
    """A periodic callback that keeps its phase: tick k is due at ``t0 + k * period`` on the monotonic clock.

    Why not an rclpy timer (measured here, docs/timing.md): rclpy's timer skips every period it is a whole period
    late for, and on this machine an otherwise idle 1 kHz timer under SCHED_FIFO made 980 ticks a second (43 gaps
    of 2 periods or more in 8 s); the same process waiting for its deadlines itself made 999.9. A late tick is
    run as soon as possible, one per call, so the executor can dispatch what is waiting in between (the
    controller's answer, in a composed bench); ``late`` counts them. More than ``MAX_CATCH_UP_PERIODS`` behind,
    the clock resumes at the current phase and counts the periods it ``skipped``.

    Driving: :func:`spin_nodes` (what :func:`run_node` and the composed bench spin) waits for each node's clocks'
    deadlines itself. A node spun by anyone else (``rclpy.spin``, a user's executor) is driven by an rclpy timer
    of the same period, which :meth:`drive` cancels when :func:`spin_nodes` takes over.
    """

    def __init__(self, node: Any, period_s: float, callback: Callable[[], None],
                 now_ns: Callable[[], int] = time.monotonic_ns) -> None:
        from rclpy.clock import Clock, ClockType

        self.period_ns = round(period_s * 1.0e9)
        self.callback = callback
        self.now_ns = now_ns
        self.next_ns: int | None = None
        self.ticks = 0
        self.late = 0
        self.skipped = 0
        self.active = True
        self._timer = node.create_timer(period_s, self.run_due, clock=Clock(clock_type=ClockType.STEADY_TIME))
        clocks: list[PhaseClock] = getattr(node, "phase_clocks", [])
        node.phase_clocks = [*clocks, self]

    def drive(self) -> None:
        """The caller waits for the deadlines from now on: the fallback timer is cancelled."""
        self._timer.cancel()

    def cancel(self) -> None:
        """No more ticks."""
        self.active = False
        self._timer.cancel()

    def due_in_s(self, now_ns: int) -> float:
        """Seconds until the next tick is due (0 when it is due or the clock has not started)."""
        if self.next_ns is None:
            return 0.0
        return max(0.0, (self.next_ns - now_ns) * 1.0e-9)

    def run_due(self) -> None:
        """Run the tick that is due, if one is (at most one per call)."""
        if not self.active:
            return
        now = self.now_ns()
        if self.next_ns is None:
            self.next_ns = now
        if now < self.next_ns:
            return
        behind = (now - self.next_ns) // self.period_ns
        if behind > MAX_CATCH_UP_PERIODS:
            self.skipped += behind
            self.next_ns += behind * self.period_ns
        elif behind >= 1:
            self.late += 1
        self.next_ns += self.period_ns
        self.ticks += 1
        self.callback()


STOP_CHECK_NS = 10_000_000
"""How often :func:`spin_nodes` asks whether to go on (10 ms): asking at every event cost 6 to 11 % of a composed
lockstep bench's time (py-spy), where several events come every simulated millisecond."""


def spin_nodes(executor: Any, nodes: Sequence[Any], keep_going: Callable[[], bool]) -> None:
    """Spin ``executor`` while ``keep_going()`` (asked every ``STOP_CHECK_NS``), waiting for the deadlines of the
    nodes' :class:`PhaseClock` s (``node.phase_clocks``) and running their ticks; between deadlines the executor
    dispatches what comes."""
    clocks = [c for node in nodes for c in getattr(node, "phase_clocks", ())]
    for c in clocks:
        c.drive()
    spin_once = executor.spin_once
    check_ns = 0
    while True:
        now = time.monotonic_ns()   # the clocks' own (monotonic_ns by default)
        if now >= check_ns:
            if not keep_going():
                return
            check_ns = now + STOP_CHECK_NS
            clocks = [c for c in clocks if c.active]
        if clocks:
            spin_once(timeout_sec=min([SPIN_TIMEOUT_S, *(c.due_in_s(now) for c in clocks)]))
            for c in clocks:
                c.run_due()
        else:
            spin_once(timeout_sec=SPIN_TIMEOUT_S)


def spin_until(executor: Any, done: Callable[[], bool], timeout_s: float | None = None,
               step_s: float = 0.01) -> bool:
    """Spin ``executor`` until ``done()`` or ``timeout_s`` (monotonic); returns ``done()``."""
    import rclpy

    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    while rclpy.ok() and not done():
        if deadline is not None and time.monotonic() >= deadline:
            break
        executor.spin_once(timeout_sec=step_s)
    return done()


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


RT_PRIORITY_ENV = "SMC_RT_PRIORITY"
"""Environment variable: a SCHED_FIFO priority (1-99) for the node's process, 0 or unset = the default policy."""


def apply_realtime_priority(env: Mapping[str, str] | None = None, boost: int = 0) -> int:
    """Put this process under SCHED_FIFO at ``$SMC_RT_PRIORITY`` (before rclpy starts, so the DDS threads
    inherit it). What a control engineer does with ``chrt -f`` on a test bench: the 1 kHz loop's wake-ups no
    longer queue behind other processes. Linux keeps 5 % of each second for other tasks (sched_rt_runtime_us),
    so a runaway node cannot freeze the machine. ``boost`` raises it for a process that must not wait behind
    the loop (the recorder: its receive times are the bag's log times). Returns the priority in force
    (0 when unset or refused;
    a refusal is printed, not fatal)."""
    source = os.environ if env is None else env
    text = source.get(RT_PRIORITY_ENV, "").strip()
    if not text or text == "0":
        return 0
    try:
        prio = int(text)
        if not 1 <= prio <= 99:
            raise ValueError(text)
        prio = min(prio + boost, 99)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
    except (ValueError, OSError, AttributeError) as err:
        print(f"{RT_PRIORITY_ENV}={text!r}: real-time priority not applied ({err})", file=sys.stderr)
        return 0
    hold_cpu_latency()
    return prio


MALLOC_MMAP_THRESHOLD_BYTES = 32 * 1024 * 1024
"""Blocks up to this size come from the heap, never from a fresh mapping (glibc's ``M_MMAP_THRESHOLD``; 32 MiB
is the most it accepts on 64-bit)."""
MALLOC_TRIM_THRESHOLD_BYTES = 128 * 1024 * 1024
"""Free memory at the heap's top kept, up to this much, instead of given back (``M_TRIM_THRESHOLD``)."""

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3   # glibc's malloc.h


def keep_freed_memory() -> bool:
    """Keep the memory a large message took for the next one (glibc ``mallopt``; False where that is not glibc).

    Why (measured here; docs/safety.md, a flood of JointStates beside a composed bench): rclpy takes a raw message
    by copying it twice (rmw's buffer, then Python's ``bytes``), holding the GIL. With glibc's defaults each copy of
    a 3.6 MB message gets a fresh mapping (or a heap grown and trimmed again), and writing it faults in every page:
    a take beside a flood of 10^5-element JointStates cost a median 7 to 20 ms, the 1 kHz timer of the same process
    fell to 250 to 630 Hz (not under SCHED_FIFO, beside the flooding process). With the freed blocks kept (mappings
    only above 32 MiB, the heap trimmed only past 128 MiB free) the same take cost a median 0.8 to 4 ms and the
    timer ticked 810 to 840 Hz; a composed bench under SCHED_FIFO kept 1000 Hz (tests/test_big_joint_states.py). The
    price: a process keeps, after a burst of large messages, up to its largest use of the heap plus 128 MiB."""
    return _mallopt((_M_MMAP_THRESHOLD, MALLOC_MMAP_THRESHOLD_BYTES), (_M_TRIM_THRESHOLD, MALLOC_TRIM_THRESHOLD_BYTES))


def return_freed_memory() -> bool:
    """Give every large array back to the system when it is freed (glibc ``mallopt``: a fixed mmap threshold of
    128 KiB; False where that is not glibc): what a process that reads a long bag into arrays wants. glibc's
    default raises the threshold after the first large free (up to 32 MiB), so later arrays of a few MB come from
    the heap, which a read-back's mixture of sizes fragments and never trims: the analysis of a 10-minute bag
    (``smc analyze``, ``smc run``'s read-back) then peaked tens of MB higher."""
    return _mallopt((_M_MMAP_THRESHOLD, 128 * 1024))


def _mallopt(*settings: tuple[int, int]) -> bool:
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    return all(bool(mallopt(option, value)) for option, value in settings)


CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"
_cpu_latency_fd: int | None = None


def hold_cpu_latency(device: str = CPU_LATENCY_DEVICE) -> bool:
    """Ask the kernel for 0 us of CPU wake-up latency for as long as this process lives (Linux PM QoS: the file
    descriptor of ``/dev/cpu_dma_latency`` held open with 0 written to it; closed by the kernel when the process
    ends). What cyclictest and a real-time bench set-up do: without it the idle CPUs of this machine sleep in
    states that took a 1 kHz SCHED_FIFO loop's wake-ups 0.3 to 1 ms late on a fixed 10 ms phase (494 of 10000
    ticks more than 1.3 ms apart, period p99 1.86 ms, on an otherwise idle machine; with it 1 tick and 1.04 ms).
    It costs power while a bench runs. Taken with the real-time priority (root or CAP_SYS_NICE); refused
    silently elsewhere (returns whether it is held)."""
    global _cpu_latency_fd
    if _cpu_latency_fd is not None:
        return True
    try:
        fd = os.open(device, os.O_WRONLY)
    except OSError:
        return False
    try:
        os.write(fd, (0).to_bytes(4, sys.byteorder))
    except OSError:
        os.close(fd)
        return False
    _cpu_latency_fd = fd
    return True


SUPERVISOR_ENV = "SMC_SUPERVISOR"
"""Environment variable ``<pid>:<signal name>`` a supervisor (``smc run``) gives its node processes."""

_PR_SET_PDEATHSIG = 1


def guard_clock_messages() -> None:
    """Make every node of this process drop a ``/clock`` message rclpy cannot take as a time, with a warning.

    rclpy's ``TimeSource.clock_callback`` raises ValueError for negative seconds (a clock of 4e9 s wraps to a
    negative ``int32`` in ``builtin_interfaces/Time``); raised in the executor, that ended every node of the process
    at once (a composed lockstep bench closed no bag). Whose /clock it was is the run's monitor's business
    (docs/safety.md); a node keeps the time it had. Patches the class once, before any node subscribes to /clock.
    """
    from rclpy.time_source import TimeSource

    original = TimeSource.clock_callback
    if getattr(original, "_smc_guarded", False):
        return

    def clock_callback(self: Any, msg: Any) -> None:
        try:
            original(self, msg)
        except ValueError as err:
            node = self._node_weak_ref() if self._node_weak_ref is not None else None
            if node is not None and not getattr(self, "_smc_warned", False):
                self._smc_warned = True
                node.get_logger().warning(f"/clock message refused ({err}: sec {msg.clock.sec}); the node keeps "
                                          "its time (reported once)")

    clock_callback._smc_guarded = True  # type: ignore[attr-defined]
    TimeSource.clock_callback = clock_callback  # type: ignore[method-assign]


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
    rclpy.init(args=list(args) if args is not None else None, signal_handler_options=SignalHandlerOptions.NO)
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
        code = 2
    finally:
        if node is not None:
            if on_exit is not None:
                on_exit(node)
            node.destroy_node()
        rclpy.try_shutdown()
        stop.stopped()
    return code
