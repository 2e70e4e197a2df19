"""The report's judging rule (smc_control.analysis.rule), on synthetic verdicts: no run, no ROS."""

from __future__ import annotations

from smc_control.analysis.claims import Claim, judge_claim
from smc_control.analysis.experiments import EXPERIMENTS
from smc_control.analysis.rule import GAIN_SCALES, RULE, SENSOR_COUNTS, TERMS, classify, runs


def test_a_sweep_that_shows_one_verdict_gives_agree_or_differ_not_not_determinable() -> None:
    free = {"PID gains": "3.3"}
    assert classify("level", True, free, {"PID gains": [True, True, True]}).word == "agrees"
    assert classify("level", False, free, {"PID gains": [False, None, False]}).word == "differs"
    both = classify("level", True, free, {"PID gains": [False, True, True]})
    assert both.word == "not determinable" and both.clause == "1.1, 5.4" and both.swept == ("PID gains",)


def test_not_determinable_only_for_a_value_the_paper_does_not_give() -> None:
    # a paper's value that does not run (3.2): its substitute's sweep is shown, it never makes the claim undetermined
    st = classify("level", False, {"super-twisting gains": "3.2"}, {"super-twisting gains": [False, False, True]})
    assert (st.word, st.clause) == ("differs", "1.1, 5.2")
    assert classify("order", True, {"twisting gains": "3.1"}, {}).clause == "1.3, 5.1"
    assert classify("ratio", True, {"gains": "3.1", "sensor": "3.3"}, {"sensor": [True] * 5}).clause == "1.4, 5.3"
    assert classify("level", False, {"L": "3.2", "sensor": "3.3"}, {"sensor": [False] * 5}).clause == "1.1, 5.2, 5.3"
    assert classify("above", None, {"PID gains": "3.3"}, {"PID gains": [True, False]}).word == "not computed"


def test_every_claim_names_its_clause_and_every_sweep_of_a_kind_has_the_same_range() -> None:
    clauses = {cid for cid, _ in RULE}
    gain_ranges, sensor_ranges, claims = set(), set(), 0
    for exp in EXPERIMENTS:
        for claim in exp.claims:
            claims += 1
            verdict = classify(claim.kind, True, {v.name: v.origin for v in claim.values}, {})
            assert set(verdict.clause.split(", ")) <= clauses, claim.text
            assert claim.term in TERMS
            for v in claim.values:
                if v.origin == "3.3":
                    assert v.sweep is not None, (claim.text, v.name)  # a value the paper does not give is swept
                if v.origin == "3.2":
                    assert v.shown_by, (claim.text, v.name)  # a paper's value that does not run is shown by its run
                if v.sweep is not None and v.sweep.params:
                    gain_ranges.add(v.sweep.scales)
                elif v.sweep is not None and v.name == "encoder resolution":
                    sensor_ranges.add(v.sweep.labels)
            if exp.seed == "001" and set(claim.metrics) & {"chattering_rad", "hold_error_mean_rad"}:
                assert any(v.name == "encoder resolution" for v in claim.values), claim.text
    assert gain_ranges == {GAIN_SCALES}
    assert len(sensor_ranges) == 1 and len(next(iter(sensor_ranges))) == len(SENSOR_COUNTS)
    assert claims == 36


def test_a_level_takes_the_rules_factor_by_what_it_measures() -> None:
    time = Claim("t", "100 ms", "level", "time response", ("a",), 0.100)
    assert judge_claim(time, {"a": {"time_response_s": 0.149}})["agrees"] is True
    assert judge_claim(time, {"a": {"time_response_s": 0.182}})["agrees"] is False  # 1.8 x: a time within 1.5
    level = Claim("c", "0.1 rad", "level", "chattering", ("a",), 0.1)
    assert judge_claim(level, {"a": {"chattering_rad": 0.19}})["agrees"] is True  # an amplitude within 2
    slightly = Claim("s", "slightly better", "ratio", "tracking error", ("a", "b"), band="slightly better")
    assert judge_claim(slightly, {"a": {"max_abs_error_rad": 0.8}, "b": {"max_abs_error_rad": 1.0}})["agrees"]
    assert not judge_claim(slightly, {"a": {"max_abs_error_rad": 0.03}, "b": {"max_abs_error_rad": 1.0}})["agrees"]
    most = Claim("m", "varies most", "most", "control variation", ("a", "b", "c"))
    tv = {"a": {"control_tv_per_s": 5.0}, "b": {"control_tv_per_s": 6.0}, "c": {"control_tv_per_s": 1.0}}
    assert judge_claim(most, tv)["agrees"] is False


def test_a_run_runs_when_every_large_step_settles_or_the_sea_keeps_its_reference() -> None:
    assert runs({"large_steps": (6, 6)}, "egr")[0] is True
    ok, why = runs({"large_steps": (6, 4)}, "egr")
    assert ok is False and "2 of 6" in why
    assert runs({"large_steps": (0, 0), "max_abs_error_after_1s_rad": 0.3}, "sea", "case1")[0] is False
    assert runs({"large_steps": (0, 0), "max_abs_error_after_1s_rad": 0.01}, "sea", "case2")[0] is True
