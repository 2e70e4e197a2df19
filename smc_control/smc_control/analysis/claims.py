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

from smc_control.analysis.rule import COMPARISON_BANDS, GAIN_SCALES, TERMS, level_factor
from smc_control.simulator import Scenario

__all__ = ["Cause", "Claim", "Experiment", "FigureSpec", "Group", "Sweep", "Value", "cause_scenario", "evaluate_claim",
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


ClaimKind = Literal["level", "below", "above", "order", "most", "least", "ratio"]


@dataclass(frozen=True)
class Sweep:
    """A value the paper does not give, judged again at every point of a range fixed in advance (rule clause 4).

    A gain sweep scales ``params`` (law gains, from the run's value or the law's default) by each of ``scales``
    (to the power ``exponents``, one per parameter, default 1: a gain rule's constant swept, e.g. super-twisting's
    C with k1 ~ C^(1/2), k2 ~ C: (0.5, 1.0)); a settings sweep sets the ``NODE.NAME`` values of each point of
    ``settings`` (label, changes; the point without changes is the run itself). ``law``: the runs of the claim it
    changes (those of that law; None: every run of the claim).
    """

    what: str
    law: str | None = None
    params: tuple[str, ...] = ()
    scales: tuple[float, ...] = GAIN_SCALES
    exponents: tuple[float, ...] = ()
    settings: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = ()

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(lab for lab, _ in self.settings) if self.settings else tuple(f"x{k:g}" for k in self.scales)

    def is_base(self, point: int) -> bool:
        """Whether point ``point`` is the run itself (scale 1, or a setting without changes)."""
        return not self.settings[point][1] if self.settings else self.scales[point] == 1.0


@dataclass(frozen=True)
class Cause:
    """A run that shows what a verdict comes from: the claim's run ``run`` again with ``changes``
    (parameter names as the nodes declare them, :mod:`smc_control.parameters`: ``plant.NAME``,
    ``controller.LAW.NAME``, ``controller.NAME``, ``controller.model.NAME``, ``reference.NAME``),
    the claim judged on it."""

    what: str
    run: str
    changes: tuple[tuple[str, Any], ...]


@dataclass(frozen=True)
class Value:
    """A value a claim's runs depend on (rule clause 3), with where it comes from.

    ``paper``: the paper's value as the paper gives it (None: the paper gives none, clause 3.3); ``runs_here``:
    whether that value runs on this model (False: clause 3.2, ``shown_by`` is its run and ``used`` the documented
    substitute); ``used``: what the runs use; ``sweep``: the value's sweep (deciding for 3.3, shown for 3.2);
    ``law``: the law whose runs it concerns (None: every run).
    """

    name: str
    paper: str | None
    used: str
    runs_here: bool = True
    shown_by: tuple[Cause, ...] = ()
    sweep: Sweep | None = None
    law: str | None = None
    checked_on: tuple[str, ...] = ()
    """The runs (labels) that take the paper's value (3.1), checked to run; default: every run of ``law``."""

    @property
    def origin(self) -> str:
        return "3.3" if self.paper is None else "3.1" if self.runs_here else "3.2"


@dataclass(frozen=True)
class Claim:
    """A statement of the paper, checked on this project's metrics by the rule (:mod:`smc_control.analysis.rule`).

    kinds (clause 1): ``level`` ours within the rule's factor of ``value`` (either way); ``below``/``above`` ours
    <= / >= ``value``; ``order`` the metric strictly increases along ``runs``; ``most``/``least`` runs[0] above /
    below every other run; ``ratio`` metric(runs[0]) / metric(runs[1]) within the band of the words ``band``.
    ``term``: the paper's word, a key of :data:`smc_control.analysis.rule.TERMS` (clause 2: the metrics it is
    judged on, every one must hold). ``values``: the values its runs depend on (clause 3). ``why`` says what may
    explain a difference; ``cause``: a run that shows it.
    """

    text: str
    paper: str
    kind: ClaimKind
    term: str
    runs: tuple[str, ...]
    value: float | None = None
    band: str | None = None
    values: tuple[Value, ...] = ()
    why: str = ""
    cause: Cause | None = None

    def __post_init__(self) -> None:
        if self.term not in TERMS:
            raise ValueError(f"claim {self.text!r}: term {self.term!r} is not one of the rule's ({', '.join(TERMS)})")
        if (self.kind == "ratio") != (self.band is not None) or (self.band and self.band not in COMPARISON_BANDS):
            raise ValueError(f"claim {self.text!r}: a ratio names one of {', '.join(COMPARISON_BANDS)}, no other does")

    @property
    def metrics(self) -> tuple[str, ...]:
        return TERMS[self.term]

    @property
    def metric(self) -> str:
        return TERMS[self.term][0]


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


def evaluate_claim(claim: Claim, metrics: Mapping[str, Mapping[str, Any]],
                   metric: str | None = None) -> tuple[str, bool | None, str]:
    """(our figure as text, agrees? (None: not computable), what was found, in a few words) on one ``metric``
    (default: the claim's first).

    The claim's ``why`` is not in the text: the report puts it on the claim's own line.
    """
    metric = metric or claim.metric
    raw = [metrics.get(r, {}).get(metric) for r in claim.runs]
    v = [float(x) if x is not None else math.nan for x in raw]
    if not all(math.isfinite(x) for x in v):
        return "-", None, f"{metric} not computed for {', '.join(claim.runs)}"
    if claim.kind == "order":
        ok = all(a < b for a, b in itertools.pairwise(v))
        if ok:
            return " < ".join(format_metric(metric, x) for x in v), True, "same ordering"
        ours = ", ".join(format_metric(metric, x) for x in v)
        return ours, False, f"not in that order ({', '.join(claim.runs)})"
    if claim.kind in ("most", "least"):
        ok = all((v[0] > x) if claim.kind == "most" else (v[0] < x) for x in v[1:])
        ours = ", ".join(format_metric(metric, x) for x in v)
        word = "above" if claim.kind == "most" else "below"
        return ours, ok, f"{claim.runs[0]} {word} every other" if ok else f"{claim.runs[0]} not {word} every other"
    ours = format_metric(metric, v[0])
    assert claim.value is not None or claim.kind == "ratio"
    if claim.kind == "level":
        assert claim.value is not None
        factor = level_factor(metric)
        ratio = v[0] / claim.value if claim.value else math.inf
        ok = ratio > 0.0 and max(ratio, 1.0 / ratio) <= factor
        return ours, ok, f"{ratio:.2g} x the paper's (a level: within a factor {factor:g})"
    if claim.kind == "below":
        assert claim.value is not None
        ok = v[0] <= claim.value
        return ours, ok, "within the paper's bound" if ok else "above the paper's bound"
    if claim.kind == "above":
        assert claim.value is not None
        ok = v[0] >= claim.value
        return ours, ok, "beyond it, as the paper reports" if ok else "not beyond it"
    lo, hi = COMPARISON_BANDS[str(claim.band)]
    ratio = v[0] / v[1] if v[1] else math.inf
    ok = (lo <= ratio <= hi) if lo > 0.0 else ratio <= hi
    band = f"at most {hi:g} x" if lo <= 0.0 else f"{lo:g} x to {hi:g} x"
    return f"{ratio:.3g} x", ok, f"{claim.runs[0]} against {claim.runs[1]} ({claim.band!r}: {band})"


READING_NAMES = {"time_response_s": "settling", "rise_time_s": "rise", "rms_error_rad": "RMS",
                 "hold_error_mean_rad": "hold error"}


def _reading(metric: str) -> str:
    return READING_NAMES.get(metric, metric)


def judge_claim(claim: Claim, metrics: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """A claim judged on one set of runs' metrics (clauses 1 and 2): every metric of its term must hold.

    Returns {"ours", "agrees" (True, False or None: not computed), "found" (in a few words)}.
    """
    found = [evaluate_claim(claim, metrics, m) for m in claim.metrics]
    if len(found) == 1:
        return {"ours": found[0][0], "agrees": found[0][1], "found": found[0][2]}
    ours = ", ".join(f"{o} ({_reading(m)})" for m, (o, _, _) in zip(claim.metrics, found, strict=True))
    missing = [m for m, (_, ok, _) in zip(claim.metrics, found, strict=True) if ok is None]
    if missing:
        return {"ours": ours, "agrees": None, "found": f"{', '.join(missing)} not computed"}
    each = "; ".join(f"{_reading(m)}: {'agrees' if ok else 'differs'} ({line})"
                     for m, (_, ok, line) in zip(claim.metrics, found, strict=True))
    return {"ours": ours, "agrees": all(bool(f[1]) for f in found), "found": each}


def sweep_scenario(sc: Scenario, sweep: Sweep, point: int) -> Scenario:
    """``sc`` at point ``point`` of ``sweep``: its law gains scaled (from their value in ``sc`` or the law's
    default) or its settings set."""
    if sweep.settings:
        from smc_control.parameters import with_values

        return with_values(sc, dict(sweep.settings[point][1]), f"sweep {sweep.what!r}:")
    from smc_control.laws import law_class
    from smc_control.simulator import law_defaults
    from smc_msgs_py.schema import from_mapping

    scale = sweep.scales[point]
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
