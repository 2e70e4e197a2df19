"""A campaign's results: the specifications, the metric table, the summary and the ``scenarios.csv`` journal.

What ``smc campaign`` does with the metrics of its scenarios (and ``smc tune`` with those of a trial): each
scenario's metrics (:data:`METRICS`) become one column per metric; a :class:`Spec` (``metric OP limit``) passes or
fails each scenario; :func:`summarize` gives each metric's quantiles, each spec's pass rate, the worst scenarios
and the varied parameters' influence (the largest absolute Spearman rank correlation between a parameter and a
metric named in a spec, every metric without specs). :class:`Journal` writes ``scenarios.csv`` batch by batch, and
reads it back to resume a campaign.
"""

from __future__ import annotations

import ast
import csv
import math
import operator
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from smc_control.metrics import METRIC_KEYS
from smc_control.sampling import read_expression
from smc_msgs_py.schema import ParameterError

__all__ = ["METRICS", "N_WORST", "QUANTILES", "Journal", "Spec", "check_on_dummy_row", "metric_table", "parse_spec",
           "passes_all", "spearman", "summarize", "write_scenarios_csv"]

METRICS = METRIC_KEYS
"""The per-scenario metrics a campaign keeps (those of ``smc sim``'s table but the batch's timings)."""
QUANTILES = (0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0)


N_WORST = 5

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


def check_on_dummy_row(specs: Sequence[Spec], objective: Any = None) -> None:
    """Each spec (and ``objective``, an :class:`smc_control.study.tuning.Objective`) evaluated once on a row of every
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
