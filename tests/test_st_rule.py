"""Seed 001's super-twisting in the report: the gains of the standard rule, and its sweep along the rule's C.

The paper's Table 2 gives phi = 15, alpha = 5 in no unit; through the paper's model gain they do not run here, and
the report's runs take the documented substitute k1 = 1.5 C^(1/2), k2 = 1.1 C at the project's C = 6400 rad/s^3
(docs/laws.md), whose sweep along C (k1 as C^(1/2), k2 as C) is printed under its claims.
"""

from __future__ import annotations

import pytest

from smc_control.analysis.claims import Sweep, sweep_scenario
from smc_control.analysis.experiments import EGR_BENCHMARK, EGR_ROBUSTNESS, ST_GAINS, ST_RULE_C, ST_RULE_GAINS
from smc_control.gains import DisturbanceBounds, super_twisting_gains


def test_the_reports_super_twisting_gains_are_the_standard_rule() -> None:
    assert ST_RULE_GAINS["k1"] == pytest.approx(120.0) and ST_RULE_GAINS["k2"] == pytest.approx(7040.0)
    rule = super_twisting_gains(DisturbanceBounds(ST_RULE_C, 1.0, 1.0), rule="standard")
    assert (rule.k1, rule.k2) == pytest.approx((ST_RULE_GAINS["k1"], ST_RULE_GAINS["k2"]))
    runs = [g.base for exp in (EGR_BENCHMARK, EGR_ROBUSTNESS) for g in exp.groups if g.base.law == "super_twisting"]
    assert len(runs) == 2
    assert all(sc.law_params == ST_RULE_GAINS for sc in runs)


def test_a_sweep_along_a_rules_constant_scales_each_gain_by_its_power() -> None:
    sweep = ST_GAINS.sweep
    assert sweep is not None and sweep.exponents == (0.5, 1.0) and sweep.scales == (0.5, 1.0, 2.0)
    base = next(g.base for g in EGR_BENCHMARK.groups if g.base.law == "super_twisting")
    swept = sweep_scenario(base, sweep, 2)  # C = 12800: k1 = 1.5 * 12800^(1/2), k2 = 1.1 * 12800
    assert swept.law_params["k1"] == pytest.approx(1.5 * 12800**0.5)
    assert swept.law_params["k2"] == pytest.approx(14080.0)
    plain = sweep_scenario(base, Sweep("both", "super_twisting", ("k1", "k2")), 2)
    assert plain.law_params["k1"] == pytest.approx(240.0) and plain.law_params["k2"] == pytest.approx(14080.0)
    with pytest.raises(ValueError):
        sweep_scenario(base, Sweep("bad", "super_twisting", ("k1", "k2"), exponents=(0.5,)), 2)
