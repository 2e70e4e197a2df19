"""What an experiment of the reproduction report is, and how its claims are judged.

An :class:`Experiment` is a set of runs (by legend label), the figures to draw (the paper's figure they
correspond to), the metrics to tabulate, and :class:`Claim` s: a number or a relation the paper states, checked
against this project's result (:func:`judge_claim`). Runs that differ only in values (a load torque, a
temperature, a disturbance amplitude) form one :class:`Group` and run as one batch
(:func:`smc_control.batch.run_batch`). The seed papers' experiments themselves are in
:mod:`smc_control.analysis.experiments`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from smc_control.simulator import Scenario

__all__ = ["Cause", "Claim", "Experiment", "FigureSpec", "Group", "Sweep", "cause_scenario", "evaluate_claim",
           "format_metric", "judge_claim", "scenario_command", "sweep_scenario"]



@dataclass(frozen=True)
class Group:
    """Runs sharing one scenario; ``values`` (parameter names like ``plant.load_torque_nm``) give one
    value per label and make the group a batch. Without values, the group is one run."""

    base: Scenario
    labels: tuple[str, ...]
    values: Mapping[str, tuple[float, ...]] = field(default_factory=dict)
    surface: str | None = None

    def __post_init__(self) -> None:
        for name, vals in self.values.items():
            if len(vals) != len(self.labels):
                raise ValueError(f"group {self.labels}: {name} has {len(vals)} values for {len(self.labels)} runs")
        if not self.values and len(self.labels) != 1:
            raise ValueError(f"group {self.labels}: several labels need batch values")


@dataclass(frozen=True)
class FigureSpec:
    """One figure: file name (in the report folder), the runs overlaid, and the paper's figure it mirrors."""

    file: str
    runs: tuple[str, ...]
    title: str
    paper_figure: str


ClaimKind = Literal["value", "below", "above", "order", "ratio_below"]


@dataclass(frozen=True)
class Sweep:
    """Gains the paper does not give, scaled together on one run of a claim.

    The report runs the swept run at every scale and judges the claim at each; when the
    verdict changes along the sweep, the claim is not determinable from the paper.
    """

    what: str
    run: str
    params: tuple[str, ...]
    scales: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0)
    exponents: tuple[float, ...] = ()
    """Per parameter, the power of the scale it is multiplied by (default 1 for each): a gain rule's constant
    swept, e.g. super-twisting's C with k1 ~ C^(1/2), k2 ~ C: (0.5, 1.0)."""


@dataclass(frozen=True)
class Cause:
    """The run that shows what a difference comes from: the claim's run ``run`` again with ``changes``
    (parameter names as the nodes declare them, :mod:`smc_control.parameters`: ``plant.NAME``,
    ``controller.LAW.NAME``, ``controller.NAME``, ``controller.model.NAME``, ``reference.NAME``),
    the claim judged on it."""

    what: str
    run: str
    changes: tuple[tuple[str, Any], ...]


@dataclass(frozen=True)
class Claim:
    """A statement of the paper, checked on this project's metrics.

    kinds: ``value`` ours within a ``factor`` of ``value`` (either way): a level the paper observed;
    ``below``/``above`` ours <= / >= ``value``: a bound the paper states; ``order`` the metric strictly
    increases along ``runs``; ``ratio_below`` metric(runs[0]) / metric(runs[1]) <= ``value``. ``why`` says
    what may explain a difference.

    ``readings``: other metrics the paper's term may mean (its "time response" is undefined: the 5 %
    settling time or the 10-90 % rise time); the claim agrees or differs when every reading says so, and
    is not determinable otherwise. ``also``: metrics the claim must hold on as well (a robustness claim on
    the steady hold error beside the RMS error). ``sweep``: gains the paper does not give (see
    :class:`Sweep`).
    """

    text: str
    paper: str
    kind: ClaimKind
    metric: str
    runs: tuple[str, ...]
    value: float | None = None
    factor: float = 1.5
    why: str = ""
    readings: tuple[str, ...] = ()
    also: tuple[str, ...] = ()
    sweep: Sweep | None = None
    cause: Cause | None = None


@dataclass(frozen=True)
class Experiment:
    key: str
    seed: str
    title: str
    description: str
    groups: tuple[Group, ...]
    metrics: tuple[str, ...]
    figures: tuple[FigureSpec, ...]
    claims: tuple[Claim, ...]

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(lab for g in self.groups for lab in g.labels)


# -- checking claims ----------------------------------------------------------------------------------------

MS_METRICS = ("time_response_s", "rise_time_s")


def format_metric(metric: str, value: float | None) -> str:
    """A metric for a table: times of the response in ms, angles in mrad, percentages with %, the rest as is."""
    if value is None or not math.isfinite(value):
        return "-"
    if metric in MS_METRICS:
        return f"{value * 1e3:.4g} ms"
    if metric.endswith("_rad"):
        return f"{value * 1e3:.4g} mrad"
    if metric.endswith("_pct"):
        return f"{value:.3g} %"
    return f"{value:.4g}"


def evaluate_claim(claim: Claim, metrics: Mapping[str, Mapping[str, Any]]) -> tuple[str, bool | None, str]:
    """(our figure as text, agrees? (None: not computable), what was found, in a few words).

    The claim's ``why`` is not in the text: the report puts it on the difference's own line.
    """
    raw = [metrics.get(r, {}).get(claim.metric) for r in claim.runs]
    v = [float(x) if x is not None else math.nan for x in raw]
    if not all(math.isfinite(x) for x in v):
        return "-", None, f"{claim.metric} not computed for {', '.join(claim.runs)}"
    if claim.kind == "order":
        ok = all(a < b for a, b in itertools.pairwise(v))
        if ok:
            return " < ".join(format_metric(claim.metric, x) for x in v), True, "same ordering"
        ours = ", ".join(format_metric(claim.metric, x) for x in v)
        return ours, False, f"not in that order ({', '.join(claim.runs)})"
    ours = format_metric(claim.metric, v[0])
    assert claim.value is not None
    if claim.kind == "value":
        ratio = v[0] / claim.value if claim.value else math.inf
        ok = ratio > 0.0 and max(ratio, 1.0 / ratio) <= claim.factor
        return ours, ok, f"{ratio:.2g} x the paper's (agreement: within a factor {claim.factor:g})"
    if claim.kind == "below":
        ok = v[0] <= claim.value
        return ours, ok, "within the paper's bound" if ok else "above the paper's bound"
    if claim.kind == "above":
        ok = v[0] >= claim.value
        return ours, ok, "beyond it, as the paper reports" if ok else "not beyond it"
    ratio = v[0] / v[1] if v[1] else math.inf
    ok = ratio <= claim.value
    return f"{ratio:.3g} x", ok, f"{claim.runs[0]} against {claim.runs[1]} (agreement: at most {claim.value:g} x)"


READING_NAMES = {"time_response_s": "settling", "rise_time_s": "rise", "rms_error_rad": "RMS",
                 "hold_error_mean_rad": "hold error"}


def _reading(metric: str) -> str:
    return READING_NAMES.get(metric, metric)


def judge_claim(claim: Claim, metrics: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """A claim's verdict on every metric it is read on (without its sweep).

    Returns {"ours", "agrees" (True, False or None), "determinable" (False when its readings disagree),
    "verdict" (in a few words)}. ``agrees`` None and ``determinable`` True: not computed.
    """
    primary = evaluate_claim(claim, metrics)
    if not claim.readings and not claim.also:
        return {"ours": primary[0], "agrees": primary[1], "determinable": True, "verdict": primary[2]}
    names = (claim.metric, *claim.readings, *claim.also)
    found = [evaluate_claim(replace(claim, metric=m), metrics) for m in names]
    ours = ", ".join(f"{o} ({_reading(m)})" for m, (o, _, _) in zip(names, found, strict=True))
    missing = [m for m, (_, ok, _) in zip(names, found, strict=True) if ok is None]
    if missing:
        return {"ours": ours, "agrees": None, "determinable": True,
                "verdict": f"{', '.join(missing)} not computed for {', '.join(claim.runs)}"}
    each = "; ".join(f"{_reading(m)}: {'agrees' if ok else 'differs'} ({line})"
                     for m, (_, ok, line) in zip(names, found, strict=True))
    n_read = 1 + len(claim.readings)
    reads = {bool(ok) for _, ok, _ in found[:n_read]}
    if len(reads) > 1:
        return {"ours": ours, "agrees": None, "determinable": False,
                "verdict": f"depends on the reading of the paper's term; {each}"}
    ok = reads.pop() and all(bool(f[1]) for f in found[n_read:])
    return {"ours": ours, "agrees": ok, "determinable": True, "verdict": each}


def sweep_scenario(sc: Scenario, sweep: Sweep, scale: float) -> Scenario:
    """``sc`` with the law gains of ``sweep`` at ``scale`` times their value in ``sc`` (or the law's default)."""
    from smc_control.laws import law_class
    from smc_control.simulator import law_defaults
    from smc_msgs_py.schema import from_mapping

    cls = law_class(sc.law)
    surface = str(sc.config.get("surface", "s2"))
    gains = from_mapping(cls.params_type, {**law_defaults(cls, surface), **sc.law_params})
    law_params = dict(sc.law_params)
    exponents = sweep.exponents or (1.0,) * len(sweep.params)
    for name, power in zip(sweep.params, exponents, strict=True):
        law_params[name] = float(getattr(gains, name)) * scale**power
    return replace(sc, law_params=law_params)


def cause_scenario(sc: Scenario, cause: Cause) -> Scenario:
    """``sc`` with the changes of ``cause`` (ParameterError on a name the offline loop does not simulate)."""
    from smc_control.parameters import with_values

    return with_values(sc, dict(cause.changes), f"cause {cause.what!r}:")



def scenario_command(sc: Scenario, duration_s: float | None = None) -> str:
    """The ``smc sim`` command line of a scenario (for the report's "how to reproduce")."""
    parts = ["smc sim", f"--plant {sc.plant}", f"--law {sc.law}", f"--trajectory {sc.trajectory}"]
    surface = sc.config.get("surface")
    if surface:
        parts.append(f"--surface {surface}")
    if duration_s is not None:
        parts.append(f"--duration {duration_s:g}")
    from smc_control.parameters import scenario_values

    parts += [f"--param {k}={v}" for k, v in scenario_values(sc).items() if k != "controller.surface"]
    return " ".join(parts)
