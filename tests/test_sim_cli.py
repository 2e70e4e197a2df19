"""`smc sim` from the command line: JSON keys, CSV columns, refusals with exit code 2."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import smc_in_process

SMC = [sys.executable, "-m", "smc_control.cli"]
REQUIRED = {"time_response_s", "rise_time_s", "chattering_rad", "hold_error_mean_rad", "hold_error_peak_rad",
            "command_chattering", "command_chattering_hz", "rms_error_rad", "max_abs_error_rad", "overshoot_pct",
            "control_energy", "control_tv_per_s", "sim_s", "wall_s"}


def smc(*args: str) -> subprocess.CompletedProcess[str]:
    """In this process: the refusals and short runs below prove what ``main`` does; a real process's start-up is
    proven once (:func:`test_a_refusal_from_a_real_process_is_one_line_and_exit_2`)."""
    return smc_in_process(*args)


def test_sim_json_has_every_metric(tmp_path: Path) -> None:
    out_csv = tmp_path / "run.csv"
    p = smc("sim", "--plant", "egr", "--law", "super_twisting", "--surface", "s2", "--trajectory", "egr_benchmark",
            "--duration", "3", "--json", "--csv", str(out_csv))
    assert p.returncode == 0, p.stderr
    data = json.loads(p.stdout)
    assert set(data) >= REQUIRED
    assert data["sim_s"] == pytest.approx(3.0)
    with out_csv.open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["t_s", "reference_rad", "position_rad", "velocity_rad_s", "sliding_variable", "command"]
    t = np.array([float(r[0]) for r in rows[1:]])
    assert t.size == 3001
    assert np.all(np.diff(t) > 0)


def test_sim_table_without_json() -> None:
    p = smc("sim", "--duration", "0.5")
    assert p.returncode == 0, p.stderr
    assert "rms_error_rad" in p.stdout and "{" not in p.stdout


@pytest.mark.parametrize(
    ("args", "expect"),
    [
        (["--plant", "boiler"], "accepted: egr, sea, spherical"),
        (["--law", "magic"], "accepted: smc, twisting"),
        (["--surface", "s3"], "accepted: s1, s2"),
        (["--trajectory", "zigzag"], "accepted: egr_benchmark"),
        (["--temperature", "400"], "temperature_c"),
        (["--param", "nonsense=1"], "unknown parameter"),
        (["--law", "super_twisting", "--surface", "s1"], "s2"),
        (["--param", "param_set=bench"], "declared by 2 nodes; give one of plant.param_set, controller.param_set"),
        (["--param", "config.lambda_per_s=50"], "write controller.lambda_per_s"),
        (["--param", "plant.rate_hz=500"], "not simulated offline"),
        (["--grid", "nonsense=1,2"], "--grid nonsense: unknown parameter"),
        (["--grid", "temperature_c=hot,cold"], "values must be numbers"),
        (["--grid", "temperature_c=20,400"], "temperature_c"),
        (["--temperature", "50", "--grid", "temperature_c=20,30"], "given twice"),
        (["--grid", "time_scale=1,2"], "not batch axes"),
        (["--grid", "super_twisting.k1=200,300", "--segments"], "--segments is per run"),
        (["--plant", "sea", "--law", "twisting"], "cannot control a plant with the nominal model SeaNominalModel"),
    ],
)
def test_sim_refuses_with_exit_code_2(args: list[str], expect: str) -> None:
    p = smc("sim", "--duration", "0.1", *args)
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert expect in p.stderr
    assert "Traceback" not in p.stderr


def test_a_refusal_from_a_real_process_is_one_line_and_exit_2() -> None:
    p = subprocess.run([*SMC, "sim", "--duration", "0.1", "--plant", "boiler"], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert p.stderr.count("\n") == 1 and "accepted: egr, sea, spherical" in p.stderr and not p.stdout


def test_sim_latency_models_the_nodes_transport() -> None:
    """A command held back 0.4 ms within each period changes the run, but only a little (a sampled loop)."""
    base = json.loads(smc("sim", "--duration", "2", "--json").stdout)
    late = smc("sim", "--duration", "2", "--latency", "0.0004", "--json")
    assert late.returncode == 0, late.stderr
    data = json.loads(late.stdout)
    assert data["rms_error_rad"] != base["rms_error_rad"]
    assert data["rms_error_rad"] == pytest.approx(base["rms_error_rad"], rel=0.1)
    refused = smc("sim", "--duration", "0.1", "--latency", "0.002")
    assert refused.returncode == 2 and "latency_s" in refused.stderr


def test_sim_grid_runs_every_combination_as_one_batch(tmp_path: Path) -> None:
    """--grid: one JSON object per scenario, in grid order, each equal to its own single run."""
    p = smc("sim", "--duration", "1.5", "--grid", "temperature_c=20,100", "--grid", "model.resistance_20c_ohm=3.35,4",
            "--json", "--csv", str(tmp_path / "grid.csv"))
    assert p.returncode == 0, p.stderr
    data = json.loads(p.stdout)
    assert [d["scenario"] for d in data] == [
        {"plant.temperature_c": t, "controller.model.resistance_20c_ohm": r} for t in (20.0, 100.0)
        for r in (3.35, 4.0)]
    assert all(set(d) >= REQUIRED for d in data)
    assert len({d["rms_error_rad"] for d in data}) == 4  # both axes reached the runs
    single = json.loads(smc("sim", "--duration", "1.5", "--temperature", "100", "--param",
                            "model.resistance_20c_ohm=4", "--json").stdout)
    assert data[3]["rms_error_rad"] == pytest.approx(single["rms_error_rad"], rel=1e-9)
    with (tmp_path / "grid.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:3] == ["plant.temperature_c", "controller.model.resistance_20c_ohm", "time_response_s"]
    assert len(rows) == 5 and float(rows[4][0]) == 100.0
    table = smc("sim", "--duration", "0.5", "--grid", "super_twisting.k1=200,300,400")
    assert table.returncode == 0, table.stderr
    assert "3 scenarios" in table.stdout and "controller.super_twisting.k1" in table.stdout


def test_the_ros_parameter_name_works_in_smc_sim() -> None:
    """One vocabulary: the controller's ROS name (super_twisting.k1), with the node in front as smc run takes it,
    give the same run; the old scoped and bare spellings are refused naming the new one; another law's gain is
    refused naming the law simulated."""
    out = [json.loads(smc("sim", "--duration", "0.5", "--json", "--param", p).stdout)["rms_error_rad"]
           for p in ("super_twisting.k1=250", "controller.super_twisting.k1=250")]
    assert len(set(out)) == 1
    for old in ("law.k1=250", "k1=250"):
        refused = smc("sim", "--duration", "0.1", "--param", old)
        assert refused.returncode == 2 and "write controller.super_twisting.k1" in refused.stderr
    default = json.loads(smc("sim", "--duration", "0.5", "--json").stdout)["rms_error_rad"]
    assert out[0] != default
    bad = smc("sim", "--duration", "0.1", "--param", "twisting.r1=3")
    assert bad.returncode == 2 and "twisting is not the law simulated" in bad.stderr
    grid = json.loads(smc("sim", "--duration", "0.5", "--json", "--grid", "super_twisting.k1=250,300").stdout)
    assert grid[0]["rms_error_rad"] == pytest.approx(out[0], rel=1e-9)
    assert grid[0]["scenario"] == {"controller.super_twisting.k1": 250.0}


def test_sim_of_the_sea_defaults_to_its_papers_law() -> None:
    p = smc("sim", "--plant", "sea", "--duration", "0.2", "--json")
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["law"] == "pbsmc"


def test_output_into_a_closed_pipe_is_quiet() -> None:
    """``smc ... | head -1``: the reader leaves early; no BrokenPipeError traceback, the shell's SIGPIPE code."""
    grid = ",".join(str(20 + i) for i in range(80))  # about 58 kB of JSON: more than the pipe takes at once
    p = subprocess.run(f"{sys.executable} -m smc_control.cli sim --duration 0.2 --json --grid temperature_c={grid} "
                       "| head -c 1", shell=True, capture_output=True, text=True, timeout=120, check=False)
    assert p.stdout == "[" and "Traceback" not in p.stderr and "BrokenPipe" not in p.stderr, p.stderr
