"""``smc campaign``: a Monte Carlo robustness study of one controller over sampled scenarios.

    smc campaign --plant egr --law super_twisting --trajectory egr_benchmark --scenarios 1000 \\
        --vary temperature_c=uniform(20,100) --vary load_torque_nm=uniform(0,0.025) \\
        --vary controller.model.resistance_20c_ohm=normal(3.35,0.1) --seed 1 \\
        --spec 'time_response_s<=0.15' --spec 'chattering_rad<=0.005' --out DIR [--json]

The scenario options are ``smc sim``'s (``--param``, ``--params-file``, ``--duration``...). ``--vary NAME=DIST``
samples a batch axis (:mod:`smc_control.sampling`); the scenarios run on Dask
(:class:`smc_control.executor.Executor`: a local cluster by default, ``--scheduler tcp://HOST:PORT`` for a
running one). Written to DIR:

* ``scenarios.csv``: one row per scenario in index order: ``index``, the sampled values, every metric, then
  ``pass`` (1 if every spec holds, 0 if one fails; empty without specs);
* ``summary.json`` (also printed with ``--json``): each metric's quantiles, each spec's pass rate, the worst
  scenarios of each spec (or, without specs, of each metric: the largest values), the varied parameters'
  influence, and whether the campaign was complete;
* ``metric_vs_<NAME>.png``: every metric against each varied parameter;
* ``pass_fail.png`` (with specs): pass/fail over the two most influential parameters.

Influence of a varied parameter: the largest absolute Spearman rank correlation between it and a metric named
in a spec (every metric without specs), over the scenarios run.

Ctrl-C stops the campaign: the scenarios done are written (``complete: false`` in summary.json) and the exit
code is 130. Exit code 2 on anything refused, 1 if a scenario batch failed.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from smc_control import parameters
from smc_control.batch import check_batch_memory
from smc_control.commands.sim import add_scenario_arguments, batch_axis, scenario_from_args
from smc_control.commands.util import ArgumentParser, UsageError
from smc_control.executor import DEFAULT_BATCH, Executor, Outcome, Progress
from smc_control.limits import check_limit
from smc_control.sampling import Distribution, parse_vary, sample
from smc_control.simulator import Scenario
from smc_control.study.campaign import Journal, check_on_dummy_row, parse_spec, summarize
from smc_control.study.plots import plot_campaign
from smc_msgs_py.schema import FieldSpec, ParameterError

__all__ = ["add_executor_arguments", "check_draws", "check_executor_arguments", "main", "resolve_vary",
           "run_on_executor"]

INTERRUPTED = 130


def add_executor_arguments(p: argparse.ArgumentParser) -> None:
    """Where the scenarios run (shared by ``smc campaign`` and ``smc tune``)."""
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", default=None,
                   help="a running Dask scheduler (default: a local cluster, one worker process per core)")
    p.add_argument("--workers", type=int, default=None, help="worker processes of the local cluster "
                                                             "(default: one per core)")
    p.add_argument("--batch-size", type=int, default=DEFAULT_BATCH,
                   help=f"scenarios per task (default {DEFAULT_BATCH}); results do not depend on the cluster, "
                        "they do on this where measurement noise is sampled")
    p.add_argument("--seed", type=int, default=0, help="seed of the sampling (and of measurement noise)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def check_executor_arguments(ns: argparse.Namespace) -> None:
    """UsageError for a batch size or a local worker count that cannot be."""
    if ns.batch_size < 1:
        raise UsageError(f"--batch-size {ns.batch_size}: must be at least 1")
    if ns.workers is not None and (ns.workers < 1 or ns.scheduler):
        raise UsageError(f"--workers {ns.workers}: must be at least 1, and only for the local cluster")


def build_parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog="smc campaign", description="Monte Carlo robustness study over sampled scenarios.")
    add_scenario_arguments(p)
    p.add_argument("--scenarios", type=int, required=True, metavar="N", help="number of sampled scenarios")
    p.add_argument("--vary", action="append", default=[], metavar="NAME=DIST",
                   help="a sampled parameter (repeatable): uniform(a,b), normal(mu,sigma), loguniform(a,b), "
                        "[v1,v2,...]")
    p.add_argument("--spec", action="append", default=[], metavar="METRIC<=LIMIT",
                   help="a specification each scenario is checked against (repeatable)")
    p.add_argument("--resume", action="store_true",
                   help="continue the campaign of --out DIR (same arguments): its finished scenarios are kept")
    add_executor_arguments(p)
    return p


def _field(sc: Scenario, axis: str) -> FieldSpec | None:
    """The spec of a batch axis (``NODE.NAME``), as the node declares it."""
    node, _, name = axis.partition(".")
    return parameters.experiment_specs(sc.plant, sc.trajectory).get(node, {}).get(name)


def resolve_vary(ns: argparse.Namespace, sc: Scenario, items: Sequence[str],
                 option: str = "--vary") -> list[tuple[str, Distribution]]:
    """The ``--vary`` items as (batch axis, distribution), checked against the parameters' declared ranges."""
    out: list[tuple[str, Distribution]] = []
    for item in items:
        name, dist = parse_vary(item, option)
        axis, _ = batch_axis(ns, sc, option, name)
        if axis in (a for a, _ in out):
            raise ParameterError(f"{option} {name}: {axis} is given twice")
        spec = _field(sc, axis)
        if spec is not None and spec.kind is not float:
            raise ParameterError(f"{option} {name}: {axis} is not a number ({spec.range_text()})")
        out.append((axis, dist))
    return out


def check_draws(sc: Scenario, dists: Sequence[tuple[str, Distribution]], values: dict[str, np.ndarray],
                option: str = "--vary") -> None:
    """Refuse draws outside a parameter's declared range (a normal distribution's tails, most often)."""
    for axis, dist in dists:
        spec = _field(sc, axis)
        if spec is None:
            continue
        lo = -np.inf if spec.lo is None else spec.lo
        hi = np.inf if spec.hi is None else spec.hi
        bad = int(np.count_nonzero((values[axis] < lo) | (values[axis] > hi)))
        if bad:
            raise ParameterError(f"{option} {axis}={dist.text()}: {bad} of {values[axis].size} draws outside the "
                                 f"declared range {spec.range_text()}")


def run_on_executor(ns: argparse.Namespace, sc: Scenario, values: dict[str, np.ndarray], label: str) -> Outcome:
    """The scenarios on the executor ``ns`` describes, with a progress bar on stderr."""
    n = len(next(iter(values.values())))
    with Executor(ns.scheduler, ns.workers, label=label) as ex:
        progress = Progress(n, label, enabled=not ns.no_progress)
        outcome = ex.run(sc, values, batch_size=ns.batch_size, seed=ns.seed, on_progress=progress.update)
        progress.stop()
    return outcome


def _print_summary(summary: dict[str, Any], out: Path) -> None:
    c = summary["campaign"]
    state = "complete" if c["complete"] else f"INTERRUPTED after {c['done']} of {c['scenarios']}"
    print(f"campaign {c['plant']}/{c['law']}/{c['trajectory']}: {c['done']} scenarios ({state}) in "
          f"{c['wall_s']:.1f} s on {c['executor']} ({c['scenarios_per_s']:.1f} scenarios/s)")
    print(f"  {'metric':<28} {'q05':>10} {'median':>10} {'q95':>10} {'max':>10}")
    for k, q in summary["metrics"].items():
        cells = [q.get(p) for p in ("q05", "q50", "q95", "q100")]
        print(f"  {k:<28} " + " ".join(f"{'-' if v is None else format(v, '.4g'):>10}" for v in cells))
    for text, s in summary.get("specs", {}).items():
        print(f"  spec {text}: pass rate {s['pass_rate']:.3f} ({s['failed']} failed)")
    if "pass_rate" in summary:
        print(f"  every spec: pass rate {summary['pass_rate']:.3f}")
    print("  influence (|Spearman rho|): " + ", ".join(f"{k} {v:.2f}" for k, v in summary["influence"].items()))
    print(f"  written: {out}/scenarios.csv, summary.json, {', '.join(summary['figures'])}")


RECORD = "campaign.json"
"""The arguments a campaign ran with, in its output folder: what ``--resume`` checks."""
NOT_RECORDED = ("out", "resume", "json", "no_progress", "scheduler", "workers")
"""Options that do not change the scenarios or their results (where they run, what is printed)."""


def recorded_arguments(ns: argparse.Namespace) -> dict[str, Any]:
    """The arguments that fix a campaign's scenarios and results (as JSON reads them back)."""
    args = {k: v for k, v in sorted(vars(ns).items()) if k not in NOT_RECORDED}
    return dict(json.loads(json.dumps(args, default=str)))


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        ns = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
        recorded = recorded_arguments(ns)
        if ns.scenarios < 1:
            raise UsageError(f"--scenarios {ns.scenarios}: must be at least 1")
        check_limit("SMC_MAX_SCENARIOS", ns.scenarios, f"--scenarios {ns.scenarios}")
        if not ns.vary:
            raise UsageError("give at least one --vary NAME=DIST")
        check_executor_arguments(ns)
        sc = scenario_from_args(ns)
        dists = resolve_vary(ns, sc, ns.vary)
        specs = [parse_spec(s) for s in ns.spec]
        check_on_dummy_row(specs)
        check_batch_memory(sc, min(ns.batch_size, ns.scenarios), f"--batch-size {ns.batch_size}")
        out = Path(ns.out)
        if ns.resume:
            record = out / RECORD
            if not record.exists() or not (out / "scenarios.csv").exists():
                raise UsageError(f"--resume: {out} holds no campaign ({RECORD} and scenarios.csv)")
            before = json.loads(record.read_text())
            differ = sorted(k for k in set(before) | set(recorded) if before.get(k) != recorded.get(k))
            if differ:
                raise UsageError(f"--resume: {out} was run with other arguments ({', '.join(differ)}): "
                                 f"give the same ones, or another --out")
        values = sample(dists, ns.scenarios, ns.seed)
        check_draws(sc, dists, values)
        journal = Journal(out / "scenarios.csv", values, specs, append=ns.resume)
        kept = journal.load() if ns.resume else 0
        out.mkdir(parents=True, exist_ok=True)
        (out / RECORD).write_text(json.dumps(recorded, indent=2) + "\n")
    except (ParameterError, UsageError, ValueError, OSError) as err:
        print(f"smc campaign: {err}", file=sys.stderr)
        return 2
    batches = range(0, ns.scenarios, ns.batch_size)
    skip = {b for b, lo in enumerate(batches) if journal.done[lo:lo + ns.batch_size].all()}
    error: str | None = None
    code = 0
    outcome: Outcome | None = None
    journal.open()
    try:
        with Executor(ns.scheduler, ns.workers, label="smc campaign") as ex:
            progress = Progress(ns.scenarios, "smc campaign", enabled=not ns.no_progress)
            first = int(journal.done.sum())
            outcome = ex.run(sc, values, batch_size=ns.batch_size, seed=ns.seed, skip=skip, on_batch=journal.add,
                             on_progress=lambda d: progress.update(first + d))
            progress.stop()
    except KeyboardInterrupt:
        error, code = "interrupted before any scenario ran", INTERRUPTED
    except (ConnectionError, ParameterError) as err:
        error, code = str(err), 2
    except Exception as err:  # a worker's failure, reported in one line
        error, code = f"a scenario batch failed: {type(err).__name__}: {err}", 1
    if outcome is not None and outcome.error is not None:
        error, code = outcome.error, 1
    interrupted = outcome is not None and outcome.interrupted
    passed = journal.finish()
    done = journal.done
    if outcome is None:
        if kept == 0 and not done.any():
            (out / "scenarios.csv").unlink(missing_ok=True)
        print(f"smc campaign: {error}" + (f"; {int(done.sum())} scenarios kept in {out}" if done.any() else ""),
              file=sys.stderr)
        return code
    table = journal.table
    summary = summarize(values, table, specs, done)
    summary["figures"] = [p.name for p in plot_campaign(out, values, table, passed, summary["influence"], done)]
    summary["campaign"] = {
        "plant": sc.plant, "law": sc.law, "trajectory": sc.trajectory, "scenarios": ns.scenarios,
        "done": int(done.sum()), "complete": bool(done.all()), "resumed": kept, "run": outcome.done,
        "seed": ns.seed, "batch_size": ns.batch_size,
        "vary": {a: d.text() for a, d in dists}, "fixed": parameters.scenario_values(sc),
        "executor": outcome.executor, "wall_s": outcome.wall_s,
        "scenarios_per_s": outcome.done / outcome.wall_s if outcome.wall_s > 0 else 0.0,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    if ns.json:
        print(json.dumps(summary, indent=2, default=str))
    else:
        _print_summary(summary, out)
    if error is not None:
        print(f"smc campaign: {error}; {int(done.sum())} of {ns.scenarios} scenarios kept in {out} "
              "(--resume continues)", file=sys.stderr)
        return code
    if interrupted:
        print(f"smc campaign: interrupted; {int(done.sum())} of {ns.scenarios} scenarios kept in {out}",
              file=sys.stderr)
        return INTERRUPTED
    return 0
