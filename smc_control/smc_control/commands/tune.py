"""``smc tune``: robust gain tuning of one law over sampled scenarios (Optuna's TPE, seeded, on Dask).

    smc tune --plant egr --law super_twisting --objective 'rms_error_rad + 10*chattering_rad' \\
        [--spec 'time_response_s<=0.15'] --budget N --robust M [--quantile q] [--seed S] --out DIR

The scenario options are ``smc sim``'s. The M robust scenarios are drawn once (``--vary``, the syntax of
``smc campaign``; default: the plant's operating range, :data:`OPERATING_RANGES`) and every trial runs on all
of them, with the same measurement-noise draws (common random numbers). A trial's value is the worst case
(``--quantile q``: the q-quantile) over the M scenarios of ``--objective``, an arithmetic expression of metric
names (:func:`parse_objective`); a metric missing in a scenario makes its objective infinite.

Search space: every numeric gain of the law, log-uniform from a tenth to ten times its default (within its
declared range); ``--search NAME=uniform(a,b)`` / ``loguniform(a,b)`` / ``[v1,...]`` (repeatable) gives the
gains to search and their ranges instead, checked against the declared ranges. Gains fixed with ``--param``
stay fixed. The shipped defaults are the first trial (the baseline the others are compared with).

Gain conditions (:func:`smc_control.gains.check_gains`, for twisting, super-twisting and quasi-continuous):
checked against ``--bounds C,KM_MIN,KM_MAX``; by default against the largest C whose conditions the shipped
defaults meet with a known input gain (Km = KM = 1), so a tuned law keeps at least the certificate the
defaults have. A trial that violates a condition (or the law's own parameter checks) is pruned: not
simulated, not counted in ``--budget`` (the number of simulated trials), told to TPE with the value inf and
marked infeasible (``Trial.set_constraint``), so TPE learns the feasible region; a trial whose scenarios fail a
``--spec`` is simulated and marked infeasible by the fraction failing. The best trial is the best feasible one.

``--corners`` adds the corners of the varied box (2^d scenarios) to the M draws: the worst case of a box is
often at a corner that few random draws come near (docs/campaigns.md has an EGR example).

Written to DIR: ``best.yaml`` (a ROS parameters file for the controller node, also taken by
``smc sim --params-file``), ``history.csv`` (one row per trial), ``scenarios.csv`` (the robust scenarios),
``objective.png`` (objective against trial),
``summary.json`` (also printed with ``--json``). Ctrl-C stops after the trial under way (its scenarios
cancelled) and writes the trials done. Exit code 2 on anything refused, 1 if no trial was feasible.
"""

from __future__ import annotations

import argparse
import ast
import csv
import json
import math
import operator
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from smc_control import parameters
from smc_control.commands.campaign import (
    INTERRUPTED,
    METRICS,
    Spec,
    add_executor_arguments,
    check_draws,
    check_executor_arguments,
    check_on_dummy_row,
    metric_table,
    parse_spec,
    resolve_vary,
)
from smc_control.commands.sim import add_scenario_arguments, scenario_from_args
from smc_control.commands.util import ArgumentParser, UsageError
from smc_control.executor import Executor, Progress
from smc_control.gains import DisturbanceBounds, check_gains
from smc_control.laws import law_class
from smc_control.laws.base import ControllerConfig
from smc_control.limits import check_limit
from smc_control.sampling import Distribution, parse_distribution, read_expression, sample
from smc_control.scenario import law_defaults
from smc_control.simulator import Scenario
from smc_msgs_py.errors import SmcError
from smc_msgs_py.schema import FieldSpec, ParameterError, from_mapping
from smc_plant_sim.registry import plant_class

__all__ = ["OPERATING_RANGES", "Objective", "default_bound", "main", "parse_objective", "robust_value"]

DEFAULT_OBJECTIVE = "rms_error_rad + 10*chattering_rad"
OPERATING_RANGES: dict[str, tuple[str, ...]] = {
    "egr": ("temperature_c=uniform(20,100)", "brake_torque_nm=uniform(0,0.025)",
            "controller.model.resistance_20c_ohm=uniform(2.68,4.02)"),
}
"""``--vary`` of ``smc tune`` when none is given: the EGR valve's operating range (20 to 100 degC, 0 to
25 mN m of load, +-20 % resistance mismatch of the controller's model). Every axis reaches the loop: the law's
model is the nominal plant, so the plant's temperature and brake are disturbances it is not told, and the model's
resistance is a mismatch of its own. The load is seed 001's hysteresis brake (a friction opposing the motion,
``brake_torque_nm``), what the report's robustness runs apply; the constant torque towards closed
(``load_torque_nm``) stays available through ``--vary``."""
CONDITIONED_LAWS = ("twisting", "super_twisting", "quasi_continuous")
TUNE_BATCH = 16
MAX_ASKS_PER_TRIAL = 50
"""The search stops after this many trials per ``--budget`` unit even if too few were feasible."""

_BINOPS: dict[type, Callable[[Any, Any], Any]] = {
    ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv,
    ast.Pow: operator.pow,
}
_FUNCS: dict[str, Callable[..., Any]] = {"abs": np.abs, "sqrt": np.sqrt, "max": np.maximum, "min": np.minimum}


@dataclass(frozen=True)
class Objective:
    """An arithmetic expression of metric names (``+ - * / **``, numbers, ``abs sqrt max min``)."""

    text: str
    tree: ast.expr

    def names(self) -> set[str]:
        return {n.id for n in ast.walk(self.tree) if isinstance(n, ast.Name) and n.id not in _FUNCS}

    def evaluate(self, table: Mapping[str, np.ndarray]) -> np.ndarray:
        """The objective of every scenario (inf where a metric is missing or the value is not finite)."""
        with np.errstate(all="ignore"):
            value = np.asarray(self._eval(self.tree, table), dtype=float)
        n = len(next(iter(table.values())))
        value = np.broadcast_to(value, (n,)).copy()
        value[~np.isfinite(value)] = np.inf
        return value

    def _eval(self, node: ast.expr, table: Mapping[str, np.ndarray]) -> Any:
        if isinstance(node, ast.Constant):
            return float(node.value)  # type: ignore[arg-type]  # checked by parse_objective
        if isinstance(node, ast.Name):
            return table[node.id]
        if isinstance(node, ast.UnaryOp):
            inner = self._eval(node.operand, table)
            return -inner if isinstance(node.op, ast.USub) else inner
        if isinstance(node, ast.BinOp):
            return _BINOPS[type(node.op)](self._eval(node.left, table), self._eval(node.right, table))
        assert isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
        return _FUNCS[node.func.id](*(self._eval(a, table) for a in node.args))


def parse_objective(text: str) -> Objective:
    """Read ``text`` (a Python expression) and check that it uses only metrics, numbers and the operators."""
    where = f"--objective {text!r}"
    tree = read_expression(text, where, "not an expression of metric names")
    for node in ast.walk(tree):
        if isinstance(node, ast.Name):
            if node.id not in METRICS and node.id not in _FUNCS:
                raise ParameterError(f"{where}: unknown metric {node.id!r}; accepted: {', '.join(METRICS)}")
        elif isinstance(node, ast.Call):
            if not (isinstance(node.func, ast.Name) and node.func.id in _FUNCS) or node.keywords:
                raise ParameterError(f"{where}: accepted functions: {', '.join(_FUNCS)}")
        elif isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
                raise ParameterError(f"{where}: {node.value!r} is not a number")
        elif isinstance(node, ast.BinOp):
            if type(node.op) not in _BINOPS:
                raise ParameterError(f"{where}: accepted operators: + - * / **")
        elif isinstance(node, ast.UnaryOp):
            if not isinstance(node.op, (ast.USub, ast.UAdd)):
                raise ParameterError(f"{where}: accepted operators: + - * / **")
        elif not isinstance(node, (ast.operator, ast.unaryop, ast.Load)):
            raise ParameterError(f"{where}: {type(node).__name__} is not accepted; metric names, numbers, "
                                 "+ - * / ** and abs sqrt max min are")
    objective = Objective(text, tree)
    if not objective.names():
        raise ParameterError(f"{where}: names no metric")
    return objective


def robust_value(values: np.ndarray, quantile: float | None) -> float:
    """The worst case (``quantile`` None) or the ``quantile`` of the scenarios' objectives, taken as the next
    value up (no interpolation: never below a scenario's own value, and inf where that value is inf)."""
    if quantile is None:
        return float(np.max(values))
    return float(np.quantile(values, quantile, method="higher"))


def default_bound(law: str, gains: Mapping[str, float], plant_defaults: type) -> float:
    """The largest C (bisected in log scale) whose conditions ``gains`` meet with Km = KM = 1."""
    params: Any = from_mapping(plant_defaults, dict(gains))

    def ok(c: float) -> bool:
        return not check_gains(law, params, DisturbanceBounds(c, 1.0, 1.0))

    lo, hi = -6.0, 12.0  # log10 C
    if not ok(10.0**lo):
        return 0.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(10.0**mid) else (lo, mid)
    return float(10.0**lo)


def robust_scenarios(dists: Sequence[tuple[str, Distribution]], m: int, seed: int,
                     corners: bool) -> dict[str, np.ndarray]:
    """The scenarios every trial runs: ``m`` draws, after the corners of the bounded ranges if ``corners``."""
    from smc_control.batch import grid

    drawn = sample(dists, m, seed)
    if not corners:
        return drawn
    bounded = {a: d.bounds for a, d in dists if d.kind != "normal"}
    if not bounded:
        raise ParameterError("--corners: no varied parameter has a bounded range (normal distributions have none)")
    box = grid({a: list(b) for a, b in bounded.items()})
    k = len(next(iter(box.values())))
    middle = {a: np.full(k, d.args[0]) for a, d in dists if d.kind == "normal"}  # a normal one at its mean
    return {a: np.concatenate([box.get(a, middle.get(a)), drawn[a]]) for a, _ in dists}


def build_parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog="smc tune", description="Robust gain tuning over sampled scenarios (Optuna TPE).")
    add_scenario_arguments(p)
    p.add_argument("--objective", default=DEFAULT_OBJECTIVE,
                   help=f"expression of metrics (default {DEFAULT_OBJECTIVE!r})")
    p.add_argument("--spec", action="append", default=[], metavar="METRIC<=LIMIT",
                   help="a specification every robust scenario must meet (repeatable)")
    p.add_argument("--budget", type=int, default=50, metavar="N",
                   help="simulated trials (default 50; trials violating a gain condition are not simulated)")
    p.add_argument("--robust", type=int, default=16, metavar="M", help="sampled scenarios per trial (default 16)")
    p.add_argument("--quantile", type=float, default=None, metavar="Q",
                   help="minimize this quantile of the objective over the scenarios (default: the worst case)")
    p.add_argument("--vary", action="append", default=[], metavar="NAME=DIST",
                   help="the scenarios' distribution (as smc campaign; default: the plant's operating range)")
    p.add_argument("--corners", action="store_true",
                   help="add the corners of the varied ranges (every combination of each bounded distribution's "
                        "smallest and largest value) to the M sampled scenarios")
    p.add_argument("--search", action="append", default=[], metavar="GAIN=DIST",
                   help="a gain to search and its range: uniform(a,b), loguniform(a,b) or [v1,...] (repeatable)")
    p.add_argument("--bounds", default=None, metavar="C,KM_MIN,KM_MAX",
                   help="disturbance bounds of the gain conditions (default: those the shipped gains meet)")
    add_executor_arguments(p)
    p.set_defaults(batch_size=TUNE_BATCH)
    return p


def _gain_fields(sc: Scenario) -> dict[str, FieldSpec]:
    """The law's numeric gains by parameter name (``controller.super_twisting.k1``)."""
    specs = parameters.experiment_specs(sc.plant, sc.trajectory)[parameters.CONTROLLER]
    return {f"{parameters.CONTROLLER}.{name}": spec for name, spec in specs.items()
            if name.startswith(f"{sc.law}.") and spec.kind is float and spec.choices is None}


def _defaults(sc: Scenario) -> dict[str, Any]:
    """The law's gains by parameter name as the simulator starts from them: declared defaults, the surface
    preset, --param."""
    cls = law_class(sc.law)
    surface = (sc.config.get("surface") or getattr(plant_class(sc.plant), "controller_defaults", {}).get("surface")
               or ControllerConfig().surface)
    gains = from_mapping(cls.params_type, {**law_defaults(cls, str(surface)), **sc.law_params}).as_dict()
    return {f"{parameters.CONTROLLER}.{sc.law}.{k}": v for k, v in gains.items()}


def _bare(gains: Mapping[str, Any]) -> dict[str, Any]:
    """``controller.LAW.NAME`` -> ``NAME``: the law's own parameter set's names."""
    return {k.rpartition(".")[2]: v for k, v in gains.items()}


def search_space(sc: Scenario, items: Sequence[str]) -> dict[str, Distribution]:
    """gain (``controller.LAW.NAME``) -> its search distribution (see the module docstring)."""
    fields = _gain_fields(sc)
    defaults = _defaults(sc)
    fixed = parameters.scenario_values(sc)
    space: dict[str, Distribution] = {}
    if not items:
        for name, spec in fields.items():
            if name in fixed:
                continue
            d = float(defaults[name])
            lo, hi = max(d / 10.0, spec.lo or 0.0), min(d * 10.0, math.inf if spec.hi is None else spec.hi)
            if d > 0.0 and lo > 0.0 and lo < hi:
                space[name] = Distribution("loguniform", (lo, hi))
        if not space:
            raise ParameterError(f"law {sc.law}: no gain to search by default; give --search GAIN=DIST")
        return space
    specs = parameters.experiment_specs(sc.plant, sc.trajectory)
    for item in items:
        name, sep, text = item.partition("=")
        where = f"--search {item!r}"
        try:
            key = ".".join(parameters.resolve(specs, name.strip(), "--search", sc.law))
        except ParameterError as err:
            key, why = "", f" ({err})"
        else:
            why = ""
        if not sep or key not in fields:
            raise ParameterError(f"{where}: expected GAIN=DIST with GAIN a gain of {sc.law}: "
                                 f"{', '.join(fields)}{why}")
        if key in fixed:
            raise ParameterError(f"{where}: {key} is fixed by --param")
        dist = parse_distribution(text, where)
        if dist.kind == "normal":
            raise ParameterError(f"{where}: a search range is uniform(a,b), loguniform(a,b) or [v1,...]")
        spec = fields[key]
        lo, hi = dist.bounds
        if (spec.lo is not None and lo < spec.lo) or (spec.hi is not None and hi > spec.hi):
            raise ParameterError(f"{where}: outside the declared range of {key}, {spec.range_text()}")
        space[key] = dist
    return space


def _parse_bounds(text: str) -> DisturbanceBounds:
    try:
        c, km, kbig = (float(v) for v in text.split(","))
    except ValueError:
        raise ParameterError(f"--bounds {text!r}: expected C,KM_MIN,KM_MAX (three numbers)") from None
    return DisturbanceBounds(c, km, kbig)


def _optuna_distribution(dist: Distribution) -> Any:
    import optuna

    if dist.kind == "list":
        return optuna.distributions.CategoricalDistribution(list(dist.args))
    return optuna.distributions.FloatDistribution(dist.args[0], dist.args[1], log=dist.kind == "loguniform")


class ClusterError(SmcError, RuntimeError):
    """The cluster failed a trial (the scheduler lost, no progress...): one line."""


@dataclass
class TrialRecord:
    number: int
    gains: dict[str, float]
    violations: list[str]
    value: float
    mean: float
    spec_fail: float
    simulated: bool

    @property
    def feasible(self) -> bool:
        return not self.violations and self.spec_fail == 0.0 and math.isfinite(self.value)


class Tuner:
    """The search loop: one trial at a time, each trial's scenarios on the executor."""

    def __init__(self, ns: argparse.Namespace, sc: Scenario, scenarios: dict[str, np.ndarray],
                 space: dict[str, Distribution], objective: Objective, specs: Sequence[Spec],
                 bounds: DisturbanceBounds | None) -> None:
        self.ns, self.sc, self.scenarios, self.space = ns, sc, scenarios, space
        self.objective, self.specs, self.bounds = objective, specs, bounds
        self.records: list[TrialRecord] = []
        self.law_type = law_class(sc.law).params_type
        self.fixed = _defaults(sc)

    def violations(self, gains: Mapping[str, float]) -> list[str]:
        try:
            params = from_mapping(self.law_type, _bare({**self.fixed, **gains}))
        except ParameterError as err:
            return [f"params: {err}"]
        if self.bounds is None or self.sc.law not in CONDITIONED_LAWS:
            return []
        return check_gains(self.sc.law, params, self.bounds)

    def evaluate(self, ex: Executor, gains: Mapping[str, float]) -> tuple[float, float, float, bool]:
        """(robust value, mean, fraction of scenarios failing a spec, interrupted)."""
        m = len(next(iter(self.scenarios.values())))
        values = {**self.scenarios, **{k: np.full(m, float(v)) for k, v in gains.items()}}
        outcome = ex.run(self.sc, values, batch_size=self.ns.batch_size, seed=self.ns.seed)
        if outcome.error is not None:
            raise ClusterError(outcome.error)
        if outcome.interrupted:
            return math.inf, math.inf, 1.0, True
        table = metric_table(outcome.metrics)
        obj = self.objective.evaluate(table)
        fail = 0.0
        if self.specs:
            ok = np.logical_and.reduce([s.holds(table[s.metric]) for s in self.specs])
            fail = float(1.0 - ok.mean())
        return robust_value(obj, self.ns.quantile), float(np.mean(obj)), fail, False

    def run(self) -> bool:
        """Run the budget; True if Ctrl-C stopped it."""
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        sampler = optuna.samplers.TPESampler(seed=self.ns.seed, n_startup_trials=max(2, min(10, self.ns.budget // 3)))
        study = optuna.create_study(direction="minimize", sampler=sampler)
        dists = {k: _optuna_distribution(d) for k, d in self.space.items()}
        start = {k: float(self.fixed[k]) for k in self.space}
        if all(v in d.args if d.kind == "list" else d.bounds[0] <= v <= d.bounds[1]
               for (k, v), d in zip(start.items(), self.space.values(), strict=True)):
            study.enqueue_trial(start)
        simulated = 0
        with Executor(self.ns.scheduler, self.ns.workers, label="smc tune") as ex:
            self.executor = ex.describe()
            progress = Progress(self.ns.budget, "smc tune", enabled=not self.ns.no_progress)
            while simulated < self.ns.budget and len(self.records) < MAX_ASKS_PER_TRIAL * self.ns.budget:
                try:
                    trial = study.ask(dists)
                except KeyboardInterrupt:
                    return True
                gains = {k: float(v) for k, v in trial.params.items()}
                bad = self.violations(gains)
                value, mean, fail, stopped = math.inf, math.inf, 0.0, False
                if not bad:
                    value, mean, fail, stopped = self.evaluate(ex, gains)
                if stopped:
                    progress.stop()
                    return True
                trial.set_constraint("gain_conditions_violated", float(len(bad)))
                trial.set_constraint("spec_fail_fraction", fail)
                study.tell(trial, value)
                self.records.append(TrialRecord(trial.number, gains, bad, value, mean, fail, not bad))
                if not bad:
                    simulated += 1
                    progress.update(simulated)
        return False

    def best(self) -> TrialRecord | None:
        feasible = [r for r in self.records if r.feasible]
        return min(feasible, key=lambda r: (r.value, r.number)) if feasible else None


def controller_params(sc: Scenario, gains: Mapping[str, float]) -> dict[str, Any]:
    """The controller node's parameters for ``gains`` (typed: what the node declares)."""
    cls = law_class(sc.law).params_type
    law_values = from_mapping(cls, _bare({**_defaults(sc), **gains})).as_dict()
    cfg = from_mapping(ControllerConfig, dict(sc.config)).as_dict()
    out: dict[str, Any] = {"plant": sc.plant, "law": sc.law}
    out.update({k: cfg[k] for k in sc.config})
    out.update({f"{sc.law}.{k}": v for k, v in law_values.items()})
    return out


def write_history(path: Path, records: Sequence[TrialRecord], names: Sequence[str]) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["trial", *names, "feasible", "simulated", "objective", "objective_mean", "spec_fail_fraction",
                    "violations"])
        for r in records:
            w.writerow([r.number, *(repr(r.gains[n]) for n in names), int(r.feasible), int(r.simulated),
                        repr(r.value), repr(r.mean), repr(r.spec_fail), " | ".join(r.violations)])


def write_scenarios(path: Path, scenarios: Mapping[str, np.ndarray]) -> None:
    """The robust scenarios every trial ran (``index`` and each varied parameter)."""
    names = list(scenarios)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["index", *names])
        for i in range(len(scenarios[names[0]])):
            w.writerow([i, *(repr(float(scenarios[n][i])) for n in names)])


def plot_history(path: Path, records: Sequence[TrialRecord], label: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    ok = [r for r in records if r.feasible]
    other = [r for r in records if r.simulated and not r.feasible]
    ax.scatter([r.number for r in ok], [r.value for r in ok], s=14, c="tab:blue", label="feasible")
    if other:
        ax.scatter([r.number for r in other], [r.value for r in other], s=14, c="tab:orange", marker="x",
                   label="fails a spec")
    best, xs, ys = math.inf, [], []
    for r in records:
        if r.feasible:
            best = min(best, r.value)
        if math.isfinite(best):
            xs.append(r.number)
            ys.append(best)
    ax.step(xs, ys, where="post", c="k", lw=1, label="best so far")
    skipped = sum(not r.simulated for r in records)
    ax.set_xlabel(f"trial ({skipped} violating a gain condition, not simulated, not shown)")
    ax.set_ylabel(label)
    ax.set_yscale("log" if ok and min(r.value for r in ok) > 0 else "linear")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        ns = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
        for opt, v in (("--budget", ns.budget), ("--robust", ns.robust)):
            if v < 1:
                raise UsageError(f"{opt} {v}: must be at least 1")
        if ns.quantile is not None and not 0.0 <= ns.quantile <= 1.0:
            raise UsageError(f"--quantile {ns.quantile:g}: must be within [0, 1]")
        check_executor_arguments(ns)
        sc = scenario_from_args(ns)
        vary = ns.vary or list(OPERATING_RANGES.get(sc.plant, ()))
        if not vary:
            raise UsageError(f"plant {sc.plant}: no operating range is known; give --vary NAME=DIST")
        dists = resolve_vary(ns, sc, vary)
        if any(a.startswith(f"{parameters.CONTROLLER}.{sc.law}.") for a, _ in dists):
            raise UsageError("--vary: the law's gains are what smc tune searches (--search), not scenario axes")
        objective = parse_objective(ns.objective)
        specs = [parse_spec(s) for s in ns.spec]
        check_on_dummy_row(specs, objective)
        space = search_space(sc, ns.search)
        if ns.bounds is not None:
            bounds: DisturbanceBounds | None = _parse_bounds(ns.bounds)
        elif sc.law in CONDITIONED_LAWS:
            shipped = _bare(_defaults(sc))
            bounds = DisturbanceBounds(default_bound(sc.law, shipped, law_class(sc.law).params_type), 1.0, 1.0)
        else:
            bounds = None
        corners = 2 ** sum(d.kind != "normal" for _, d in dists) if ns.corners else 0
        total = ns.robust + corners
        check_limit("SMC_MAX_SCENARIOS", total, f"--robust {ns.robust}" + (f" with {corners} corners" * bool(corners)))
        from smc_control.batch import check_batch_memory

        check_batch_memory(sc, min(ns.batch_size, total), f"--batch-size {ns.batch_size}")
        scenarios = robust_scenarios(dists, ns.robust, ns.seed, ns.corners)
        check_draws(sc, dists, scenarios)
        out = Path(ns.out)
        out.mkdir(parents=True, exist_ok=True)
    except (ParameterError, UsageError, ValueError, OSError) as err:
        print(f"smc tune: {err}", file=sys.stderr)
        return 2
    tuner = Tuner(ns, sc, scenarios, space, objective, specs, bounds)
    try:
        interrupted = tuner.run()
    except KeyboardInterrupt:
        interrupted = True
    except (ConnectionError, ParameterError) as err:
        print(f"smc tune: {err}", file=sys.stderr)
        return 2
    except ClusterError as err:
        print(f"smc tune: {err}", file=sys.stderr)
        return 1
    except Exception as err:  # a worker's failure, in one line
        print(f"smc tune: a scenario batch failed: {type(err).__name__}: {err}", file=sys.stderr)
        return 1
    names = list(space)
    write_history(out / "history.csv", tuner.records, names)
    write_scenarios(out / "scenarios.csv", scenarios)
    best = tuner.best()
    baseline = tuner.records[0] if tuner.records and all(
        tuner.records[0].gains[k] == float(tuner.fixed[k]) for k in names) else None
    what = "worst case" if ns.quantile is None else f"q{ns.quantile:g}"
    if tuner.records:
        plot_history(out / "objective.png", tuner.records, f"{what} of {ns.objective}")
    summary: dict[str, Any] = {
        "plant": sc.plant, "law": sc.law, "trajectory": sc.trajectory, "objective": ns.objective, "robust": what,
        "scenarios": len(next(iter(scenarios.values()))), "corners": ns.corners,
        "vary": {a: d.text() for a, d in dists}, "specs": [s.text for s in specs],
        "search": {k: d.text() for k, d in space.items()},
        "bounds": None if bounds is None else {"c": bounds.c, "k_min": bounds.k_min, "k_max": bounds.k_max},
        "trials": len(tuner.records), "budget": ns.budget, "complete": not interrupted, "seed": ns.seed,
        "infeasible_not_simulated": sum(not r.simulated for r in tuner.records),
        "executor": getattr(tuner, "executor", None),
        "default": None if baseline is None else {"gains": baseline.gains, "objective": baseline.value,
                                                  "feasible": baseline.feasible},
        "best": None if best is None else {"trial": best.number, "gains": best.gains, "objective": best.value,
                                           "objective_mean": best.mean},
    }
    if best is not None:
        from smc_control.runtime.processes import write_params_file

        write_params_file(out / "best.yaml", {"controller": controller_params(sc, best.gains)})
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if ns.json:
        print(json.dumps(summary, indent=2))
    else:
        state = "INTERRUPTED" if interrupted else "complete"
        print(f"tune {sc.plant}/{sc.law}: {len(tuner.records)} trials ({state}), "
              f"{what} of {ns.objective} over {summary['scenarios']} scenarios")
        if bounds is not None:
            print(f"  gain conditions checked with {bounds.text()}; {summary['infeasible_not_simulated']} trials "
                  "violated them (not simulated)")
        if baseline is not None:
            print(f"  defaults {baseline.gains}: {baseline.value:.6g}" + ("" if baseline.feasible else " (infeasible)"))
        if best is not None:
            print(f"  best (trial {best.number}) {best.gains}: {best.value:.6g}")
            print(f"  written: {out}/best.yaml, history.csv, objective.png, summary.json")
    if interrupted:
        print(f"smc tune: interrupted; {len(tuner.records)} trials kept in {out}", file=sys.stderr)
        return INTERRUPTED
    if best is None:
        print("smc tune: no feasible trial (see history.csv's violations)", file=sys.stderr)
        return 1
    return 0
