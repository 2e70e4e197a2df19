"""One experiment through the nodes: plant, reference, controller and recorder as processes, and a monitor.

:class:`Experiment` is what ``smc run`` and the integration tests drive::

    spec = ExperimentSpec(plant="egr", law="super_twisting", surface="s2", trajectory="egr_benchmark",
                          duration_s=12.0, bag=Path("runs/x/bag"))
    with Experiment(spec) as exp:      # validates, writes params.yaml, starts the processes
        exp.wait_for_origin()          # the reference node fixed the experiment time origin
        exp.wait_until(spec.duration_s + 0.1)
        exp.set_parameters("controller", {"law": "quasi_continuous"})   # at any time
    # leaving the block stops the nodes (recorder last, so it closes the bag with everything in it)

Parameters: :func:`~smc_control.runtime.spec.validate_overrides` checks every choice before any process starts;
each node then reads ``<run>/params.yaml`` (:mod:`smc_control.runtime.spec`).

Start: with the bench's :class:`~smc_control.runtime.lock.BenchLock` held, the node processes start at once and
import what they need (rclpy, the core, the compiled kernels), each then waiting at its start gate before
``rclpy.init`` (:func:`smc_msgs_py.supervision.wait_for_go`); meanwhile the monitor watches the graph for
``discovery_wait_s`` for another experiment's nodes in the namespace. Only then are the gates opened, so the watch
sees no node of this run, and the imports cost no time after it. If the watch finds an occupant, the gates are
closed instead: the processes end (exit 0) having never joined the graph, and :class:`OccupiedError` is raised as
if nothing had started. A node restarted by a fault starts without a gate.

Origin: the reference node is started with ``auto_start`` off. The monitor waits until the graph shows every
node's publishers and subscriptions and the recorder subscribed to every experiment topic (so the bag misses
nothing of the experiment), then sets the reference node's ``start_time_ns`` to now + ``start_delay_s`` (a start
stamp shared by parameter) and learns the origin back from the first preview. The bag therefore starts with a
pre-roll at t_s < 0, the reference held at r(0).

Lockstep (``ExperimentSpec.lockstep``, ``smc run --lockstep``; docs/timing.md): every node gets ``lockstep``
(the plant also ``lockstep_steps``), the monitor keeps the bench's sim time from its plant's /clock, the origin is
``LOCKSTEP_START_NS + start_delay_s`` (the same in every run), and :meth:`Experiment.finish` waits until the plant
has made its steps and holds, so the bag does not depend on when the nodes are stopped. A foreign publisher or sim
time standing still stops the run (:mod:`smc_control.runtime.lockstep`).

Faults (``ExperimentSpec.faults``, ``smc run --fault``; :mod:`smc_control.fault_plan`): :meth:`wait_until`
injects each planned fault at its experiment time (kill, stop for D s, restart), and the monitor publishes what
it did on ``/smc_run/faults``; a node exit a fault caused is not a failure of the run. The monitor also publishes
the experiment's description (scenario, typed parameters, planned faults) on ``/smc_run/experiment``; the recorder
records both.

Supervision: every node dies with the process that runs this class (``PR_SET_PDEATHSIG``,
:func:`~smc_control.runtime.processes.start_node`): the loop's nodes get SIGKILL (that also ends a node stopped by
a fault), the recorder SIGTERM (it closes the bag).

The monitor (:mod:`smc_control.runtime.monitor`) is the experiment's own rclpy node: it watches the graph, learns
the origin, publishes what the run did and sets parameters.
"""

from __future__ import annotations

import math
import os
import signal
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from smc_control import fault_plan as fault_mod
from smc_control.fault_plan import FaultSpec
from smc_control.runtime import lockstep
from smc_control.runtime.errors import ExperimentError, OccupiedError
from smc_control.runtime.lock import BenchLock
from smc_control.runtime.monitor import _Monitor, clock_topic
from smc_control.runtime.processes import (
    NodeProcess,
    clean_dead_dds_segments,
    start_node,
    stop_processes,
    write_params_file,
)
from smc_control.runtime.spec import (
    LIVE_MODULE,
    LOCKSTEP_START_NS,
    NODE_MODULES,
    ExperimentSpec,
    check_output_paths,
    lockstep_period_ns,
    lockstep_steps,
    validate_overrides,
)
from smc_msgs_py import topics
from smc_msgs_py.environment import DEFAULT_TRANSPORT, TRANSPORT_ENV
from smc_msgs_py.schema import ParameterError

__all__ = ["COMPOSED_MODULE", "COMPOSED_PROCESS", "LIVE_PROCESS", "Experiment"]

COMPOSED_PROCESS = "bench"
COMPOSED_MODULE = "smc_control.nodes.bench_node"
"""``ExperimentSpec.composed``: the one process that holds every node (:mod:`smc_control.nodes.bench_node`)."""
LIVE_PROCESS = "live"
"""``ExperimentSpec.live``: the live view's process, stopped first; its exit is no failure of the run."""

STOP_ORDER: tuple[tuple[str, ...], ...] = (
    (topics.REFERENCE_NODE, topics.CONTROLLER_NODE, topics.PLANT_NODE),
    (topics.RECORDER_NODE,),
)


class Experiment:
    """Run one experiment (see the module docstring). A context manager; :meth:`stop` is idempotent."""

    def __init__(self, spec: ExperimentSpec) -> None:
        self.spec = spec
        self.run_dir = spec.resolved_run_dir()
        self.bag = spec.bag
        self.params = validate_overrides(spec)
        self.procs: dict[str, NodeProcess] = {}
        self._extra_args: list[str] = []
        self._params_files: list[Path] = []
        self.exit_codes: dict[str, int] = {}
        self.monitor: _Monitor | None = None
        self._lock: BenchLock | None = None
        self._start_sent = False
        self._released = False
        """The node processes were let through their start gates (False: none is on the graph yet)."""
        self.finished_wall_s: float | None = None
        self.lockstep_sim_s = 0.0
        self.down: set[str] = set()
        """Nodes a fault killed (not yet restarted): their exit is no failure."""
        self.stopped: set[str] = set()
        """Nodes a fault holds stopped (SIGSTOP) until their SIGCONT."""
        self.fault_log: list[dict[str, Any]] = []
        """Every fault step done, as published on ``/smc_run/faults``."""
        self._due: list[tuple[float, str, FaultSpec]] = sorted(
            ((f.t_s, "inject", f) for f in spec.faults), key=lambda e: e[0])
        self._restarts = 0
        self.storage_failure = ""
        """The recorder's one line when writing the bag failed (a full disk); the bag then needs a repair."""
        self.foreign = ""
        """Lockstep: the foreign publishers found on the bench's /joint_states or /clock ('' none)."""
        self.budget_stop = ""
        """The recorder's one line when the bag reached its budget (``max_bag_bytes``); the bag is whole."""
        self.transport = spec.dds_transport or ("udp" if spec.faults else None)
        """``SMC_DDS_TRANSPORT`` given to every process of the experiment (None: inherited)."""

    def description(self) -> dict[str, Any]:
        """What ``/smc_run/experiment`` says about this run."""
        from smc_control.simulator import plugins_of

        s = self.spec
        return {"plant": s.plant, "law": s.law, "surface": s.surface, "trajectory": s.trajectory,
                "duration_s": s.duration_s, "start_delay_s": s.start_delay_s, "lockstep": s.lockstep,
                "parameters": self.params, "faults": [f.text for f in s.faults],
                "dds_transport": self.transport or os.environ.get(TRANSPORT_ENV, "") or DEFAULT_TRANSPORT,
                "plugins": plugins_of(s.plant, s.law, s.trajectory)}

    # -- life cycle -----------------------------------------------------------------------------------------
    def __enter__(self) -> Experiment:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        """Start the nodes (or raise, having started nothing or stopped what it started)."""
        try:
            self._start()
        except BaseException:
            self.stop()
            raise

    def _start(self) -> None:
        spec = self.spec
        try:
            check_output_paths(spec)
        except ParameterError as err:
            raise ExperimentError(str(err)) from None
        params: dict[str, dict[str, Any]] = {k: dict(v) for k, v in self.params.items()}
        if spec.record:
            # relative names: the recorder resolves them in its namespace, so the bag holds this bench's topics
            params[topics.RECORDER_NODE] = {**params.get(topics.RECORDER_NODE, {}), "bag_path": str(self.bag.resolve()),
                                           "topics": [topics.relative(t) for t in
                                                      (*topics.EXPERIMENT_TOPICS, *fault_mod.RUN_TOPICS)]}
        if spec.lockstep:
            params[topics.PLANT_NODE].setdefault("lockstep_steps", lockstep_steps(spec, self.params))
        if spec.live is not None:
            params[LIVE_PROCESS] = {"address": spec.live[0], "port": spec.live[1]}
        ns = topics.check_namespace(spec.namespace)
        # sections by fully qualified node name (the file applies to this bench's nodes only)
        write_params_file(self.run_dir / "params.yaml",
                          {topics.node_fqn(k, ns).lstrip("/"): v for k, v in params.items()})
        where = "the root namespace" if ns == "/" else f"namespace {ns}"
        domain = spec.domain_id if spec.domain_id is not None else int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
        names = [topics.node_fqn(n, ns) for n in NODE_MODULES]
        try:
            self._lock = BenchLock(domain, ns)
        except BlockingIOError as err:
            raise OccupiedError(f"another experiment is running in {where} on domain {domain}: {', '.join(names)} "
                                f"of {err}; choose another --namespace or --domain-id") from None
        self._extra_args = ["-r", f"__ns:={ns}", "-r", f"/clock:={clock_topic(ns)}"] if ns != "/" else []
        # the user's file first: ROS applies the later file's values, and params.yaml holds the experiment's own
        # (the recorder's bag) and the user's file with --param entries over it (read_user_params_file)
        self._params_files = [*([Path(spec.params_file)] if spec.params_file is not None else []),
                              self.run_dir / "params.yaml"]
        names = [n for n in NODE_MODULES if spec.record or n != topics.RECORDER_NODE]
        if spec.composed and spec.faults:
            raise ExperimentError("fault injection needs a process per node (composed: false)")
        # The node processes start now and import (rclpy, the core, the compiled kernels) while the monitor watches
        # the graph, but each waits at its start gate before rclpy.init: none is on the graph during the watch.
        if spec.gated_start:
            self._start_processes(names, gated=True)
        self.monitor = _Monitor(spec.domain_id, sim_time=spec.lockstep, namespace=ns,
                                description=fault_mod.encode(self.description()), transport=self.transport)
        if spec.lockstep:
            self.monitor.clock_end_ns = LOCKSTEP_START_NS + int(params[topics.PLANT_NODE]["lockstep_steps"]) * \
                lockstep_period_ns(params)
        occupied = self.monitor.occupant(spec.discovery_wait_s)
        if occupied:
            self._cancel_gated()
            raise OccupiedError(f"another experiment is running in {where} on domain {domain}: "
                                f"{', '.join(occupied)}; choose another --namespace or --domain-id")
        if not spec.gated_start:
            self._start_processes(names, gated=False)
        for proc in self.procs.values():  # in start order: the recorder first
            proc.release()
        self._released = True

    def _start_processes(self, names: Sequence[str], gated: bool) -> None:
        if self.spec.composed:
            # SIGTERM if this process dies: the composed process then closes the bag itself
            self.procs[COMPOSED_PROCESS] = start_node(
                COMPOSED_PROCESS, COMPOSED_MODULE, run_dir=self.run_dir, params_file=self._params_files,
                domain_id=self.spec.domain_id, death_signal=signal.SIGTERM, extra_args=self._extra_args,
                program_args=["--nodes", ",".join(names)], transport=self.transport, gated=gated)
        else:
            for name in names:
                self.procs[name] = self._start_node(name, self.run_dir, gated=gated)
        if self.spec.live is not None:
            self.procs[LIVE_PROCESS] = start_node(
                LIVE_PROCESS, LIVE_MODULE, run_dir=self.run_dir, params_file=self._params_files,
                domain_id=self.spec.domain_id, death_signal=signal.SIGTERM, extra_args=self._extra_args,
                transport=self.transport, gated=gated)

    def _cancel_gated(self, timeout_s: float = 30.0) -> None:
        """The processes waiting at their start gate end (exit 0, never on the graph) and are forgotten, as if they
        had never started; one still importing after ``timeout_s`` is stopped."""
        procs = list(self.procs.values())
        for proc in procs:
            proc.cancel()
        deadline = time.monotonic() + timeout_s
        for proc in procs:
            proc.wait(max(0.0, deadline - time.monotonic()))
        stop_processes(procs)
        self.procs.clear()

    def _start_node(self, name: str, run_dir: Path, gated: bool = False) -> NodeProcess:
        death = signal.SIGTERM if name == topics.RECORDER_NODE else signal.SIGKILL
        return start_node(name, NODE_MODULES[name], run_dir=run_dir, params_file=self._params_files,
                          domain_id=self.spec.domain_id, death_signal=death, extra_args=self._extra_args,
                          transport=self.transport, gated=gated)

    def check_alive(self) -> None:
        """ExperimentError naming a node that died (one stopped with :meth:`stop_node` is not a death)."""
        dead = [p for p in self.procs.values() if not p.alive() and p.name not in self.exit_codes
                and p.name not in self.down and p.name != LIVE_PROCESS]
        from smc_control.bags import BUDGET_REACHED_EXIT, STORAGE_FAILED_EXIT

        for p in dead:
            if p.name not in (topics.RECORDER_NODE, COMPOSED_PROCESS):
                continue
            lines = [line for line in p.log_tail(40).splitlines() if line.startswith("recorder: ")]
            if p.returncode == STORAGE_FAILED_EXIT:
                self.storage_failure = lines[-1] if lines else f"the recorder could not write {self.bag}"
                raise ExperimentError(self.storage_failure)
            if p.returncode == BUDGET_REACHED_EXIT:
                self.budget_stop = lines[-1] if lines else f"the bag {self.bag} reached the recorder's max_bag_bytes"
                raise ExperimentError(self.budget_stop)
        if dead:
            lines = [f"node {p.name} exited with code {p.returncode}; last log lines ({p.log_path}):\n"
                     f"{p.log_tail(12)}" for p in dead]
            raise ExperimentError("\n".join(lines))

    def wait_for_origin(self, timeout_s: float | None = None) -> int:
        """Wait until every node is up and the recorder is subscribed to every topic, then give the reference
        node the origin (now + ``start_delay_s``, ROS time) and wait for its first preview; returns the origin
        (ns). ExperimentError on a timeout (naming what is missing) or if a node dies."""
        mon = self._mon()
        limit = self.spec.origin_timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + limit
        if mon.origin_ns is None and not self._start_sent:
            while missing := mon.missing(self.spec.record):
                self._check_lockstep(started=False)
                self.check_alive()
                self._check_not_doubled(mon)
                if time.monotonic() > deadline:
                    raise ExperimentError(f"the nodes were not ready within {limit:g} s: no {', '.join(missing)} "
                                          f"(logs in {self.run_dir / 'logs'})")
                mon.spin(0.05)
            self._check_not_doubled(mon)
            self._check_lockstep(started=False)
            start_ns = LOCKSTEP_START_NS if self.spec.lockstep else mon.now_ns()
            origin = start_ns + round(self.spec.start_delay_s * 1e9)
            answer = mon.set_parameters(topics.REFERENCE_NODE, {"start_time_ns": origin},
                                        timeout_s=max(1.0, deadline - time.monotonic()))
            if not answer[0][0]:
                raise ExperimentError(f"the reference node refused the origin: {answer[0][1]}")
            self._start_sent = True
        while mon.origin_ns is None:
            self._check_lockstep(started=False)
            self.check_alive()
            if time.monotonic() > deadline:
                raise ExperimentError(f"no reference preview within {limit:g} s (logs in {self.run_dir / 'logs'})")
            mon.spin(0.05)
        mon.clock_advanced_at = time.monotonic()  # the stall bound counts from the first sample
        return mon.origin_ns

    def _check_lockstep(self, started: bool) -> None:
        """Lockstep: one experiment per record (a foreign publisher marks the bag and stops the run with
        ForeignSourceError), and after the origin (``started``) sim time that moves (:mod:`.lockstep`)."""
        if not self.spec.lockstep:
            return
        mon = self._mon()
        found = lockstep.foreign_sources(mon)
        if found:
            self.foreign = "; ".join(found)
            lockstep.stop_for_foreign(mon, found, record=self.spec.record)
        if started:
            lockstep.check_stall(mon, self.run_dir / "logs")

    def _check_not_doubled(self, mon: _Monitor) -> None:
        """OccupiedError if an experiment node's name appears twice in the namespace: another experiment that
        discovery had not shown before the start (the origin is never given to a graph of two experiments)."""
        names = {mon.fqn(n) for n in NODE_MODULES}
        seen = mon.nodes_in_namespace()
        doubled = sorted({n for n in seen if n in names and seen.count(n) > 1})
        if doubled:
            raise OccupiedError(f"another experiment is running in namespace {mon.namespace}: {', '.join(doubled)} "
                                "twice on the graph; stopped before the origin (choose another --namespace or "
                                "--domain-id)")

    @property
    def origin_ns(self) -> int | None:
        return self.monitor.origin_ns if self.monitor else None

    def experiment_time(self) -> float:
        """Now, in experiment time (s); NaN before the origin is known."""
        mon = self._mon()
        if mon.origin_ns is None:
            return math.nan
        return (mon.now_ns() - mon.origin_ns) * 1.0e-9

    def wait_until(self, t_s: float) -> None:
        """Spin until experiment time ``t_s`` (the origin must be known)."""
        mon = self._mon()
        if mon.origin_ns is None:
            self.wait_for_origin()
        while True:
            now = self.experiment_time()
            while self._due and self._due[0][0] <= now:
                self._fault_step(*self._due.pop(0))
                now = self.experiment_time()
            left = t_s - now
            if left <= 0.0:
                return
            self._check_lockstep(started=True)
            self.check_alive()
            next_fault = self._due[0][0] - now if self._due else math.inf
            mon.spin(max(0.0, min(left, 0.1, next_fault)))

    def _fault_step(self, t_s: float, phase: str, fault: FaultSpec) -> None:
        """Do one step of a fault (inject it, continue a stopped node, start a killed one again); publish it.

        The step's time is taken just before its signal is sent, and a stop or restart lasts its duration from
        there (a late step, on a loaded machine, is not shortened)."""
        proc = self.procs[fault.node]
        t_exp_s, wall_ns = self.experiment_time(), self._mon().now_ns()
        if phase == "inject" and fault.action == "stop":
            proc.send(signal.SIGSTOP)
            self.stopped.add(fault.node)
            self._plan(t_exp_s + fault.duration_s, "continue", fault)
        elif phase == "inject":  # kill, restart
            self.down.add(fault.node)
            proc.send(signal.SIGKILL)
            if fault.action == "restart":
                self._plan(t_exp_s + fault.duration_s, "restart", fault)
        elif phase == "continue":
            proc.send(signal.SIGCONT)
            self.stopped.discard(fault.node)
        else:  # restart: the old process is reaped first (it was SIGKILLed), then the node starts anew
            proc.wait(5.0)
            proc.close_log()
            self.exit_codes[f"{fault.node}#{self._restarts}"] = int(proc.returncode or 0)
            self._restarts += 1
            clean_dead_dds_segments()
            proc = self.procs[fault.node] = self._start_node(fault.node, self.run_dir / f"restart_{self._restarts}")
            self.down.discard(fault.node)
        record = {"node": fault.node, "action": fault.action, "phase": phase, "fault": fault.text, "t_s": t_s,
                  "t_exp_s": t_exp_s, "wall_ns": wall_ns, "pid": proc.pid}
        self.fault_log.append(record)
        self._mon().publish_fault(record)

    def _plan(self, t_s: float, phase: str, fault: FaultSpec) -> None:
        self._due.append((t_s, phase, fault))
        self._due.sort(key=lambda e: e[0])

    def set_parameters(self, node: str, values: Mapping[str, Any]) -> list[tuple[bool, str]]:
        """Set parameters of a running node in one call; (successful, reason) per parameter."""
        return self._mon().set_parameters(node, values)

    def get_parameters(self, node: str, names: Sequence[str]) -> dict[str, Any]:
        return self._mon().get_parameters(node, names)

    def finish(self, timeout_s: float = 60.0) -> None:
        """Lockstep: wait until the plant has made its ``lockstep_steps`` and holds (the monitor's sim clock at the
        last sample), then until the reference has published its last previews (0.5 s of wall time without a new
        one: a busy reference can see the last /clock late), which also leaves time for the last answer and the
        recorder; so the bag does not depend on when the nodes are stopped. Real time: nothing to wait for."""
        if not self.spec.lockstep:
            return
        mon = self._mon()
        steps = int(self.params[topics.PLANT_NODE].get("lockstep_steps", 0)) or lockstep_steps(self.spec, self.params)
        end_ns = LOCKSTEP_START_NS + steps * self._period_ns()
        deadline = time.monotonic() + timeout_s
        while mon.now_ns() < end_ns:
            self._check_lockstep(started=True)
            self.check_alive()
            if time.monotonic() > deadline:
                raise ExperimentError(f"lockstep: sim time {mon.now_ns()} ns did not reach {end_ns} ns within "
                                      f"{timeout_s:g} s")
            mon.spin(0.05)
        self.finished_wall_s = time.monotonic()
        self.lockstep_sim_s = (end_ns - LOCKSTEP_START_NS) * 1.0e-9
        quiet_deadline = time.monotonic() + 10.0
        while True:
            seen = mon.previews_seen
            mon.spin(0.5)
            if mon.previews_seen == seen or time.monotonic() > quiet_deadline:
                break
        self._check_lockstep(started=True)

    def _period_ns(self) -> int:
        return lockstep_period_ns(self.params)

    def stop_node(self, name: str) -> int:
        """Stop one node now (SIGINT first); its exit code. Only with one process per node."""
        if name not in self.procs:
            raise ExperimentError(f"node {name} has no process of its own (composed: {sorted(self.procs)})")
        code = stop_processes([self.procs[name]])[name]
        self.exit_codes[name] = code
        return code

    def stop(self) -> dict[str, int]:
        """Stop every node: the loop's nodes first, the recorder last (it closes the bag); exit codes."""
        if not self._released:  # stopped during the watch (a signal): the processes end at their gates
            self._cancel_gated()
        for name in list(self.stopped):  # a stopped process cannot act on SIGINT
            self.procs[name].send(signal.SIGCONT)
        self.stopped.clear()
        for group in ((LIVE_PROCESS,), *STOP_ORDER, (COMPOSED_PROCESS,)):
            running = [self.procs[n] for n in group if n in self.procs and n not in self.exit_codes]
            if running:
                holds_bag = group[0] in (topics.RECORDER_NODE, COMPOSED_PROCESS)
                self.exit_codes.update(stop_processes(running, sigint_wait_s=8.0 if holds_bag else 5.0))
        if self.monitor is not None:
            self.monitor.close()
            self.monitor = None
        if self._lock is not None:
            self._lock.release()
            self._lock = None
        return dict(self.exit_codes)

    def _mon(self) -> _Monitor:
        if self.monitor is None:
            raise ExperimentError("the experiment is not running")
        return self.monitor
