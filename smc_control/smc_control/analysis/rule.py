"""The judging rule of the reproduction report, written once: every claim's verdict and the clause it falls under.

The rule (the same text is in ``docs/results.md``, "The rule"; :data:`RULE` holds it clause by clause):

1. **Kinds.** A claim is one of: 1.1 an observed *level* (ours within a factor of the paper's figure, either way:
   :data:`LEVEL_FACTORS`), 1.2 a *bound* the paper states as crossed or kept (ours on its side), 1.3 an *ordering*
   (ours strictly in the paper's order, or one run above or below every other), 1.4 a *comparison* (the ratio of
   two runs within the band of the paper's words: :data:`COMPARISON_BANDS`).
2. **Terms.** One metric for each of the paper's words (:data:`TERMS`): "time response" is the 5 % settling time
   for every law; the rise time is reported, never a second reading.
3. **Values.** 3.1 a run uses the paper's value where it gives one, as printed when it carries a unit, a unit-less
   gain of seed 001's Table 2 through the paper's own model gain; 3.2 a paper's value that does not run on this
   model (:func:`runs`) is shown by its run, and one documented substitute is used for every claim of that kind;
   3.3 a value the paper does not give is the project's design value, fixed before any comparison.
4. **Sweeps.** Every claim that depends on a 3.3 value is judged again along that value's sweep, one sweep per
   value, over a range fixed in advance and the same for every claim of its kind (:data:`GAIN_SCALES` for every
   gain; :data:`SENSOR_COUNTS` for the encoder).
5. **Verdicts** (:func:`classify`): 5.1 agree or differ at the paper's values; 5.2 agree or differ at the
   substitute of a paper's value that does not run; 5.3 agree or differ at a design value whose every sweep gives
   the same verdict; 5.4 *not determinable*: a value the paper does not give, and its sweep shows both verdicts.

Pure functions and tables, no runs: the report (:mod:`smc_control.commands.report`) runs the scenarios and asks
:func:`classify` for each claim.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = [
    "COMPARISON_BANDS",
    "GAIN_SCALES",
    "HOLD_METRICS",
    "KIND_CLAUSE",
    "LEVEL_FACTORS",
    "RULE",
    "SEA_TRACK_LOST",
    "SENSOR_COUNTS",
    "TERMS",
    "Verdict",
    "classify",
    "level_factor",
    "runs",
]


RULE: tuple[tuple[str, str], ...] = (
    ("1.1", "level: a figure the paper observed (\"about 5 mrad\", \"as high as 0.1 rad\", \"300 ms\", \"errors "
            "ranging between -0.05 and 0.05 rad\"): ours within a factor of it either way, 1.5 for a time, 2 for an "
            "amplitude or a percentage"),
    ("1.2", "bound: a limit the paper states as crossed (\"exceeding 0.2 rad\", \"exceed 0.08 rad\"): ours on its "
            "side"),
    ("1.3", "ordering: the paper ranks runs (\"reduced\", \"improved\", \"better\", \"less\", \"varies most\"): ours "
            "strictly in that order, or the one run above (below) every other"),
    ("1.4", "comparison: a ratio of two runs bounded by the paper's words: \"as it was\" at most 1.25 x, \"slightly "
            "better\" from 0.5 x to 1 x"),
    ("2", "terms: one metric for each word of the paper; \"time response\" is the 5 % settling time for every law "
          "(the rise time is reported, not a reading)"),
    ("3.1", "the paper's value where it gives one: as printed when it carries a unit; a unit-less gain of seed 001's "
            "Table 2 through the paper's model gain K w_n^2 (Table 1 as printed, 1.18e5 rad/s^2 per V): scaled by "
            "this model's K w_n^2 over the paper's; a differentiator's constant in its signal's unit"),
    ("3.2", "a paper's value that does not run on this model (in some run that takes it: a large step that never "
            "settles in its hold; on the SEA a reference lost, max |e| after 1 s above 10 % of its amplitude) is "
            "shown by its runs, and one documented substitute is used for every claim of that kind"),
    ("3.3", "a value the paper does not give is the project's design value (docs/laws.md, "
            "docs/sea_and_spherical.md, docs/sensor.md), fixed before any comparison"),
    ("4", "every claim that depends on a 3.3 value is judged along that value's sweep, fixed in advance and the same "
          "for every claim of its kind: every gain x0.5, x1, x2; the encoder 10, 12, 14, 16 bits and ideal (every "
          "claim on the holds' chattering or error); PBSMC's layer on its grid"),
    ("5.1", "agree or differ at the paper's values"),
    ("5.2", "agree or differ at the documented substitute of a paper's value that does not run (its run shown)"),
    ("5.3", "agree or differ at a design value: every point of its sweeps gives the same verdict"),
    ("5.4", "not determinable: the paper does not give a value the verdict depends on, and its sweep shows both "
            "verdicts"),
)
"""The rule, clause by clause (id, text): what ``docs/results.md`` prints under "The rule"."""

KIND_CLAUSE = {"level": "1.1", "below": "1.2", "above": "1.2", "order": "1.3", "most": "1.3", "least": "1.3",
               "ratio": "1.4"}
"""Clause 1: the clause of each claim kind."""

LEVEL_FACTORS = {"time": 1.5, "amplitude": 2.0}
"""Clause 1.1: the factor of a level, by what the metric measures."""

COMPARISON_BANDS = {"as it was": (0.0, 1.25), "slightly better": (0.5, 1.0)}
"""Clause 1.4: the band of the ratio ours / reference run for each of the paper's words."""

TERMS: dict[str, tuple[str, ...]] = {
    "time response": ("time_response_s",),
    "rise time": ("rise_time_s",),
    "chattering": ("chattering_rad",),
    "tracking error": ("max_abs_error_rad",),
    "steady-state error": ("max_abs_error_after_1s_rad",),
    "overshoot": ("overshoot_pct",),
    "control variation": ("control_tv_per_s",),
    "command chattering": ("command_chattering",),
    "energy": ("control_energy",),
    "tracking as it was": ("rms_error_rad", "hold_error_mean_rad"),
}
"""Clause 2: the metric (every one must hold) for each of the papers' words (definitions: docs/metrics.md)."""

HOLD_METRICS = ("chattering_rad", "hold_error_mean_rad")
"""Metrics measured in the settled holds, a few encoder counts: a claim on one of them depends on the sensor."""

GAIN_SCALES = (0.5, 1.0, 2.0)
"""Clause 4: the scales of every gain sweep (a gain rule's constant likewise)."""

SENSOR_COUNTS = (1024, 4096, 16384, 65536, 0)
"""Clause 4: the encoder's counts per revolution of the sensor sweep: 10, 12 (the bench), 14, 16 bits, ideal (0)."""

SEA_TRACK_LOST = {"case1": 0.126, "case2": 0.022}
"""Clause 3.2 on the SEA: 10 % of each reference's steady amplitude (1.26 rad, 0.22 rad: shared/notes/models.md),
the max |e| after 1 s above which a run has lost the reference."""

_TIME_METRICS = ("time_response_s", "rise_time_s")


def level_factor(metric: str) -> float:
    """Clause 1.1: the factor within which a level of ``metric`` agrees."""
    return LEVEL_FACTORS["time" if metric in _TIME_METRICS else "amplitude"]


def runs(metrics: Mapping[str, Any], plant: str, param_set: str | None = None) -> tuple[bool, str]:
    """Clause 3.2: whether a run's loop runs on this model, and why not (``metrics`` with ``large_steps``, the
    count of large steps and of those settled, on a trajectory with steps)."""
    steps = metrics.get("large_steps")
    if steps is not None and steps[0] > 0:
        n, settled = steps
        return settled == n, "" if settled == n else f"{n - settled} of {n} large steps never settle in their hold"
    lost = SEA_TRACK_LOST.get(str(param_set)) if plant == "sea" else None
    late = metrics.get("max_abs_error_after_1s_rad")
    if lost is not None and late is not None:
        ok = late <= lost
        return ok, "" if ok else f"max |e| after 1 s {late * 1e3:.4g} mrad, above {lost * 1e3:.4g} mrad: reference lost"
    return True, ""


@dataclass(frozen=True)
class Verdict:
    word: str
    """"agrees", "differs", "not determinable" or "not computed"."""
    clause: str
    """The clauses it falls under: the kind's (1.x) and the verdict's (5.x: 5.2 and 5.3 both where the claim's runs
    take a substitute and a design value), e.g. "1.1, 5.2"."""
    swept: tuple[str, ...] = ()
    """The values whose sweep shows both verdicts (5.4)."""


def classify(kind: str, primary: bool | None, origins: Mapping[str, str],
             sweeps: Mapping[str, Sequence[bool | None]]) -> Verdict:
    """Clause 5: a claim's verdict.

    ``kind`` the claim's kind (:data:`KIND_CLAUSE`); ``primary`` agreement at the run the rule fixes (None: not
    computed); ``origins`` the clause ("3.1", "3.2" or "3.3") of every value the claim depends on, by name;
    ``sweeps`` the agreement at every point of a value's sweep, by name (None where a point's run failed). Only
    the sweep of a value the paper does not give (3.3) can make a claim not determinable: a 3.2 substitute's sweep
    is shown, it does not decide.
    """
    kind_clause = KIND_CLAUSE[kind]
    if primary is None:
        return Verdict("not computed", kind_clause)
    free = [name for name, origin in origins.items() if origin == "3.3"]
    both = tuple(name for name in free
                 if len({primary, *(p for p in sweeps.get(name, ()) if p is not None)}) > 1)
    if both:
        return Verdict("not determinable", f"{kind_clause}, 5.4", both)
    clauses = [c for c, origin in (("5.2", "3.2"), ("5.3", "3.3")) if origin in origins.values()] or ["5.1"]
    return Verdict("agrees" if primary else "differs", ", ".join((kind_clause, *clauses)))
