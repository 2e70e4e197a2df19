"""smc report: the claims' verdicts, and the whole report end to end on the shortened set-up."""

from __future__ import annotations

import functools
import io
import json
import re
from dataclasses import replace
from pathlib import Path

import matplotlib.image as mpimg
import pytest

from smc_control.analysis import report_writer
from smc_control.analysis.claims import (
    Cause,
    Claim,
    Sweep,
    cause_scenario,
    evaluate_claim,
    format_metric,
    judge_claim,
    sweep_scenario,
)
from smc_control.analysis.experiments import EXPERIMENTS
from smc_control.commands import report as report_cmd
from smc_control.commands.report import ros_command
from smc_control.executor import Progress
from smc_control.simulator import Scenario


def test_value_claims_agree_within_a_factor_either_way() -> None:
    claim = Claim("time response", "100 ms", "value", "time_response_s", ("st",), 0.100, factor=1.5, why="reason")
    assert evaluate_claim(claim, {"st": {"time_response_s": 0.140}})[1] is True
    assert evaluate_claim(claim, {"st": {"time_response_s": 0.070}})[1] is True
    assert evaluate_claim(claim, {"st": {"time_response_s": 0.060}})[1] is False  # 1/0.6 = 1.67 > 1.5
    assert evaluate_claim(claim, {"st": {"time_response_s": 0.0}})[1] is False
    ours, ok, line = evaluate_claim(claim, {"st": {"time_response_s": 0.350}})
    assert ok is False and ours == "350 ms"
    assert "3.5 x" in line and "reason" not in line  # the reason goes on the difference's own line
    assert evaluate_claim(claim, {"st": {"time_response_s": None}})[1] is None
    assert evaluate_claim(claim, {})[1] is None


def test_bound_order_and_ratio_claims() -> None:
    below = Claim("error", "0.05 rad", "below", "e", ("a",), 0.05)
    assert evaluate_claim(below, {"a": {"e": 0.049}})[1] is True
    assert evaluate_claim(below, {"a": {"e": 0.051}})[1] is False
    above = Claim("error", "> 0.2 rad", "above", "e", ("a",), 0.2)
    assert evaluate_claim(above, {"a": {"e": 0.3}})[1] is True
    order = Claim("ranking", "a < b < c", "order", "e", ("a", "b", "c"))
    assert evaluate_claim(order, {"a": {"e": 1.0}, "b": {"e": 2.0}, "c": {"e": 3.0}})[1] is True
    assert evaluate_claim(order, {"a": {"e": 1.0}, "b": {"e": 3.0}, "c": {"e": 2.0}})[1] is False
    ratio = Claim("load changes nothing", "about 1", "ratio_below", "e", ("load", "nominal"), 1.25)
    assert evaluate_claim(ratio, {"load": {"e": 1.2}, "nominal": {"e": 1.0}})[1] is True
    assert evaluate_claim(ratio, {"load": {"e": 1.3}, "nominal": {"e": 1.0}})[1] is False


def test_metric_formatting_uses_the_papers_units() -> None:
    assert format_metric("time_response_s", 0.12) == "120 ms"
    assert format_metric("chattering_rad", 0.005) == "5 mrad"
    assert format_metric("overshoot_pct", 1.3) == "1.3 %"
    assert format_metric("control_energy", None) == "-"
    assert format_metric("control_tv_per_s", 1234.5) == "1234"  # a rate, not a time


def test_every_claim_names_runs_of_its_experiment() -> None:
    keys = [e.key for e in EXPERIMENTS]
    assert len(set(keys)) == len(keys)
    assert {e.seed for e in EXPERIMENTS} == {"000", "001", "002"}
    for exp in EXPERIMENTS:
        labels = set(exp.labels)
        assert len(labels) == len(exp.labels), exp.key
        for claim in exp.claims:
            assert set(claim.runs) <= labels, (exp.key, claim.text)
        for fig in exp.figures:
            assert set(fig.runs) <= labels, (exp.key, fig.file)


def test_progress_bar_is_plain_text() -> None:
    out = io.StringIO()
    p = Progress(4, "report", stream=out)
    p.advance(2, "a")
    p.advance(2, "b")
    p.stop("all done")
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("report [###############...............] 2/4") and lines[0].endswith("  a")
    assert lines[1].startswith("report [##############################] 4/4") and lines[1].endswith("  b")
    assert lines[-1] == "report: all done"


def test_ros_command_maps_scopes_to_nodes(tmp_path: Path) -> None:
    sc = Scenario(plant="egr", law="twisting", trajectory="staircase", duration_s=2.0, config={"surface": "s1"},
                  plant_params={"temperature_c": 100.0}, law_params={"r1": 5.0}, trajectory_params={"hold_s": 1})
    cmd = ros_command(sc, tmp_path / "bag")
    assert "--lockstep" in cmd  # deterministic figures, whatever the machine's load
    assert cmd[cmd.index("--surface") + 1] == "s1"
    params = [cmd[i + 1] for i, a in enumerate(cmd) if a == "--param"]
    assert params == ["plant.temperature_c=100.0", "controller.twisting.r1=5.0", "reference.hold_s=1"]


def test_report_refuses_bad_command_lines(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert report_cmd.main(["--out", str(tmp_path), "--duration-scale", "0"]) == 2
    assert report_cmd.main(["--out", str(tmp_path), "--only", "nonsense"]) == 2
    assert "accepted" in capsys.readouterr().err


def test_report_end_to_end_on_the_shortened_setup(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = report_cmd.main(["--out", str(tmp_path), "--duration-scale", "0.2"])
    out = capsys.readouterr()
    data = json.loads((tmp_path / "report.json").read_text())
    failed = {f"{k}/{lab}": r["error"] for k, e in data["experiments"].items() for lab, r in e["runs"].items()
              if r["error"]}
    assert rc == 0 and not failed, failed
    assert "wrote" in out.out and "claims:" in out.out
    assert "report [" in out.err  # the progress bar
    md = (tmp_path / "report.md").read_text()
    for title in report_writer.SEED_TITLES.values():
        assert f"## {title}" in md
    for exp in EXPERIMENTS:
        assert f"### {exp.title}" in md
        runs = data["experiments"][exp.key]["runs"]
        assert set(runs) == set(exp.labels)
        for lab in exp.labels:
            assert runs[lab]["metrics"]["rms_error_rad"] is not None, lab
            assert runs[lab]["metrics"]["sim_s"] == pytest.approx(runs[lab]["duration_s"], abs=2e-3)
        for claim in exp.claims:  # the paper's figure beside ours, with a verdict
            assert re.search(re.escape(claim.text.replace("|", "\\|")) + r" \| " + re.escape(claim.paper), md)
        for fig in exp.figures:
            img = mpimg.imread(str(tmp_path / fig.file))
            assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
            assert f"]({fig.file})" in md
    counts = data["claims"]
    assert sum(counts.values()) == sum(len(e.claims) for e in EXPERIMENTS)
    assert md.count("**differs**") == counts["differ"]
    # every difference has its own line under the table
    for exp in EXPERIMENTS:
        for c in data["experiments"][exp.key]["claims"]:
            if c["agrees"] is False:
                assert f"- {c['text']}: the paper {c['paper']}, here {c['ours']}." in md
    assert "Shortened set-up" in md


def test_a_term_read_two_ways_is_determinable_only_when_both_readings_agree() -> None:
    claim = Claim("time response", "100 ms", "value", "time_response_s", ("st",), 0.100, readings=("rise_time_s",))
    both = judge_claim(claim, {"st": {"time_response_s": 0.11, "rise_time_s": 0.09}})
    assert both["agrees"] is True and both["determinable"]
    neither = judge_claim(claim, {"st": {"time_response_s": 0.5, "rise_time_s": 0.01}})
    assert neither["agrees"] is False and neither["determinable"]
    split = judge_claim(claim, {"st": {"time_response_s": 0.11, "rise_time_s": 0.01}})
    assert split["agrees"] is None and not split["determinable"]
    assert "settling: agrees" in split["verdict"] and "rise: differs" in split["verdict"]
    missing = judge_claim(claim, {"st": {"time_response_s": 0.11}})
    assert missing["agrees"] is None and missing["determinable"]  # not computed, not undetermined


def test_a_robustness_claim_must_hold_on_the_hold_error_too() -> None:
    claim = Claim("load changes nothing", "no deflection", "ratio_below", "rms_error_rad", ("load", "nominal"), 1.25,
                  also=("hold_error_mean_rad",))
    same = {"load": {"rms_error_rad": 1.0, "hold_error_mean_rad": 1e-3},
            "nominal": {"rms_error_rad": 1.0, "hold_error_mean_rad": 1e-3}}
    assert judge_claim(claim, same)["agrees"] is True
    deflected = {**same, "load": {"rms_error_rad": 1.02, "hold_error_mean_rad": 5e-3}}  # RMS blind, the hold not
    assert judge_claim(claim, deflected)["agrees"] is False


def test_a_claim_whose_verdict_changes_along_its_gain_sweep_is_not_determinable() -> None:
    sweep = Sweep("PID gain scale", "PID", ("kp",), (0.5, 1.0, 2.0))
    claim = Claim("PID error exceeds 0.2 rad", "> 0.2 rad", "above", "e", ("PID",), 0.2, sweep=sweep)
    metrics = {"PID": {"e": 0.1}}
    flips = report_cmd._judge_sweep(claim, metrics, [{"e": 0.3}, {"e": 0.1}, {"e": 0.05}])
    assert flips["agrees"] is None and flips["determinable"] is False
    assert [r["agrees"] for r in flips["sweep"]] == [True, False, False]
    steady = report_cmd._judge_sweep(claim, metrics, [{"e": 0.15}, {"e": 0.1}, None])
    assert "agrees" not in steady and [r["agrees"] for r in steady["sweep"]] == [False, False, None]


def test_sweep_scales_the_laws_gains_from_their_defaults() -> None:
    sc = Scenario(plant="sea", law="pid", trajectory="sea_case1", law_params={"kp": 100.0})
    swept = sweep_scenario(sc, Sweep("PID gain scale", "PID", ("kp", "kd")), 2.0)
    assert swept.law_params["kp"] == pytest.approx(200.0)
    assert swept.law_params["kd"] == pytest.approx(2.0 * 29.96)  # the law's default kd
    assert sc.law_params == {"kp": 100.0}


def test_a_cause_reruns_the_claims_run_with_its_changes() -> None:
    sc = Scenario(plant="egr", law="super_twisting", trajectory="egr_benchmark", config={"surface": "s2"},
                  plant_params={"temperature_c": 100.0})
    cause = Cause("an encoder", "st", (("plant.encoder_counts_per_rev", 4096),
                                       ("controller.model.temperature_c", 100.0)))
    changed = cause_scenario(sc, cause)
    assert changed.plant_params == {"temperature_c": 100.0, "encoder_counts_per_rev": 4096}
    assert changed.model_params == {"temperature_c": 100.0}
    assert sc.plant_params == {"temperature_c": 100.0}
    with pytest.raises(ValueError, match=r"not simulated offline \(unknown node"):
        cause_scenario(sc, Cause("bad", "st", (("encoder_counts_per_rev", 4096),)))


def test_the_bench_encoder_gives_the_papers_chattering_and_the_ideal_sensor_is_the_cause_run(tmp_path: Path) -> None:
    """Seed 001's 5 mrad: through the bench's 12-bit encoder ours agrees; the same run with the ideal sensor (the
    claim's cause run) is far below it."""
    assert report_cmd.main(["--out", str(tmp_path), "--duration-scale", "0.25", "--only", "egr_benchmark"]) == 0
    claims = json.loads((tmp_path / "report.json").read_text())["experiments"]["egr_benchmark"]["claims"]
    st = next(c for c in claims if c["text"] == "super-twisting on S2: chattering")
    assert st["agrees"] is True and st["cause"]["agrees"] is False
    assert "plant.param_set=recommended" in st["cause"]["command"]
    assert "plant.param_set=bench" in (tmp_path / "report.md").read_text()


def test_a_runs_command_gives_smc_sim_the_same_scenario() -> None:
    """The "to reproduce" line of a seed-001 run on S1 carries everything the run was given: the bench set, the
    brake, the differentiator constant of its surface, a model change; parsed by smc sim it is the same scenario."""
    import shlex

    from smc_control.analysis.claims import scenario_command
    from smc_control.analysis.experiments import EGR_DIFF_LIPSCHITZ, _egr
    from smc_control.commands.sim import build_parser, scenario_from_args

    sc = replace(_egr("twisting", "s1", brake_torque_nm=0.025), model_params={"temperature_c": 60.0})
    line = scenario_command(sc, 12.0)
    assert f"--param controller.diff_lipschitz={EGR_DIFF_LIPSCHITZ['s1']}" in line
    parsed = scenario_from_args(build_parser().parse_args(shlex.split(line)[2:]))
    assert (parsed.plant_params, parsed.config, parsed.model_params, parsed.law, parsed.duration_s) == (
        {"param_set": "bench", "brake_torque_nm": 0.025}, {"surface": "s1", "diff_lipschitz": 2.0e5},
        {"temperature_c": 60.0}, "twisting", 12.0)


def test_every_seed_001_difference_comes_with_the_run_that_shows_its_cause() -> None:
    """The full benchmark (issue 12, "What it must show"): each claim that differs carries a gain sweep or a
    cause run. The S1 levels: with a slow differentiator S1 limit-cycles at the paper's 0.1 rad (the cause run
    agrees), and then S2 reduces the chattering as the paper says. Super-twisting's time response, with
    the standard rule's gains, shortens as the rule's C grows on both readings, and at no C of the sweep are both
    readings within 1.5 x of the paper's 100 ms (docs/results.md, issue 12 round 4)."""
    from smc_control.analysis.experiments import EGR_BENCHMARK

    claims = {c["text"]: c for c in report_cmd.run_experiment(EGR_BENCHMARK).claims}
    differs = [t for t, c in claims.items() if c["agrees"] is False]
    assert differs and all(claims[t].get("sweep") or claims[t].get("cause") for t in differs), differs
    for text in ("twisting on S1: chattering", "quasi-continuous on S1: chattering",
                 "S2 reduces the twisting's chattering", "S2 improves quasi-continuous chattering"):
        assert claims[text]["agrees"] is False and claims[text]["cause"]["agrees"] is True, text
    st = claims["super-twisting on S2: time response"]
    rows = sorted(st["sweep"], key=lambda r: r["scale"])
    settling = [float(r["ours"].split(" ms (settling)")[0]) for r in rows]
    rise = [float(r["ours"].split("), ")[1].split(" ms (rise)")[0]) for r in rows]
    assert settling == sorted(settling, reverse=True) and rise == sorted(rise, reverse=True), (settling, rise)
    assert not any(r["agrees"] for r in rows), rows


def test_the_ros_report_puts_the_offline_figures_beside_the_nodes(tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """--ros: each run's offline metrics and verdicts beside the ROS ones (the nodes stood in for by the offline
    runs with one metric changed, so the two columns must differ where it matters)."""
    from smc_control.analysis.experiments import SPHERICAL

    def fake_ros(group, duration_s, bag_dir, notes):  # type: ignore[no-untyped-def]
        out = report_cmd._run_offline(group, duration_s, notes)
        for res, _ in out:
            assert res is not None
            changed = {**res.metrics(), "overshoot_pct": 4.0}
            res.metrics = functools.partial(dict, changed)  # type: ignore[method-assign]
        return out

    monkeypatch.setattr(report_cmd, "_run_ros", fake_ros)
    o = report_cmd.run_experiment(SPHERICAL, scale=0.5, ros=True, out_dir=tmp_path)
    run = o.runs["SMC"]
    assert run.offline is not None and run.metrics["overshoot_pct"] == 4.0 != run.offline["overshoot_pct"]
    smc_overshoot = next(c for c in o.claims if c["text"] == "SMC overshoot")
    assert smc_overshoot["agrees"] is True and smc_overshoot["offline"]["agrees"] is False
    report_writer.write_report([o], tmp_path, scale=0.5, ros=True, wall_s=1.0)
    md = (tmp_path / "report.md").read_text()
    assert "| SMC (offline) |" in md and "| SMC (ROS) |" in md
    assert "| the paper says | paper | offline | ROS | verdict (ROS) |" in md
    data = json.loads((tmp_path / "report.json").read_text())
    assert data["claims_offline"] != data["claims"]
    assert data["experiments"]["spherical"]["runs"]["SMC"]["offline_metrics"]["overshoot_pct"] > 10.0
