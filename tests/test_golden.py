"""The core against the golden metrics captured before the numba rework (tests/golden/core_metrics.json).

Every metric of every run the report makes offline must stay within 1 % relative or 1e-6 absolute of its
golden value (tests/golden/make_core_metrics.py says how the file was made and from which commit).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

GOLDEN = Path(__file__).resolve().parent / "golden"
sys.path.insert(0, str(GOLDEN))
from make_core_metrics import current_metrics  # noqa: E402

REL, ABS = 0.01, 1.0e-6

CHANGED_ON_PURPOSE: dict[str, str] = {
    "egr_robustness/quasi-continuous 100 degC": "the law's model is the nominal plant (issue 12), not R(100 degC)",
    "egr_robustness/quasi-continuous 25 mN m load": "the law's model is the nominal plant (issue 12), without the load",
    "egr_robustness/super-twisting 100 degC": "the law's model is the nominal plant (issue 12), not R(100 degC)",
    "sea_case1/*": "the load starts on the reference, x(0) = x_r(0) (issue 12); PBSMC with Remark 1's narrow layer",
    "sea_case2/*": "the load starts on the reference, x(0) = x_r(0) (issue 12); PBSMC with Remark 1's narrow layer",
    "spherical/SMC": "seed 000's classical SMC as the paper writes it: sgn with a fixed K (issue 12)",
}
"""Runs whose scenario the reproduction's second round changed after the golden file was made: their metrics
measure another experiment, not the core, and are left out (the rest must still match). Metrics added since the
capture (hold error, command chattering) have no golden value and are not compared either."""

AS_CAPTURED = ("the seed-001 runs read the valve through the bench encoder with the differentiator retuned for it, "
               "and their 25 mN m load is the hysteresis brake (issue 12), super-twisting with the standard rule's "
               "gains (issue 12, round 4): compared as captured, with the ideal sensor, the EGR's default L = 1e5, the "
               "constant load torque and the law's default gains (the report's runs now take Table 2's gains or their "
               "substitutes by the report's rule), which the current plant and law still offer")
"""Runs changed on purpose whose captured scenario can still be run: they are compared in that form (so the EGR
core stays pinned), by :func:`as_captured`."""


def as_captured(exp: Any) -> Any:
    """A seed-001 experiment as the golden file captured it (:data:`AS_CAPTURED`); other experiments unchanged."""
    from dataclasses import replace

    if exp.seed != "001":
        return exp

    def scenario(sc: Any) -> Any:
        plant = {k: v for k, v in sc.plant_params.items() if k != "param_set"}
        config = {k: v for k, v in sc.config.items() if k != "diff_lipschitz"}
        return replace(sc, plant_params=plant, config=config, law_params={})

    def values(vals: Any) -> dict[str, Any]:
        return {("plant.load_torque_nm" if k == "plant.brake_torque_nm" else k): v for k, v in vals.items()}

    groups = tuple(replace(g, base=scenario(g.base), values=values(g.values)) for g in exp.groups)
    return replace(exp, groups=groups)


def _changed_on_purpose(key: str, label: str) -> bool:
    return f"{key}/{label}" in CHANGED_ON_PURPOSE or f"{key}/*" in CHANGED_ON_PURPOSE


def _flatten(prefix: str, value: Any, out: dict[str, Any]) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(f"{prefix}/{k}", v, out)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _flatten(f"{prefix}[{i}]", v, out)
    else:
        out[prefix] = value


def differences(golden: dict[str, Any], current: dict[str, Any]) -> list[str]:
    """Every metric outside the tolerance (or missing on one side), one line each."""
    g: dict[str, Any] = {}
    c: dict[str, Any] = {}
    _flatten("", golden, g)
    _flatten("", current, c)
    bad = [f"{k}: missing now" for k in sorted(set(g) - set(c))]
    for key in sorted(set(g) & set(c)):
        a, b = g[key], c[key]
        if isinstance(a, str) or a is None or b is None:
            if a != b:
                bad.append(f"{key}: golden {a!r}, now {b!r}")
            continue
        if not math.isclose(a, b, rel_tol=REL, abs_tol=ABS):
            bad.append(f"{key}: golden {a!r}, now {b!r} ({(b - a) / a if a else math.inf:+.3%})")
    return bad


def test_the_comparison_catches_a_moved_metric() -> None:
    golden = {"e": {"run": {"rms_error_rad": 0.05, "chattering_rad": 1e-5}}}
    assert differences(golden, golden) == []
    assert differences(golden, {"e": {"run": {"rms_error_rad": 0.0506, "chattering_rad": 1e-5}}})
    assert differences(golden, {"e": {"run": {"rms_error_rad": 0.05, "chattering_rad": 1e-5 + 5e-7}}}) == []
    assert differences(golden, {"e": {"run": {"rms_error_rad": 0.05}}})
    assert differences(golden, {"e": {"run": {"rms_error_rad": 0.05, "chattering_rad": 1e-5, "new": 1.0}}}) == []


def test_the_captured_form_undoes_only_the_scenario_changes() -> None:
    from smc_control.analysis.experiments import EGR_ROBUSTNESS, SEA_CASE1

    assert as_captured(SEA_CASE1) is SEA_CASE1
    captured = as_captured(EGR_ROBUSTNESS)
    base = captured.groups[0].base
    assert "param_set" not in base.plant_params and "diff_lipschitz" not in base.config
    assert base.config["surface"] == "s2" and base.law == EGR_ROBUSTNESS.groups[0].base.law
    assert captured.groups[0].values["plant.load_torque_nm"] == (0.0, 0.025, 0.0)
    assert EGR_ROBUSTNESS.groups[0].base.plant_params["param_set"] == "bench"  # the report's own is untouched


def test_core_matches_golden_metrics() -> None:
    """Every run as the golden file has it; a batch member may instead match the same run made on its own
    before the rework (``scalar_runs``: the old array batch path did not reproduce its own single runs of
    quasi-continuous on S2, see tests/golden/make_core_metrics.py)."""
    from smc_control.analysis.experiments import EXPERIMENTS

    doc = json.loads((GOLDEN / "core_metrics.json").read_text())
    now = current_metrics([as_captured(exp) for exp in EXPERIMENTS])
    bad = []
    for key, runs in doc["experiments"].items():
        for label, golden in runs.items():
            if _changed_on_purpose(key, label):
                continue
            moved = differences(golden, now.get(key, {}).get(label, {}))
            alone = doc["scalar_runs"].get(key, {}).get(label)
            if moved and alone is not None and not differences(alone, now[key][label]):
                continue
            bad += [f"{key}/{label}{line}" for line in moved]
    assert not bad, "metrics moved beyond 1 % / 1e-6:\n" + "\n".join(bad)
