"""Node processes: start them with the right interpreter and environment, stop them cleanly, tidy up.

* Every node runs as ``sys.executable -m <module> --ros-args --params-file <run>/params.yaml``: the same venv
  interpreter as the caller (the wheels' start-up helper sets ``LD_LIBRARY_PATH`` and re-executes Python; a
  child started with another interpreter would not find the ROS libraries).
* Environment of a child: the caller's, with the project's defaults filled in
  (:func:`smc_msgs_py.environment.apply_defaults`: DDS discovery on localhost unless set otherwise),
  ``ROS_LOG_DIR`` = ``<run>/logs/<node>`` and, when given, ``ROS_DOMAIN_ID``. stdout and stderr go to
  ``<run>/logs/<node>.log``.
* Supervision: the child's environment names this process as its supervisor (``SMC_SUPERVISOR=<pid>:<signal>``);
  the node asks Linux for that signal when this process dies (:func:`smc_msgs_py.supervision.die_with_supervisor`,
  ``PR_SET_PDEATHSIG``), so a node never outlives its supervisor, even one killed with SIGKILL.
* Start gate (``gated``): the child gets ``SMC_START_GATE`` and a pipe on its stdin; it imports everything, then
  waits before ``rclpy.init()`` (:func:`smc_msgs_py.supervision.wait_for_go`) until :meth:`NodeProcess.release`
  writes ``go``, or ends with exit code 0, never on the graph, when :meth:`NodeProcess.cancel` closes the pipe.
  ``smc run`` starts its nodes this way while it watches the graph (:mod:`smc_control.runtime.experiment`).
* Stopping: SIGINT (what Ctrl-C sends; rclpy turns it into a clean shutdown), wait; then SIGTERM, wait; then
  SIGKILL. After a SIGKILL the Fast DDS shared-memory files of the dead process stay in ``/dev/shm``:
  :func:`clean_dead_dds_segments` removes the files whose owner is gone (a live owner holds a lock on the
  ``*_el`` file; files of live processes, other users' included, are never touched).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from smc_msgs_py.environment import TRANSPORT_ENV, apply_defaults

__all__ = [
    "NodeProcess",
    "child_pids",
    "clean_dead_dds_segments",
    "is_running",
    "node_env",
    "start_node",
    "stop_processes",
    "write_params_file",
]

SHM_DIR = Path("/dev/shm")
_SEGMENT_LOCK = re.compile(r"^fastrtps_[0-9a-f]{16}_el$")
_PORT_LOCK = re.compile(r"^fastrtps_port\d{1,5}_el$")


@dataclass
class NodeProcess:
    """A node running as a child process."""

    name: str
    popen: subprocess.Popen[bytes]
    log_path: Path
    _log: TextIO | None = field(default=None, repr=False)

    @property
    def pid(self) -> int:
        return int(self.popen.pid)

    def alive(self) -> bool:
        return self.popen.poll() is None

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()

    def send(self, sig: int) -> None:
        if self.alive():
            self.popen.send_signal(sig)

    def wait(self, timeout_s: float) -> bool:
        """Whether the process ended within ``timeout_s``."""
        try:
            self.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return False
        return True

    def release(self) -> None:
        """A gated process (``start_node(gated=True)``) starts rclpy and its node now (nothing if it is not gated or
        has ended: a process that died while waiting is found by whoever watches it)."""
        self._close_gate(b"go\n")

    def cancel(self) -> None:
        """A gated process ends with exit code 0 once it is at its gate (it never joins the graph)."""
        self._close_gate(b"")

    def _close_gate(self, line: bytes) -> None:
        gate = self.popen.stdin
        if gate is None or gate.closed:
            return
        with contextlib.suppress(OSError):  # BrokenPipeError: the process has ended
            if line:
                gate.write(line)
            gate.close()

    def close_log(self) -> None:
        self._close_gate(b"")
        if self._log is not None:
            self._log.close()
            self._log = None

    def log_tail(self, lines: int = 20) -> str:
        try:
            text = self.log_path.read_text(errors="replace")
        except OSError:
            return ""
        return "\n".join(text.splitlines()[-lines:])


def node_env(log_dir: Path, domain_id: int | None = None, base: Mapping[str, str] | None = None,
             transport: str | None = None) -> dict[str, str]:
    """The environment of a node process (see the module docstring); ``transport``: ``SMC_DDS_TRANSPORT``
    for this process (:mod:`smc_msgs_py.environment`), else the one inherited."""
    env = dict(os.environ if base is None else base)
    if transport is not None:
        env[TRANSPORT_ENV] = transport
    apply_defaults(env)
    env["ROS_LOG_DIR"] = str(log_dir)
    env["PYTHONUNBUFFERED"] = "1"
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(int(domain_id))
    return env


def _yaml_scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        text = repr(value)
        return text if any(c in text for c in ".eEn") else text + ".0"
    return "'" + str(value).replace("'", "''") + "'"


def write_params_file(path: Path, params: Mapping[str, Mapping[str, Any]]) -> Path:
    """A ROS 2 parameters file: ``{node: {name: value}}`` (values typed: bool, int, float, str or a list of str).

    Floats are always written so that ROS reads them back as doubles (``5.0``, not ``5``) and strings are quoted.
    """
    lines = []
    for node, values in params.items():
        lines += [f"/{node}:", "  ros__parameters:"]
        for name, value in values.items():
            if isinstance(value, (list, tuple)):
                text = "[" + ", ".join(_yaml_scalar(v) for v in value) + "]"
            else:
                text = _yaml_scalar(value)
            lines.append(f"    {name}: {text}")
    path.write_text("\n".join(lines) + "\n")
    return path


def start_node(name: str, module: str, *, run_dir: Path, params_file: Path | Sequence[Path] | None = None,
               domain_id: int | None = None, extra_args: Sequence[str] = (),
               death_signal: signal.Signals = signal.SIGTERM, program_args: Sequence[str] = (),
               transport: str | None = None, gated: bool = False) -> NodeProcess:
    """Start ``python -m module [program_args] --ros-args [--params-file F ...] [extra_args]`` as ``name``; logs
    under ``run_dir/logs`` (of several parameters files, ROS applies a later one's value over an earlier one's).
    ``death_signal``: what the node gets if this process dies (SIGTERM: a clean stop; SIGKILL: also ends a node
    that is stopped by SIGSTOP). ``transport``: see :func:`node_env`. ``gated``: the process
    waits for :meth:`NodeProcess.release` before it joins the graph (the module docstring)."""
    from smc_msgs_py.supervision import START_GATE_ENV, SUPERVISOR_ENV

    run_dir = run_dir.resolve()
    logs = run_dir / "logs"
    (logs / name).mkdir(parents=True, exist_ok=True)
    argv = [sys.executable, "-m", module, *program_args, "--ros-args"]
    for path in [params_file] if isinstance(params_file, Path) else params_file or ():
        argv += ["--params-file", str(path.resolve())]
    argv += list(extra_args)
    log_path = logs / f"{name}.log"
    log = log_path.open("w")
    env = node_env(logs / name, domain_id, transport=transport)
    env[SUPERVISOR_ENV] = f"{os.getpid()}:{death_signal.name}"
    env.pop(START_GATE_ENV, None)
    if gated:
        env[START_GATE_ENV] = "1"
    popen = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                             stdin=subprocess.PIPE if gated else subprocess.DEVNULL, env=env, cwd=str(run_dir))
    return NodeProcess(name, popen, log_path, log)


def stop_processes(procs: Iterable[NodeProcess], *, sigint_wait_s: float = 5.0,
                   sigterm_wait_s: float = 3.0) -> dict[str, int]:
    """Stop processes together: SIGINT, then SIGTERM, then SIGKILL for those still running.

    Before the SIGTERM, a node still running gets ``STACK_DUMP_SIGNAL``: its threads' stacks go to its log (where
    it was stuck). Returns each process's exit code (negative: killed by that signal). Shared-memory files left by
    a killed process are cleaned.
    """
    from smc_msgs_py.supervision import STACK_DUMP_SIGNAL

    procs = list(procs)
    killed = False
    for sig, wait_s in ((signal.SIGINT, sigint_wait_s), (signal.SIGTERM, sigterm_wait_s), (signal.SIGKILL, 2.0)):
        running = [p for p in procs if p.alive()]
        if not running:
            break
        if sig == signal.SIGTERM:
            for p in running:
                p.send(STACK_DUMP_SIGNAL)
            time.sleep(0.2)
        for p in running:
            p.send(sig)
        killed = killed or sig == signal.SIGKILL
        deadline = time.monotonic() + wait_s
        for p in running:
            p.wait(max(0.0, deadline - time.monotonic()))
    codes = {}
    for p in procs:
        p.close_log()
        code = p.returncode
        codes[p.name] = -999 if code is None else int(code)
        killed = killed or (code is not None and code < 0)
    if killed:
        clean_dead_dds_segments()
    return codes


def _lock_is_free(path: Path) -> bool:
    """Whether nobody holds a lock on ``path`` (its owner process is gone)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return True
    finally:
        os.close(fd)


def clean_dead_dds_segments(shm_dir: Path = SHM_DIR) -> list[Path]:
    """Remove Fast DDS shared-memory segments and ports whose owners are dead; returns the removed files."""
    removed: list[Path] = []
    try:
        names = os.listdir(shm_dir)
    except OSError:
        return removed
    for name in names:
        segment = _SEGMENT_LOCK.match(name)
        port = _PORT_LOCK.match(name)
        if not (segment or port):
            continue
        lock = shm_dir / name
        if not _lock_is_free(lock):
            continue
        base = name[: -len("_el")]
        victims = [shm_dir / base, lock]
        if port:
            victims.append(shm_dir / f"sem.{base}_mutex")
        for f in victims:
            try:
                f.unlink()
                removed.append(f)
            except OSError:
                pass
    return removed


def child_pids(pid: int) -> list[int]:
    """Processes whose parent is ``pid`` (from /proc; Linux)."""
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            if int(stat.rpartition(")")[2].split()[1]) == pid:
                out.append(int(entry))
    return out


def is_running(pid: int) -> bool:
    """Alive and not a zombie (a zombie runs nothing; a container's init may not reap orphans)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rpartition(")")[2].split()[0] != "Z"
