"""``smc run`` and ``smc demo``: a scenario through the ROS 2 nodes, recorded to a bag, with its metrics.

    smc run [--plant egr] [--law super_twisting] [--surface s2] [--trajectory egr_benchmark] [--duration S]
            [--bag DIR] [--run-dir DIR] [--param NODE.NAME=VALUE ...] [--domain-id N] [--start-delay S]
    smc demo [--duration S] [--domain-id N] [--param NODE.NAME=VALUE ...]

``smc run`` starts the recorder, plant, controller and reference nodes as separate processes (same interpreter,
logs and ``params.yaml`` in the run folder: ``--run-dir``, by default ``<bag>_run`` next to the bag), waits for
the experiment time origin, lets the experiment run ``--duration`` seconds of experiment time (default: the
trajectory's own length), stops the nodes (SIGINT, then SIGTERM/SIGKILL as fallback; the recorder last), checks
the bag and prints the plant's timing and the run's metrics (also written to ``<run>/metrics.json``).

``--lockstep``: the deterministic sim-time mode (docs/timing.md): the plant publishes ``/clock`` and advances one
period only when the answer to its current sample has arrived; two runs give the same bag; the speed against real
time is printed.

``smc demo`` is ``smc run`` of the EGR benchmark with super-twisting on S2, in ``runs/<timestamp>/`` (the bag in
``runs/<timestamp>/bag``).

``NODE`` in ``--param`` is ``plant``, ``controller`` or ``reference``; names and values are checked against the
node's schema before anything starts (``smc param list NODE`` on a running node shows them all).

Domain: ``--domain-id``, else ``ROS_DOMAIN_ID`` from the environment, else ROS's default (0). DDS discovery
stays on localhost unless ``ROS_AUTOMATIC_DISCOVERY_RANGE`` says otherwise.

Exit codes: 0 the run completed and the bag is whole (it opens, and ``/joint_states`` and ``/controller/state``
are in it); 1 the run failed (a node died, no origin, a broken bag); 2 a name or parameter was refused (the
message lists what is accepted).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from smc_msgs_py import topics
from smc_msgs_py.environment import apply_defaults
from smc_msgs_py.schema import ParameterError

__all__ = ["REQUIRED_TOPICS", "demo_main", "main", "run_experiment"]

REQUIRED_TOPICS = (topics.JOINT_STATES, topics.CONTROLLER_STATE)
DEFAULT_COMPOSED = False
"""``--composed`` or ``--separate`` when neither is given (docs/timing.md: what each costs)."""
TAIL_S = 0.05
"""Experiment time run past ``duration`` so that the last sample is in the bag before the nodes stop."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        self.print_usage(sys.stderr)
        print(f"{self.prog}: {message}", file=sys.stderr)
        raise SystemExit(2)


def _parser(prog: str, demo: bool) -> argparse.ArgumentParser:
    p = _Parser(prog=prog, description=__doc__.split("\n\n")[0] if __doc__ else None)
    if not demo:
        p.add_argument("--plant", default="egr", help="plant model (default egr)")
        p.add_argument("--law", default="super_twisting", help="control law (default super_twisting)")
        p.add_argument("--surface", default="s2", help="sliding variable s1 or s2 (default s2)")
        p.add_argument("--trajectory", default="egr_benchmark", help="reference trajectory (default egr_benchmark)")
        p.add_argument("--bag", type=Path, default=None, help="bag folder to create (default runs/<time>/bag)")
        p.add_argument("--run-dir", type=Path, default=None, help="folder of logs and params (default <bag>_run)")
    p.add_argument("--duration", type=float, default=None, help="experiment time to run (s; default: trajectory)")
    p.add_argument("--param", action="append", default=[], metavar="NODE.NAME=VALUE",
                   help="a node parameter, e.g. controller.lambda_per_s=50 (repeatable)")
    p.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID of the nodes (default: environment)")
    p.add_argument("--start-delay", type=float, default=1.0,
                   help="time between the first plant sample and the origin (s, default 1)")
    p.add_argument("--rt-priority", type=int, default=None, metavar="N",
                   help="SCHED_FIFO priority of the node processes, 0 = none (default: $SMC_RT_PRIORITY, else "
                        f"{DEFAULT_RT_PRIORITY} where the system permits it; docs/timing.md)")
    p.add_argument("--lockstep", action="store_true",
                   help="deterministic sim-time mode: the plant advances one period per answered sample "
                        "(docs/timing.md)")
    form = p.add_mutually_exclusive_group()
    form.add_argument("--composed", dest="composed", action="store_true", default=DEFAULT_COMPOSED,
                      help="every node in one process on one executor, as a component container holds them"
                           + (" (default)" if DEFAULT_COMPOSED else ""))
    form.add_argument("--separate", dest="composed", action="store_false",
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
    """Run ``spec`` (an :class:`~smc_control.runtime.experiment.ExperimentSpec`); prints progress and results.

    Returns the exit code (0 whole bag, 1 failure). ParameterError propagates (the caller turns it into 2).
    """
    from smc_control import bags
    from smc_control.runtime import results
    from smc_control.runtime.experiment import Experiment, ExperimentError
    from smc_control.scenario import make_trajectory
    from smc_msgs_py.schema import fields_of
    from smc_plant_sim.registry import plant_class, trajectory_class

    if spec.record and Path(spec.bag).exists():
        raise ParameterError(f"bag folder {spec.bag} exists already; rosbag2 bags are never overwritten")
    exp = Experiment(spec)
    ref_params = exp.params[topics.REFERENCE_NODE]
    traj_fields = {f.name for f in fields_of(trajectory_class(spec.trajectory).params_type)}
    n_joints = len(plant_class(spec.plant).controlled_joints)
    trajectory = make_trajectory(spec.trajectory, {k: v for k, v in ref_params.items() if k in traj_fields},
                                 n_joints=n_joints)
    duration = float(spec.duration_s) if spec.duration_s is not None else float(trajectory.duration_s)
    form = "one process" if spec.composed else "one process per node"
    print(f"smc run: {spec.plant} / {spec.law} on {spec.surface} / {spec.trajectory}, {duration:g} s, {form}; "
          f"bag {spec.bag}; logs {exp.run_dir / 'logs'}", file=out, flush=True)
    failure = ""
    origin_ns = None
    try:
        exp.start()
        origin_ns = exp.wait_for_origin()
        print(f"smc run: experiment running (origin {origin_ns} ns)", file=out, flush=True)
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
    except KeyboardInterrupt:
        failure = "interrupted"
    finally:
        codes = exp.stop()
    bad = {n: c for n, c in codes.items() if c != 0}
    if bad:
        print(f"smc run: node exit codes {bad} (logs in {exp.run_dir / 'logs'})", file=out)
    if failure:
        print(f"smc run: run failed: {failure}", file=out)
    if not spec.record:
        return 1 if failure else 0
    report = bags.check_bag(spec.bag, REQUIRED_TOPICS)
    print(report.summary(), file=out)
    if not report.ok:
        return 1
    summary: dict[str, Any] = {"bag": str(spec.bag), "duration_s": duration, "origin_ns": origin_ns,
                               "plant": spec.plant, "law": spec.law, "surface": spec.surface,
                               "trajectory": spec.trajectory, "node_exit_codes": codes}
    try:
        timing = results.plant_timing(spec.bag, (0.0, duration), origin_ns)
        print(timing.text(), file=out)
        summary["plant_timing"] = timing.__dict__
        # the same alignment and metrics as `smc analyze` (one implementation for a bag's numbers)
        from smc_control.analysis.align import load_run

        metrics = load_run(spec.bag, segments=trajectory.segments(), t_max_s=duration).metrics()
        metrics.pop("segments", None)
    except (bags.BagError, ValueError, KeyError) as err:
        print(f"smc run: metrics unavailable: {err}", file=out)
        return 1
    summary["metrics"] = metrics
    print(f"metrics (0 <= t <= {duration:g} s):", file=out)
    print(results.summary(metrics), file=out)
    (exp.run_dir / "metrics.json").write_text(json.dumps(_jsonable(summary), indent=2) + "\n")
    return 1 if failure else 0


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "item"):
        return _jsonable(value.item())
    return value


DEFAULT_RT_PRIORITY = 20
"""The nodes' default SCHED_FIFO priority under ``smc run``/``smc demo``. Measured on the 2-core machine with other
work running: without it 987.6 Hz and 4.1 % of plant steps without a fresh command; with it 998.4 Hz and 0.21 %
(10 s EGR benchmark runs, docs/timing.md). Applied only where the system permits (root or CAP_SYS_NICE)."""


def set_rt_priority(requested: int | None) -> None:
    """Hand the priority to the node processes (they apply it before rclpy starts: node_util)."""
    from smc_msgs_py.node_util import RT_PRIORITY_ENV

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
    from smc_control.runtime.experiment import ExperimentSpec, parse_overrides

    apply_defaults()
    prog = "smc demo" if demo else "smc run"
    args = _parser(prog, demo).parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        if args.duration is not None and not (args.duration > 0.0 and math.isfinite(args.duration)):
            raise ParameterError(f"--duration {args.duration}: must be a positive number of seconds")
        if not (args.start_delay >= 0.0 and math.isfinite(args.start_delay)):
            raise ParameterError(f"--start-delay {args.start_delay}: must be >= 0 s")
        domain = _domain(args.domain_id)
        overrides = parse_overrides(args.param)
        set_rt_priority(args.rt_priority)
        if demo:
            run_dir = Path("runs") / _timestamp()
            spec = ExperimentSpec(bag=run_dir / "bag", run_dir=run_dir, duration_s=args.duration,
                                  params=overrides, domain_id=domain, start_delay_s=args.start_delay,
                                  lockstep=args.lockstep, composed=args.composed)
        else:
            bag = args.bag
            run_dir = args.run_dir
            if bag is None:
                run_dir = run_dir or Path("runs") / _timestamp()
                bag = run_dir / "bag"
            spec = ExperimentSpec(plant=args.plant, law=args.law, surface=args.surface, trajectory=args.trajectory,
                                  duration_s=args.duration, bag=bag, run_dir=run_dir, params=overrides,
                                  domain_id=domain, start_delay_s=args.start_delay, lockstep=args.lockstep,
                                  composed=args.composed)
        code = run_experiment(spec)
    except ParameterError as err:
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
