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
import ast
import csv
import json
import math
import operator
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from smc_control import parameters
from smc_control.batch import check_batch_memory
from smc_control.commands.sim import TABLE_KEYS, add_scenario_arguments, batch_axis, scenario_from_args
from smc_control.commands.util import ArgumentParser, UsageError
from smc_control.executor import DEFAULT_BATCH, Executor, Outcome, Progress
from smc_control.limits import check_limit
from smc_control.sampling import Distribution, parse_vary, read_expression, sample
from smc_control.simulator import Scenario
from smc_msgs_py.schema import FieldSpec, ParameterError

__all__ = ["METRICS", "Spec", "add_executor_arguments", "check_executor_arguments", "main", "parse_spec",
           "resolve_vary", "run_on_executor"]

METRICS = tuple(k for k in TABLE_KEYS if k not in ("sim_s", "wall_s"))
"""The per-scenario metrics a campaign keeps (those of ``smc sim``'s table but the batch's timings)."""
QUANTILES = (0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0)
N_WORST = 5
INTERRUPTED = 130

_OPS: dict[type, tuple[str, Callable[[Any, Any], Any]]] = {
    ast.LtE: ("<=", operator.le), ast.Lt: ("<", operator.lt), ast.GtE: (">=", operator.ge), ast.Gt: (">", operator.gt),
}


@dataclass(frozen=True)
class Spec:
    """``metric OP limit``; a scenario whose metric is missing (NaN) fails it."""

    metric: str
    op: str
    limit: float

    @property
    def text(self) -> str:
        return f"{self.metric}{self.op}{self.limit:g}"

    def holds(self, values: np.ndarray) -> np.ndarray:
        fn = next(f for s, f in _OPS.values() if s == self.op)
        with np.errstate(invalid="ignore"):
            return np.asarray(fn(values, self.limit)) & np.isfinite(values)

    def badness(self, values: np.ndarray) -> np.ndarray:
        """Larger is worse: the metric itself for an upper bound, its negative for a lower one (NaN: worst)."""
        bad = values if self.op in ("<=", "<") else -values
        return np.where(np.isfinite(bad), bad, np.inf)


def parse_spec(text: str) -> Spec:
    """``METRIC<=LIMIT`` (also <, >=, >), read as a Python comparison."""
    where = f"--spec {text!r}"
    node = read_expression(text, where, "expected METRIC<=LIMIT (or <, >=, >)")
    if not (isinstance(node, ast.Compare) and len(node.ops) == 1 and isinstance(node.left, ast.Name)
            and type(node.ops[0]) in _OPS):
        raise ParameterError(f"{where}: expected METRIC<=LIMIT (or <, >=, >)")
    metric = node.left.id
    if metric not in METRICS:
        raise ParameterError(f"{where}: unknown metric {metric!r}; accepted: {', '.join(METRICS)}")
    try:
        limit = ast.literal_eval(node.comparators[0])
    except ValueError:
        limit = None
    if isinstance(limit, bool) or not isinstance(limit, (int, float)) or not math.isfinite(limit):
        raise ParameterError(f"{where}: the limit must be a finite number")
    return Spec(metric, _OPS[type(node.ops[0])][0], float(limit))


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


def metric_table(rows: Sequence[dict[str, Any] | None]) -> dict[str, np.ndarray]:
    """metric -> (N,) array (NaN where missing or not run)."""
    def value(m: dict[str, Any] | None, k: str) -> float:
        v = None if m is None else m.get(k)
        return math.nan if v is None else float(v)
    return {k: np.array([value(m, k) for m in rows], dtype=float) for k in METRICS}


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """|Spearman rank correlation| of the finite pairs (0 when undefined: a constant column, too few points)."""
    from scipy.stats import spearmanr

    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3 or np.ptp(x[ok]) == 0.0 or np.ptp(y[ok]) == 0.0:
        return 0.0
    rho = float(spearmanr(x[ok], y[ok]).statistic)
    return abs(rho) if math.isfinite(rho) else 0.0


def summarize(values: dict[str, np.ndarray], table: dict[str, np.ndarray], specs: Sequence[Spec],
              done: np.ndarray) -> dict[str, Any]:
    """The summary of the scenarios ``done`` (a boolean mask)."""
    idx = np.flatnonzero(done)
    vals = {k: v[idx] for k, v in values.items()}
    met = {k: v[idx] for k, v in table.items()}
    quantiles: dict[str, Any] = {}
    for k, v in met.items():
        finite = v[np.isfinite(v)]
        q = {f"q{round(100 * p):02d}": float(np.quantile(finite, p)) for p in QUANTILES} if finite.size else {}
        quantiles[k] = {**q, "mean": float(finite.mean()) if finite.size else None,
                        "missing": int(v.size - finite.size)}

    def scenario(i: int) -> dict[str, Any]:
        return {"index": int(idx[i]), **{k: float(v[i]) for k, v in vals.items()},
                **{k: (None if not math.isfinite(v[i]) else float(v[i])) for k, v in met.items()}}

    ranked = [s.metric for s in specs] or list(METRICS)
    influence = {name: max((spearman(v, met[m]) for m in ranked), default=0.0) for name, v in vals.items()}
    out: dict[str, Any] = {"metrics": quantiles, "influence": dict(sorted(influence.items(), key=lambda kv: -kv[1]))}
    worst: dict[str, Any] = {}
    if specs:
        passes = [s.holds(met[s.metric]) for s in specs]
        out["specs"] = {s.text: {"pass_rate": float(p.mean()) if p.size else None, "failed": int((~p).sum())}
                        for s, p in zip(specs, passes, strict=True)}
        every = np.logical_and.reduce(passes)
        out["pass_rate"] = float(every.mean()) if every.size else None
        for s in specs:
            order = np.argsort(-s.badness(met[s.metric]), kind="stable")[:N_WORST]
            worst[s.text] = [scenario(int(i)) for i in order]
    else:
        for k, v in met.items():
            order = np.argsort(-np.where(np.isfinite(v), v, np.inf), kind="stable")[:N_WORST]
            worst[k] = [scenario(int(i)) for i in order]
    out["worst"] = worst
    return out


def passes_all(specs: Sequence[Spec], table: dict[str, np.ndarray]) -> np.ndarray | None:
    if not specs:
        return None
    return np.logical_and.reduce([s.holds(table[s.metric]) for s in specs])


def write_scenarios_csv(path: Path, values: dict[str, np.ndarray], table: dict[str, np.ndarray],
                        passed: np.ndarray | None, done: np.ndarray) -> None:
    """One row per scenario run, in index order (a partial campaign: the ones done)."""
    names = list(values)
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["index", *names, *METRICS, "pass"])
        for i in np.flatnonzero(done):
            w.writerow([int(i), *(repr(float(values[n][i])) for n in names),
                        *("" if not math.isfinite(table[k][i]) else repr(float(table[k][i])) for k in METRICS),
                        "" if passed is None else int(passed[i])])
    tmp.replace(path)  # a reader never sees half a file


def plot_campaign(out: Path, values: dict[str, np.ndarray], table: dict[str, np.ndarray],
                  passed: np.ndarray | None, influence: dict[str, float], done: np.ndarray) -> list[Path]:
    """The figures; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    idx = np.flatnonzero(done)
    colors = None if passed is None else np.where(passed[idx], "tab:green", "tab:red")
    written = []
    cols = 3
    rows = math.ceil(len(METRICS) / cols)
    for name, v in values.items():
        fig, axes = plt.subplots(rows, cols, figsize=(12, 3 * rows), squeeze=False)
        for ax, k in zip(axes.flat, METRICS, strict=False):
            ax.scatter(v[idx], table[k][idx], s=6, c=colors if colors is not None else "tab:blue", alpha=0.6,
                       linewidths=0)
            ax.set_xlabel(name)
            ax.set_ylabel(k)
        for ax in list(axes.flat)[len(METRICS):]:
            ax.set_visible(False)
        title = f"{idx.size} scenarios" + ("" if passed is None else " (green: every spec holds, red: one fails)")
        fig.suptitle(title)
        fig.tight_layout()
        path = out / f"metric_vs_{name}.png"
        fig.savefig(path, dpi=80)
        plt.close(fig)
        written.append(path)
    if passed is not None:
        top = list(influence)[:2]
        fig, ax = plt.subplots(figsize=(7, 5.5))
        x = values[top[0]][idx]
        y = values[top[1]][idx] if len(top) > 1 else np.zeros_like(x)
        ok = passed[idx]
        ax.scatter(x[ok], y[ok], s=8, c="tab:green", label=f"pass ({int(ok.sum())})", linewidths=0)
        ax.scatter(x[~ok], y[~ok], s=8, c="tab:red", label=f"fail ({int((~ok).sum())})", linewidths=0)
        ax.set_xlabel(f"{top[0]} (influence {influence[top[0]]:.2f})")
        if len(top) > 1:
            ax.set_ylabel(f"{top[1]} (influence {influence[top[1]]:.2f})")
        ax.legend()
        ax.set_title("pass/fail over the two most influential parameters (|Spearman rho|)")
        fig.tight_layout()
        path = out / "pass_fail.png"
        fig.savefig(path, dpi=80)
        plt.close(fig)
        written.append(path)
    return written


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


def check_on_dummy_row(specs: Sequence[Spec], objective: Any = None) -> None:
    """Each spec (and ``objective``, an :class:`smc_control.commands.tune.Objective`) evaluated once on a row of every
    metric a run produces (value 1): an expression that fails there (``1/0``, an unknown name) is refused before
    any scenario runs, naming it and the error."""
    row = {k: np.ones(1) for k in METRICS}
    for spec in specs:
        try:
            spec.holds(row[spec.metric])
        except Exception as err:
            raise ParameterError(f"--spec {spec.text!r}: {type(err).__name__}: {err}") from None
    if objective is not None:
        try:
            objective.evaluate(row)
        except Exception as err:
            raise ParameterError(f"--objective {objective.text!r}: {type(err).__name__}: {err}") from None


class Journal:
    """``scenarios.csv`` written batch by batch as they finish (appended, flushed): a campaign holds its metrics
    as arrays (what the summary needs), never the batches' rows, and a campaign that dies keeps the batches done.
    :meth:`finish` rewrites it in index order."""

    def __init__(self, path: Path, values: dict[str, np.ndarray], specs: Sequence[Spec], append: bool) -> None:
        self.path, self.values, self.specs = path, values, specs
        n = len(next(iter(values.values())))
        self.table = {k: np.full(n, math.nan) for k in METRICS}
        self.done = np.zeros(n, dtype=bool)
        self.header = ["index", *values, *METRICS, "pass"]
        self.fh: Any = None
        self.append = append

    def load(self) -> int:
        """Read the rows of an earlier run of the same campaign (``--resume``); returns how many. A last line cut
        short (the campaign killed while writing it) is dropped, and so is the file's tail after it."""
        text = self.path.read_text() if self.path.exists() else ""
        if text and not text.endswith("\n"):
            text = text[:text.rfind("\n") + 1]
            self.path.write_text(text)
        lines = list(csv.reader(text.splitlines()))
        if not lines:
            raise ParameterError(f"--resume: {self.path} holds no scenarios")
        if lines[0] != self.header:
            raise ParameterError(f"--resume: {self.path} has other columns than this campaign's")
        names = list(self.values)
        for row in lines[1:]:
            i = int(row[0])
            if not 0 <= i < self.done.size or any(row[1 + j] != repr(float(self.values[n][i]))
                                                  for j, n in enumerate(names)):
                raise ParameterError(f"--resume: row {i} of {self.path} is not this campaign's scenario {i}")
            for j, k in enumerate(METRICS):
                cell = row[1 + len(names) + j]
                self.table[k][i] = float(cell) if cell else math.nan
            self.done[i] = True
        return int(self.done.sum())

    def open(self) -> None:
        self.fh = self.path.open("a" if self.append else "w", newline="")
        self.writer = csv.writer(self.fh)
        if not self.append:
            self.writer.writerow(self.header)
            self.fh.flush()

    def add(self, lo: int, rows: Sequence[dict[str, Any]]) -> None:
        """A finished batch: scenarios ``lo``, ``lo + 1``... into the table and the file."""
        idx = np.arange(lo, lo + len(rows))
        for k in METRICS:
            self.table[k][idx] = [math.nan if m.get(k) is None else float(m[k]) for m in rows]
        self.done[idx] = True
        passed = passes_all(self.specs, {k: v[idx] for k, v in self.table.items()})
        for j, i in enumerate(idx):
            self.writer.writerow([int(i), *(repr(float(v[i])) for v in self.values.values()),
                                  *("" if not math.isfinite(self.table[k][i]) else repr(float(self.table[k][i]))
                                    for k in METRICS), "" if passed is None else int(passed[j])])
        self.fh.flush()

    def finish(self) -> np.ndarray | None:
        """Close the file and write it again in index order (each scenario once); returns the pass column."""
        if self.fh is not None:
            self.fh.close()
            self.fh = None
        passed = passes_all(self.specs, self.table)
        write_scenarios_csv(self.path, self.values, self.table, passed, self.done)
        return passed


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
