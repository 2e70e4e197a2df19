"""``smc run`` and ``smc demo``: a scenario through the ROS 2 nodes, recorded to a bag, with its metrics.

    smc run [--plant egr] [--law super_twisting] [--surface s2] [--trajectory egr_benchmark] [--duration S]
            [--bag DIR] [--run-dir DIR] [--param NODE.NAME=VALUE ...] [--domain-id N] [--namespace NS]
            [--params-file FILE] [--start-delay S] [--fault NODE:ACTION@T ...] [--live [HOST:]PORT]
    smc demo [--duration S] [--domain-id N] [--param NODE.NAME=VALUE ...]

``smc run`` starts the recorder, plant, controller and reference nodes in one process on one executor (the
composed bench, :mod:`smc_control.nodes.bench_node`; ``--separate``: one process per node, as ``ros2 run`` starts
them, and what ``--fault`` needs) with the same interpreter,
logs and ``params.yaml`` in the run folder (``--run-dir``, by default ``<bag>_run`` next to the bag), waits for
the experiment time origin, lets the experiment run ``--duration`` seconds of experiment time (default: the
trajectory's own length), stops the nodes (SIGINT, then SIGTERM/SIGKILL as fallback; the recorder last), checks
the bag and prints the plant's timing and the run's metrics (also written to ``<run>/metrics.json``).

``--lockstep``: the deterministic sim-time mode (docs/timing.md): the plant publishes ``/clock`` and advances one
period only when the answer to its current sample has arrived; two runs give the same bag; the speed against real
time is printed.

``smc demo`` is ``smc run`` of the EGR benchmark with super-twisting on S2, in ``runs/<timestamp>/`` (the bag in
``runs/<timestamp>/bag``).

``--fault NODE:ACTION@T`` (repeatable; :mod:`smc_control.fault_plan`): at experiment time T, ``kill`` the
node (SIGKILL), ``stop:D`` it (SIGSTOP, SIGCONT D s later) or ``restart[:D]`` it (SIGKILL, started again D s
later); NODE is plant, controller or reference. The run records on through the fault (an exit the user asked for
is no failure), the bag records each fault on ``/smc_run/faults``, and ``smc analyze`` reports the watchdog's
trip latency, the time until the plant is safe and the recovery time of each.

Supervision: SIGINT (Ctrl-C), SIGTERM (a kill, a CI timeout) and SIGHUP (a closed terminal) stop the run the same
way: the loop's nodes first, the recorder last (it closes the bag), the bag checked; further signals during the
stop are ignored (the stop escalates on its own). The nodes die with ``smc run`` even when it is killed with
SIGKILL (Linux ``PR_SET_PDEATHSIG``: the loop's nodes get SIGKILL, the recorder SIGTERM and closes the bag).

``--live [HOST:]PORT`` (no value: 127.0.0.1:8765; loopback unless a HOST is named) starts the live view beside
the nodes (:mod:`smc_control.nodes.live_node`, docs/live.md): Foxglove or Lichtblick connect to
``ws://HOST:PORT`` to watch the run and set the nodes' parameters; the run needs no client, and an address that
cannot be listened on is refused before anything starts.

``NODE`` in ``--param`` is ``plant``, ``controller`` or ``reference``; names and values are checked against the
node's schema before anything starts (``smc param list NODE`` on a running node shows them all).

Parameters file: ``--params-file FILE`` (ROS 2 format: ``/**`` and node sections, as ``ros2 run ... --ros-args
--params-file`` reads it) is read and checked before anything starts: a missing file, broken YAML or a section
naming no node of the experiment exit 2 with one line; a value of the wrong type or out of range exits 2 naming
it; a key a node does not declare is ignored with one warning naming it (as the node itself does). The file is
passed to every node before the experiment's own (which holds its values with the ``--param`` entries over them),
so ``--param`` entries win over it.

Namespace: ``--namespace NS`` runs every node as ``/NS/<node>`` (``-r __ns:=/NS``): the topics are ``/NS/...``
and the bag holds this bench's topics only; a bench already running in that namespace on the domain is refused
(exit 2, naming its nodes). Benches in different namespaces (or domains) run side by side.

Domain: ``--domain-id``, else ``ROS_DOMAIN_ID`` from the environment, else ROS's default (0). DDS discovery
stays on localhost unless ``ROS_AUTOMATIC_DISCOVERY_RANGE`` says otherwise.

Exit codes: 0 the run completed and the bag is whole (it opens, and ``/joint_states`` and ``/controller/state``
are in it); 1 the run failed (a node died unasked, no origin, a broken bag, the bag reached the recorder's budget
``max_bag_bytes``: one line names it and ``--param recorder.max_bag_bytes=BYTES``, the bag is closed whole and
checked, its metrics cover what was recorded); 2 a name, parameter, fault or output
path was refused, before any node started (the message lists what is accepted); 128 + N the run was stopped by
signal N (130 SIGINT, 129 SIGHUP, 143 SIGTERM) after the nodes were stopped and the bag closed and checked.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import json
import math
import os
import signal
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from smc_control.json_safe import json_safe
from smc_control.live import DEFAULT_ADDRESS, DEFAULT_PORT, parse_address
from smc_msgs_py import topics
from smc_msgs_py.environment import TRANSPORT_ENV, apply_defaults
from smc_msgs_py.errors import RefusedError, SmcError
from smc_msgs_py.schema import ParameterError

__all__ = ["REQUIRED_TOPICS", "STOP_SIGNALS", "StopSignalError", "demo_main", "main", "run_experiment"]

REQUIRED_TOPICS = (topics.JOINT_STATES, topics.CONTROLLER_STATE)
DEFAULT_COMPOSED = True
"""``--composed`` or ``--separate`` when neither is given (docs/timing.md: what each costs; composed measured
better here on CPU and fresh commands, at the same rate)."""
TAIL_S = 0.05
"""Experiment time run past ``duration`` so that the last sample is in the bag before the nodes stop."""
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class StopSignalError(SmcError):
    """A stop signal arrived while the run was going (raised from the signal handler)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class _Supervisor:
    """The run's handler of :data:`STOP_SIGNALS`: the first raises :class:`StopSignalError` while the run goes;
    any signal after that, or once the nodes are being stopped, is only remembered (a stop must not be cut short)."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.stopping = False

    def __call__(self, signum: int, frame: object) -> None:
        first = self.signum is None
        if first:
            self.signum = signum
        if first and not self.stopping:
            self.stopping = True
            raise StopSignalError(signum)

    @contextlib.contextmanager
    def installed(self) -> Iterator[_Supervisor]:
        old = {sig: signal.signal(sig, self) for sig in STOP_SIGNALS}
        try:
            yield self
        finally:
            for sig, handler in old.items():
                signal.signal(sig, handler)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        self.print_usage(sys.stderr)
        print(f"{self.prog}: {message}", file=sys.stderr)
        raise SystemExit(2)


def _parser(prog: str, demo: bool) -> argparse.ArgumentParser:
    p = _Parser(prog=prog, description=__doc__.split("\n\n")[0] if __doc__ else None)
    if not demo:
        from smc_control.laws import LAWS
        from smc_plant_sim.registry import PLANTS, TRAJECTORIES

        p.add_argument("--plant", default="egr", help=f"plant model: one of {', '.join(PLANTS)} (default egr)")
        p.add_argument("--law", default=None,
                       help=f"control law: one of {', '.join(LAWS)} (default: the --params-file's, else "
                            "super_twisting)")
        p.add_argument("--surface", default="s2", help="sliding variable s1 or s2 (default s2)")
        p.add_argument("--trajectory", default="egr_benchmark",
                       help=f"reference trajectory: one of {', '.join(TRAJECTORIES)} (default egr_benchmark)")
        p.add_argument("--bag", type=Path, default=None, help="bag folder to create (default runs/<time>/bag)")
        p.add_argument("--run-dir", type=Path, default=None, help="folder of logs and params (default <bag>_run)")
    p.add_argument("--duration", type=float, default=None, help="experiment time to run (s; default: trajectory)")
    p.add_argument("--param", action="append", default=[], metavar="NODE.NAME=VALUE",
                   help="a node parameter, e.g. controller.lambda_per_s=50 (repeatable)")
    p.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID of the nodes (default: environment)")
    p.add_argument("--params-file", type=Path, default=None, metavar="FILE",
                   help="a ROS 2 parameters file for the nodes (sections by node name, /** for all); checked "
                        "before anything starts, --param entries win over it")
    p.add_argument("--namespace", default="/", metavar="NS",
                   help="ROS namespace of every node of the bench (default: the root); benches in different "
                        "namespaces run side by side on one domain (docs/runtime.md)")
    p.add_argument("--start-delay", type=float, default=1.0,
                   help="time between the first plant sample and the origin (s, default 1)")
    p.add_argument("--rt-priority", type=int, default=None, metavar="N",
                   help="SCHED_FIFO priority of the node processes, 0 = none (default: $SMC_RT_PRIORITY, else "
                        f"{DEFAULT_RT_PRIORITY} where the system permits it; docs/timing.md)")
    p.add_argument("--fault", action="append", default=[], metavar="NODE:ACTION@T",
                   help="inject a fault at experiment time T (s): NODE:kill@T, NODE:stop:D@T, NODE:restart[:D]@T; "
                        "NODE plant, controller or reference (repeatable)")
    p.add_argument("--lockstep", action="store_true",
                   help="deterministic sim-time mode: the plant advances one period per answered sample "
                        "(docs/timing.md)")
    p.add_argument("--live", nargs="?", const=f"{DEFAULT_ADDRESS}:{DEFAULT_PORT}", default=None,
                   metavar="[HOST:]PORT",
                   help="serve the run over the Foxglove WebSocket protocol (default "
                        f"{DEFAULT_ADDRESS}:{DEFAULT_PORT}; docs/live.md)")
    form = p.add_mutually_exclusive_group()
    form.add_argument("--composed", dest="composed", action="store_true", default=None,
                      help="every node in one process on one executor, as a component container holds them"
                           + (" (default, unless --fault)" if DEFAULT_COMPOSED else ""))
    form.add_argument("--separate", dest="composed", action="store_false", default=None,
                      help="one process per node, as `ros2 run` starts them"
                           + ("" if DEFAULT_COMPOSED else " (default)"))
    return p


def _timestamp() -> str:
    return _dt.datetime.now().strftime("%Y%m%d-%H%M%S")


def _domain(arg: int | None) -> int | None:
    if arg is not None:
        if not 0 <= arg <= 232:
            raise ParameterError(f"--domain-id {arg}: accepted 0 to 232")
        return arg
    env = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not env:
        return None
    try:
        return int(env)
    except ValueError:
        raise ParameterError(f"ROS_DOMAIN_ID={env!r} is not an integer") from None


def run_experiment(spec: Any, *, out: Any = sys.stdout) -> int:
    """Run ``spec`` (an :class:`~smc_control.runtime.spec.ExperimentSpec`); prints progress and results.

    Returns the exit code (0 whole bag, 1 failure, 128 + N stopped by signal N). ParameterError propagates (the
    caller turns it into 2); it is raised before any node starts.
    """
    with _Supervisor().installed() as supervisor:
        try:
            return _run_supervised(spec, out, supervisor)
        except StopSignalError as stop:  # before any node started
            _say(out, f"smc run: stopped by {stop} before the nodes started")
            return 128 + stop.signum


def _say(out: Any, text: str) -> None:
    """Print, never failing: after SIGHUP the terminal may be gone (EIO), and the bag still has to be closed."""
    with contextlib.suppress(OSError, ValueError):
        print(text, file=out, flush=True)


def _run_supervised(spec: Any, out: Any, supervisor: _Supervisor) -> int:
    from smc_control.runtime.errors import ExperimentError
    from smc_control.runtime.experiment import Experiment
    from smc_control.runtime.spec import check_output_paths
    from smc_control.simulator import make_trajectory
    from smc_msgs_py.schema import fields_of
    from smc_plant_sim.registry import plant_class, trajectory_class

    exp = Experiment(spec)
    check_output_paths(spec)
    ref_params = exp.params[topics.REFERENCE_NODE]
    traj_fields = {f.name for f in fields_of(trajectory_class(spec.trajectory).params_type)}
    n_joints = len(plant_class(spec.plant).controlled_joints)
    trajectory = make_trajectory(spec.trajectory, {k: v for k, v in ref_params.items() if k in traj_fields},
                                 n_joints=n_joints)
    duration = float(spec.duration_s) if spec.duration_s is not None else float(trajectory.duration_s)
    late = [f.text for f in spec.faults if f.t_s >= duration]
    if late:
        raise ParameterError(f"--fault {late[0]}: after the end of the run ({duration:g} s)")
    form = "one process" if spec.composed else "one process per node"
    if exp.transport == "udp" and os.environ.get(TRANSPORT_ENV, "").strip() == "shm":
        form += ", DDS over UDP on 127.0.0.1 (a fault run: no shared memory, docs/safety.md)"
    _say(out, f"smc run: {spec.plant} / {spec.law} on {spec.surface} / {spec.trajectory}, {duration:g} s, {form}; "
              f"bag {spec.bag}; logs {exp.run_dir / 'logs'}")
    failure = ""
    origin_ns = None
    try:
        exp.start()
        origin_ns = exp.wait_for_origin()
        _say(out, f"smc run: experiment running (origin {origin_ns} ns)")
        started = time.monotonic()
        exp.wait_until(duration + TAIL_S)
        exp.finish()
        if spec.lockstep and exp.finished_wall_s is not None:
            wall = exp.finished_wall_s - started
            sim = exp.lockstep_sim_s
            print(f"smc run: lockstep: {sim:.3f} s of experiment time in {wall:.3f} s of wall time "
                  f"({sim / wall:.2f} x real time)", file=out, flush=True)
    except ExperimentError as err:
        failure = str(err)
    except (StopSignalError, KeyboardInterrupt):
        pass  # the supervisor knows the signal
    except RuntimeError:
        # the signal came while rclpy's executor was calling back into Python: its C++ layer replaced the handler's
        # StopSignalError by "Unable to convert call argument" (seen for about 1 SIGHUP in 9)
        if not supervisor.stopping:
            raise
    finally:
        supervisor.stopping = True
        codes = exp.stop()
    for record in exp.fault_log:
        _say(out, f"smc run: fault {record['fault']} {record['phase']} at t = {record['t_exp_s']:.3f} s")
    faulted = {f.node for f in spec.faults}
    bad = {n: c for n, c in codes.items() if c != 0 and n.partition("#")[0] not in faulted}
    if exp.storage_failure:  # one line says it all, and how to get the bag back
        _say(out, f"smc run: run failed: {exp.storage_failure}")
        return 128 + supervisor.signum if supervisor.signum is not None else 1
    if exp.budget_stop:  # the recorder's one line names the budget; its exit code says nothing more
        from smc_control.bags import BUDGET_REACHED_EXIT

        bad = {n: c for n, c in bad.items() if c != BUDGET_REACHED_EXIT}
    if bad:
        _say(out, f"smc run: node exit codes {bad} (logs in {exp.run_dir / 'logs'})")
    if failure:
        _say(out, f"smc run: run failed: {failure}")
    stopped_by = supervisor.signum
    if stopped_by is not None:
        _say(out, f"smc run: stopped by {signal.Signals(stopped_by).name}; nodes stopped "
                  f"({', '.join(f'{n} {c}' for n, c in codes.items())})")
    code = _finish(spec, exp, out, duration, origin_ns, codes, trajectory, bool(failure))
    return 128 + stopped_by if stopped_by is not None else code


def _finish(spec: Any, exp: Any, out: Any, duration: float, origin_ns: int | None, codes: dict[str, int],
            trajectory: Any, failed: bool) -> int:
    """The bag checked, timing and metrics printed and written; the exit code (0 or 1)."""
    from smc_control import bags

    if not spec.record:
        return 1 if failed else 0
    with contextlib.ExitStack() as held:
        # the bag opened once for the check, the timing and the metrics (a bag that does not open: check_bag says so)
        with contextlib.suppress(bags.BagError):
            held.enter_context(bags.held_open(spec.bag))
        return _report(spec, exp, out, duration, origin_ns, codes, trajectory, failed)


def _report(spec: Any, exp: Any, out: Any, duration: float, origin_ns: int | None, codes: dict[str, int],
            trajectory: Any, failed: bool) -> int:
    from smc_control import bags
    from smc_control.runtime import results

    report = bags.check_bag(spec.bag, [topics.in_namespace(t, spec.namespace) for t in REQUIRED_TOPICS])
    _say(out, report.summary())
    if not report.ok:
        return 1
    if getattr(exp, "foreign", ""):  # lockstep: the record holds another source's samples (or time)
        _say(out, "smc run: no timing or metrics: the bag holds samples of a foreign publisher (marked on "
                  f"{topics.in_namespace('/smc_run/faults', spec.namespace)})")
        return 1
    summary: dict[str, Any] = {"bag": str(spec.bag), "duration_s": duration, "origin_ns": origin_ns,
                               "plant": spec.plant, "law": spec.law, "surface": spec.surface,
                               "trajectory": spec.trajectory, "node_exit_codes": codes,
                               "faults": exp.fault_log}
    recorder_faults = bags.read_recorder_faults(spec.bag, spec.namespace)
    if recorder_faults:
        summary["recorder_faults"] = recorder_faults
    for record in recorder_faults:
        if record.get("fault") == "message_oversized":
            _say(out, f"smc run: recorder refused {record.get('refused')} oversized messages on {record.get('topic')} "
                      f"(largest {record.get('largest_bytes')} bytes, max_message_bytes "
                      f"{record.get('max_message_bytes')})")
    try:
        from smc_plant_sim.registry import PLANT_JOINTS

        timing = results.plant_timing(spec.bag, (0.0, duration), origin_ns, namespace=spec.namespace,
                                      joint_names=PLANT_JOINTS.get(spec.plant))
        _say(out, timing.text())
        summary["plant_timing"] = timing.__dict__
        # the same alignment and metrics as `smc analyze` (one implementation for a bag's numbers)
        from smc_control.analysis.align import load_run

        metrics = load_run(spec.bag, segments=trajectory.segments(), t_max_s=duration,
                           namespace=spec.namespace).metrics()
        metrics.pop("segments", None)
    except (bags.BagError, ValueError, KeyError) as err:
        _say(out, f"smc run: metrics unavailable: {err}")
        if recorder_faults:  # what the recorder refused is in the summary all the same
            (exp.run_dir / "metrics.json").write_text(json.dumps(json_safe(summary), indent=2) + "\n")
        return 1
    summary["metrics"] = metrics
    _say(out, f"metrics (0 <= t <= {duration:g} s):")
    _say(out, results.summary(metrics))
    (exp.run_dir / "metrics.json").write_text(json.dumps(json_safe(summary), indent=2) + "\n")
    return 1 if failed else 0


DEFAULT_RT_PRIORITY = 20
"""The nodes' default SCHED_FIFO priority under ``smc run``/``smc demo``. Measured on the 2-core machine with other
work running: without it 987.6 Hz and 4.1 % of plant steps without a fresh command; with it 998.4 Hz and 0.21 %
(10 s EGR benchmark runs, docs/timing.md). Applied only where the system permits (root or CAP_SYS_NICE)."""


def set_rt_priority(requested: int | None) -> None:
    """Hand the priority to the node processes (they apply it before rclpy starts: node_util)."""
    from smc_msgs_py.realtime import RT_PRIORITY_ENV

    if requested is None:
        if os.environ.get(RT_PRIORITY_ENV, "").strip():
            return
        requested = DEFAULT_RT_PRIORITY if _fifo_permitted() else 0
    if not 0 <= requested <= 99:
        raise ParameterError(f"--rt-priority {requested}: accepted 0 (none) to 99")
    os.environ[RT_PRIORITY_ENV] = str(requested)


def _fifo_permitted() -> bool:
    try:
        return os.sched_get_priority_max(os.SCHED_FIFO) > 0 and (os.geteuid() == 0 or _has_rt_limit())
    except (AttributeError, OSError):
        return False


def _has_rt_limit() -> bool:
    import resource

    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    return soft >= DEFAULT_RT_PRIORITY


def _run(argv: Sequence[str] | None, demo: bool) -> int:
    from smc_control.fault_plan import parse_faults
    from smc_control.runtime.spec import ExperimentSpec, parse_overrides

    apply_defaults()
    prog = "smc demo" if demo else "smc run"
    args = _parser(prog, demo).parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        if args.duration is not None and not (args.duration > 0.0 and math.isfinite(args.duration)):
            raise ParameterError(f"--duration {args.duration}: must be a positive number of seconds")
        if not (args.start_delay >= 0.0 and math.isfinite(args.start_delay)):
            raise ParameterError(f"--start-delay {args.start_delay}: must be >= 0 s")
        domain = _domain(args.domain_id)
        try:
            namespace = topics.check_namespace(args.namespace)
        except ValueError as err:
            raise ParameterError(f"--namespace: {err}") from None
        overrides = parse_overrides(args.param)
        faults = parse_faults(args.fault)
        if faults and args.composed:
            raise ParameterError("--fault needs a process per node: leave out --composed")
        composed = (DEFAULT_COMPOSED and not faults) if args.composed is None else args.composed
        live_at = parse_address(args.live) if args.live is not None else None
        set_rt_priority(args.rt_priority)
        if demo:
            run_dir = Path("runs") / _timestamp()
            spec = ExperimentSpec(bag=run_dir / "bag", run_dir=run_dir, duration_s=args.duration,
                                  params=overrides, domain_id=domain, start_delay_s=args.start_delay,
                                  lockstep=args.lockstep, namespace=namespace, faults=faults, composed=composed,
                                  live=live_at)
        else:
            bag = args.bag
            run_dir = args.run_dir
            if bag is None:
                run_dir = run_dir or Path("runs") / _timestamp()
                bag = run_dir / "bag"
            spec = ExperimentSpec(plant=args.plant, law=args.law or "super_twisting", surface=args.surface,
                                  trajectory=args.trajectory,
                                  duration_s=args.duration, bag=bag, run_dir=run_dir, params=overrides,
                                  domain_id=domain, start_delay_s=args.start_delay, lockstep=args.lockstep,
                                  namespace=namespace, faults=faults, composed=composed, live=live_at)
        if args.params_file is not None:
            from dataclasses import replace

            from smc_control.runtime.spec import read_user_params_file

            spec = replace(spec, params_file=args.params_file)
            from_file, warnings = read_user_params_file(spec, args.params_file)
            for line in warnings:
                print(f"{prog}: warning: {line}", file=sys.stderr)
            merged = {node: {**from_file.get(node, {}), **spec.params.get(node, {})}
                      for node in {*from_file, *spec.params}}
            spec = replace(spec, params={k: v for k, v in merged.items() if v})
            file_law = from_file.get(topics.CONTROLLER_NODE, {}).get("law")
            if not demo and args.law is None and file_law:  # the file's law, as smc sim takes it
                spec = replace(spec, law=str(file_law))
        code = run_experiment(spec)
    except RefusedError as err:
        print(f"{prog}: {err}", file=sys.stderr)
        return 2
    if demo and code == 0:
        print(f"smc demo: bag in {spec.bag}, logs and metrics.json in {spec.resolved_run_dir()}")
    return code


def main(argv: Sequence[str] | None = None) -> int:
    """``smc run``."""
    return _run(argv, demo=False)


def demo_main(argv: Sequence[str] | None = None) -> int:
    """``smc demo``: the EGR benchmark, super-twisting on S2."""
    return _run(argv, demo=True)


if __name__ == "__main__":
    sys.exit(main())
