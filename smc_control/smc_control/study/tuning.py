"""Robust gain tuning: the objective, the robust scenarios and the search loop behind ``smc tune``.

A trial is one set of gains, run on every robust scenario (the same draws, the same measurement noise: common
random numbers). Its value is the worst case (or a quantile) over the scenarios of an :class:`Objective`, an
arithmetic expression of metric names. :class:`Tuner` asks Optuna's TPE sampler (seeded) for the gains, prunes a
trial that violates a gain condition (:func:`smc_control.gains.check_gains`) or the law's own checks without
simulating it, and runs the others' scenarios on the executor.
"""

from __future__ import annotations

import ast
import csv
import math
import operator
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from smc_control.executor import Executor, Progress
from smc_control.gains import DisturbanceBounds, check_gains
from smc_control.laws import law_class
from smc_control.sampling import Distribution, read_expression, sample
from smc_control.simulator import Scenario
from smc_control.study.campaign import METRICS, Spec, metric_table
from smc_msgs_py.errors import SmcError
from smc_msgs_py.schema import ParameterError, from_mapping

__all__ = [
    "CONDITIONED_LAWS",
    "MAX_ASKS_PER_TRIAL",
    "ClusterError",
    "Objective",
    "SearchSettings",
    "TrialRecord",
    "Tuner",
    "bare_gains",
    "default_bound",
    "parse_objective",
    "robust_scenarios",
    "robust_value",
    "write_history",
    "write_scenarios",
]

CONDITIONED_LAWS = ("twisting", "super_twisting", "quasi_continuous")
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


def _optuna_distribution(dist: Distribution) -> Any:
    import optuna

    if dist.kind == "list":
        return optuna.distributions.CategoricalDistribution(list(dist.args))
    return optuna.distributions.FloatDistribution(dist.args[0], dist.args[1], log=dist.kind == "loguniform")


class ClusterError(SmcError, RuntimeError):
    """The cluster failed a trial (the scheduler lost, no progress...): one line."""


def bare_gains(gains: Mapping[str, Any]) -> dict[str, Any]:
    """``controller.LAW.NAME`` -> ``NAME``: the gains by the law's own parameter set's names."""
    return {k.rpartition(".")[2]: v for k, v in gains.items()}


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


@dataclass(frozen=True)
class SearchSettings:
    """How a search runs: ``budget`` simulated trials, each trial's scenarios in batches of ``batch_size`` with
    measurement noise seeded by ``seed`` (TPE too), the robust value's ``quantile`` (None: the worst case), on the
    Dask ``scheduler`` (None: a local cluster of ``workers`` processes), a progress bar on stderr if ``progress``."""

    budget: int
    batch_size: int
    seed: int = 0
    quantile: float | None = None
    scheduler: str | None = None
    workers: int | None = None
    progress: bool = True


class Tuner:
    """The search loop: one trial at a time, each trial's scenarios on the executor. ``fixed`` holds every gain of
    the law as the simulator starts from it (the searched ones' values there are the first trial)."""

    def __init__(self, settings: SearchSettings, sc: Scenario, scenarios: dict[str, np.ndarray],
                 space: dict[str, Distribution], objective: Objective, specs: Sequence[Spec],
                 bounds: DisturbanceBounds | None, fixed: Mapping[str, Any]) -> None:
        self.settings, self.sc, self.scenarios, self.space = settings, sc, scenarios, space
        self.objective, self.specs, self.bounds = objective, specs, bounds
        self.records: list[TrialRecord] = []
        self.law_type = law_class(sc.law).params_type
        self.fixed = dict(fixed)

    def violations(self, gains: Mapping[str, float]) -> list[str]:
        try:
            params = from_mapping(self.law_type, bare_gains({**self.fixed, **gains}))
        except ParameterError as err:
            return [f"params: {err}"]
        if self.bounds is None or self.sc.law not in CONDITIONED_LAWS:
            return []
        return check_gains(self.sc.law, params, self.bounds)

    def evaluate(self, ex: Executor, gains: Mapping[str, float]) -> tuple[float, float, float, bool]:
        """(robust value, mean, fraction of scenarios failing a spec, interrupted)."""
        m = len(next(iter(self.scenarios.values())))
        values = {**self.scenarios, **{k: np.full(m, float(v)) for k, v in gains.items()}}
        outcome = ex.run(self.sc, values, batch_size=self.settings.batch_size, seed=self.settings.seed)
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
        return robust_value(obj, self.settings.quantile), float(np.mean(obj)), fail, False

    def run(self) -> bool:
        """Run the budget; True if Ctrl-C stopped it."""
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        budget = self.settings.budget
        sampler = optuna.samplers.TPESampler(seed=self.settings.seed, n_startup_trials=max(2, min(10, budget // 3)))
        study = optuna.create_study(direction="minimize", sampler=sampler)
        dists = {k: _optuna_distribution(d) for k, d in self.space.items()}
        start = {k: float(self.fixed[k]) for k in self.space}
        if all(v in d.args if d.kind == "list" else d.bounds[0] <= v <= d.bounds[1]
               for (k, v), d in zip(start.items(), self.space.values(), strict=True)):
            study.enqueue_trial(start)
        simulated = 0
        with Executor(self.settings.scheduler, self.settings.workers, label="smc tune") as ex:
            self.executor = ex.describe()
            progress = Progress(self.settings.budget, "smc tune", enabled=self.settings.progress)
            while simulated < self.settings.budget and len(self.records) < MAX_ASKS_PER_TRIAL * self.settings.budget:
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
