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
    claim = Claim("time response", "100 ms", "level", "time response", ("st",), 0.100, why="reason")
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
    e = "max_abs_error_rad"
    below = Claim("error", "0.05 rad", "below", "tracking error", ("a",), 0.05)
    assert evaluate_claim(below, {"a": {e: 0.049}})[1] is True
    assert evaluate_claim(below, {"a": {e: 0.051}})[1] is False
    above = Claim("error", "> 0.2 rad", "above", "tracking error", ("a",), 0.2)
    assert evaluate_claim(above, {"a": {e: 0.3}})[1] is True
    order = Claim("ranking", "a < b < c", "order", "tracking error", ("a", "b", "c"))
    assert evaluate_claim(order, {"a": {e: 1.0}, "b": {e: 2.0}, "c": {e: 3.0}})[1] is True
    assert evaluate_claim(order, {"a": {e: 1.0}, "b": {e: 3.0}, "c": {e: 2.0}})[1] is False
    ratio = Claim("load changes nothing", "about 1", "ratio", "tracking error", ("load", "nominal"), band="as it was")
    assert evaluate_claim(ratio, {"load": {e: 1.2}, "nominal": {e: 1.0}})[1] is True
    assert evaluate_claim(ratio, {"load": {e: 1.3}, "nominal": {e: 1.0}})[1] is False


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
    # every claim has its own line under its experiment, with its clause
    for exp in EXPERIMENTS:
        for c in data["experiments"][exp.key]["claims"]:
            assert f"- **{c['text']}** ({c['clause']}): the paper {c['paper']}, here {c['ours']}" in md
    assert "Shortened set-up" in md


def test_a_robustness_claim_must_hold_on_the_hold_error_too() -> None:
    claim = Claim("load changes nothing", "no deflection", "ratio", "tracking as it was", ("load", "nominal"),
                  band="as it was")
    same = {"load": {"rms_error_rad": 1.0, "hold_error_mean_rad": 1e-3},
            "nominal": {"rms_error_rad": 1.0, "hold_error_mean_rad": 1e-3}}
    assert judge_claim(claim, same)["agrees"] is True
    deflected = {**same, "load": {"rms_error_rad": 1.02, "hold_error_mean_rad": 5e-3}}  # RMS blind, the hold not
    assert judge_claim(claim, deflected)["agrees"] is False


def test_sweep_scales_the_laws_gains_from_their_defaults() -> None:
    sc = Scenario(plant="sea", law="pid", trajectory="sea_case1", law_params={"kp": 100.0})
    swept = sweep_scenario(sc, Sweep("PID gains", "pid", ("kp", "kd")), 2)  # the third point: x2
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


def test_the_chattering_of_super_twisting_rests_on_the_encoder_the_paper_does_not_give(tmp_path: Path) -> None:
    """Seed 001's 5 mrad: through the 12-bit encoder ours agrees, with the ideal sensor it is far below; the paper
    gives no resolution, so by the rule (5.4) the claim is not determinable, the sweep printed under it."""
    assert report_cmd.main(["--out", str(tmp_path), "--duration-scale", "0.25", "--only", "egr_benchmark"]) == 0
    claims = json.loads((tmp_path / "report.json").read_text())["experiments"]["egr_benchmark"]["claims"]
    st = next(c for c in claims if c["text"] == "super-twisting on S2: chattering")
    assert st["agrees"] is True and st["verdict"] == "not determinable" and st["clause"] == "1.1, 5.4"
    sensor = next(sw for sw in st["sweeps"] if sw["value"] == "encoder resolution")
    points = {p["point"]: p["agrees"] for p in sensor["points"]}
    assert points["12 bits"] is True and points["ideal"] is False
    md = (tmp_path / "report.md").read_text()
    assert "plant.param_set=bench" in md and "Sweep of the encoder resolution" in md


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


def test_the_seed_001_verdicts_follow_the_rule_on_the_full_benchmark() -> None:
    """The full benchmark: super-twisting's time response differs at the substitute of Table 2's gains (5.2, not
    "not determinable"), the sweep along its rule's C printed under it, settling faster as C grows; twisting's
    time responses are judged at Table 2's gains where they run; every S1 chattering claim shows the run at the
    paper's L = 260."""
    from smc_control.analysis.experiments import EGR_BENCHMARK

    claims = {c["text"]: c for c in report_cmd.run_experiment(EGR_BENCHMARK).claims}
    st = claims["super-twisting on S2: time response"]
    assert st["verdict"] == "differs" and st["clause"] == "1.1, 5.2", st
    rows = next(sw for sw in st["sweeps"] if sw["value"] == "super-twisting gains")["points"]
    settling = [float(r["ours"].split(" ms")[0]) for r in rows]
    assert settling == sorted(settling, reverse=True), settling
    assert claims["twisting on S1: time response"]["verdict"] != "not determinable"
    for text in ("twisting on S1: chattering", "quasi-continuous on S1: chattering"):
        assert any(r["what"] == "L = 260" for r in claims[text]["paper_runs"]), text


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
    assert smc_overshoot["clause"].startswith("1.1, 5.")
    report_writer.write_report([o], tmp_path, scale=0.5, ros=True, wall_s=1.0)
    md = (tmp_path / "report.md").read_text()
    assert "| SMC (offline) |" in md and "| SMC (ROS) |" in md
    assert "| # | the paper says | paper | offline | offline verdict | ROS | ROS verdict | clause |" in md
    data = json.loads((tmp_path / "report.json").read_text())
    assert data["claims_offline"] != data["claims"]
    assert data["experiments"]["spherical"]["runs"]["SMC"]["offline_metrics"]["overshoot_pct"] > 10.0
