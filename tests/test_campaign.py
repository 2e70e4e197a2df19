"""``smc campaign`` and ``smc tune``: sampling, specs and objectives, a campaign through a real Dask cluster
(``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1) against the local run, Ctrl-C keeping what
is done, and tuned gains re-simulated outside the tuner. Short trajectories and small counts keep it fast."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from conftest import smc_in_process

from smc_control.batch import run_batch
from smc_control.gains import DisturbanceBounds, check_super_twisting
from smc_control.sampling import parse_vary, sample
from smc_control.simulator import Scenario, run
from smc_control.study.campaign import parse_spec
from smc_control.study.tuning import default_bound, parse_objective
from smc_msgs_py.params_file import read_params_file
from smc_msgs_py.schema import ParameterError

SMC = [sys.executable, "-m", "smc_control.cli"]
DASK = Path(sys.executable).with_name("dask")
VARY = ["--vary", "temperature_c=uniform(20,100)", "--vary", "load_torque_nm=uniform(0,0.025)",
        "--vary", "model.resistance_20c_ohm=normal(3.35,0.1)", "--vary", "noise_std_rad=[0,1e-4]"]


def smc(*args: str) -> subprocess.CompletedProcess[str]:
    """In this process (the refusals and local runs below prove what ``main`` does)."""
    return smc_in_process(*args)


def smc_process(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """In a process of its own (a Dask client beside the test's)."""
    return subprocess.run([*SMC, *args], capture_output=True, text=True, timeout=timeout)


def rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


# -- sampling ----------------------------------------------------------------------------
def test_sampling_is_seeded_and_follows_each_distribution() -> None:
    dists = [parse_vary("a=uniform(20,100)"), parse_vary("b=normal(3.35, 0.1)"), parse_vary("c=loguniform(1e-3,1)"),
             parse_vary("d=[0, -2, 1e-4]")]
    one, again, other = sample(dists, 20000, 5), sample(dists, 20000, 5), sample(dists, 20000, 6)
    for k in one:
        assert np.array_equal(one[k], again[k])
        assert not np.array_equal(one[k], other[k])
    assert one["a"].min() >= 20.0 and one["a"].max() < 100.0 and one["a"].mean() == pytest.approx(60.0, abs=1.0)
    assert one["b"].mean() == pytest.approx(3.35, abs=0.005) and one["b"].std() == pytest.approx(0.1, rel=0.03)
    logs = np.log10(one["c"])  # log-uniform: uniform in decades
    assert logs.min() >= -3.0 and logs.max() < 0.0 and np.mean(logs < -1.5) == pytest.approx(0.5, abs=0.02)
    assert set(np.unique(one["d"])) == {0.0, -2.0, 1e-4}


@pytest.mark.parametrize(("item", "expect"), [
    ("temperature_c", "expected NAME=DIST"),
    ("temperature_c=gauss(1,2)", "unknown distribution"),
    ("temperature_c=uniform(5,1)", "needs a < b"),
    ("temperature_c=uniform(1)", "takes 2 numbers"),
    ("temperature_c=normal(1,0)", "sigma > 0"),
    ("temperature_c=loguniform(0,1)", "0 < a"),
    ("temperature_c=[]", "empty"),
    ("temperature_c=[1,hot]", "not a finite number"),
    ("temperature_c=uniform(1,", "cannot read"),
])
def test_bad_distributions_are_refused_naming_the_spec(item: str, expect: str) -> None:
    with pytest.raises(ParameterError, match=expect) as err:
        parse_vary(item)
    assert item in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize(("args", "expect"), [
    (["--vary", "nonsense=uniform(0,1)"], "--vary nonsense: unknown parameter"),
    (["--vary", "temperature_c=uniform(20,400)"], "outside the declared range [-40, 150]"),
    (["--vary", "time_scale=uniform(1,2)"], "not batch axes"),
    (["--vary", "temperature_c=uniform(20,30)", "--temperature", "50"], "given twice"),
    (["--vary", "temperature_c=uniform(20,30)", "--spec", "speed<=1"], "unknown metric 'speed'"),
    (["--vary", "temperature_c=uniform(20,30)", "--spec", "rms_error_rad<<1"], "expected METRIC<=LIMIT"),
    (["--vary", "temperature_c=uniform(20,30)", "--scenarios", "0"], "at least 1"),
    ([], "at least one --vary"),
])
def test_campaign_refusals_exit_2_in_one_line(tmp_path: Path, args: list[str], expect: str) -> None:
    base = ["campaign", "--out", str(tmp_path / "c")]
    if "--scenarios" not in args:
        base += ["--scenarios", "5"]
    p = smc(*base, *args)
    assert p.returncode == 2, p.stderr
    assert p.stderr.startswith("smc campaign: ") and expect in p.stderr and p.stderr.count("\n") == 1, p.stderr
    assert not (tmp_path / "c" / "scenarios.csv").exists()


def test_specs_and_objectives() -> None:
    spec = parse_spec("time_response_s<=0.15")
    values = np.array([0.1, 0.15, 0.2, math.nan])
    assert spec.holds(values).tolist() == [True, True, False, False]  # a missing metric fails
    assert parse_spec("overshoot_pct > 1").holds(values).tolist() == [False, False, False, False]
    obj = parse_objective("rms_error_rad + 10*chattering_rad")
    table = {"rms_error_rad": np.array([0.05, 0.06]), "chattering_rad": np.array([0.001, math.nan])}
    assert obj.evaluate(table).tolist() == pytest.approx([0.06, math.inf])
    assert parse_objective("max(rms_error_rad, 2*chattering_rad)**2").evaluate(
        {"rms_error_rad": np.array([0.1]), "chattering_rad": np.array([0.2])}).tolist() == pytest.approx([0.16])
    for bad, expect in (("__import__('os')", "accepted functions"), ("speed + 1", "unknown metric"),
                        ("rms_error_rad if 1 else 2", "not accepted"), ("1 + 2", "names no metric"),
                        ("rms_error_rad.real", "not accepted")):
        with pytest.raises(ParameterError, match=expect):
            parse_objective(bad)


# -- a real cluster ----------------------------------------------------------------------
@pytest.fixture
def dask_cluster(tmp_path: Path) -> Iterator[str]:
    """``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1 (ports chosen by the OS, no dashboard)."""
    info = tmp_path / "scheduler.json"
    common = ["--no-dashboard"]
    procs = [subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0", "--scheduler-file",
                               str(info), *common], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not info.exists() or not info.read_text().strip():
            assert time.monotonic() < deadline and procs[0].poll() is None, "the scheduler did not start"
            time.sleep(0.2)
        time.sleep(0.2)
        address = json.loads(info.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for _ in range(2):
            procs.append(subprocess.Popen([str(DASK), "worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                                           "--nworkers", "1", *common], stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=90)
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def test_campaign_on_a_dask_cluster_equals_the_local_run(tmp_path: Path, dask_cluster: str) -> None:
    args = ["campaign", "--scenarios", "12", "--duration", "1.0", *VARY, "--seed", "4", "--batch-size", "3",
            "--spec", "chattering_rad<=0.005", "--no-progress"]
    remote = smc_process(*args, "--scheduler", dask_cluster, "--out", str(tmp_path / "remote"), "--json")
    assert remote.returncode == 0, remote.stderr
    local = smc(*args, "--workers", "1", "--out", str(tmp_path / "local"))
    assert local.returncode == 0, local.stderr
    assert json.loads(remote.stdout)["campaign"]["executor"] == f"{dask_cluster} (2 workers)"
    cluster_rows, local_rows = rows(tmp_path / "remote" / "scenarios.csv"), rows(tmp_path / "local" / "scenarios.csv")
    assert [r["index"] for r in cluster_rows] == [str(i) for i in range(12)]
    assert cluster_rows == local_rows  # every value, to the last digit
    # the rows are the scenarios they say: a noiseless one simulated alone, outside the campaign's code
    quiet = next(r for r in local_rows if float(r["plant.noise_std_rad"]) == 0.0)
    mismatch = float(quiet["controller.model.resistance_20c_ohm"])
    alone = run(Scenario(duration_s=1.0, plant_params={"temperature_c": float(quiet["plant.temperature_c"]),
                                                       "load_torque_nm": float(quiet["plant.load_torque_nm"])},
                         model_params={"resistance_20c_ohm": mismatch})).metrics()
    for key in ("rms_error_rad", "chattering_rad", "max_abs_error_rad"):
        assert float(quiet[key]) == pytest.approx(alone[key], rel=1e-9, abs=1e-15)
    summary = json.loads((tmp_path / "local" / "summary.json").read_text())
    chat = np.array([float(r["chattering_rad"]) for r in local_rows])
    assert summary["specs"]["chattering_rad<=0.005"]["pass_rate"] == pytest.approx(np.mean(chat <= 0.005))
    assert summary["metrics"]["chattering_rad"]["q100"] == pytest.approx(chat.max())
    assert summary["worst"]["chattering_rad<=0.005"][0]["index"] == int(np.argmax(chat))
    assert {p.name for p in (tmp_path / "local").glob("*.png")} == {
        "metric_vs_plant.temperature_c.png", "metric_vs_plant.load_torque_nm.png",
        "metric_vs_controller.model.resistance_20c_ohm.png", "metric_vs_plant.noise_std_rad.png", "pass_fail.png"}


def _hold_port(port: int) -> socket.socket | None:
    """A listening socket on 127.0.0.1:``port``, or None when something else holds it already."""
    sock = socket.socket()
    try:
        sock.bind(("127.0.0.1", port))
    except OSError:
        sock.close()
        return None
    sock.listen()
    return sock


def test_ctrl_c_keeps_a_valid_partial_campaign(tmp_path: Path) -> None:
    """Also: with Dask's default HTTP port (8787) taken, as by another campaign running at once, the campaign's
    first line on stderr is still its progress bar (no "Port 8787 is already in use" warning)."""
    out = tmp_path / "c"
    held = _hold_port(8787)
    proc = subprocess.Popen([*SMC, "campaign", "--scenarios", "400", "--duration", "0.5", "--batch-size", "2",
                             "--workers", "1", "--vary", "temperature_c=uniform(20,100)", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    assert proc.stderr is not None
    try:
        first = proc.stderr.readline()  # the progress bar's first line: scenarios are done
    finally:
        if held is not None:
            held.close()
    assert "smc campaign [" in first, first
    os.killpg(proc.pid, signal.SIGINT)  # as Ctrl-C in a terminal: the whole process group
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr, stderr
    done = rows(out / "scenarios.csv")
    assert 0 < len(done) < 400
    assert [int(r["index"]) for r in done] == sorted(int(r["index"]) for r in done)
    assert all(r["rms_error_rad"] and float(r["rms_error_rad"]) > 0.0 for r in done)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["campaign"]["complete"] is False and summary["campaign"]["done"] == len(done)


# -- tuning ------------------------------------------------------------------------------
def test_default_bound_is_the_standard_family_limit_of_the_shipped_gains() -> None:
    from smc_control.laws.second_order import SuperTwistingParams

    # k2 = 2e4 >= 1.1 C (and k1 = 300 >= 1.5 (k2/1.1)^(1/2) = 202): C up to 2e4/1.1
    assert default_bound("super_twisting", {"k1": 300.0, "k2": 2.0e4}, SuperTwistingParams) == pytest.approx(
        2.0e4 / 1.1, rel=1e-9)


def test_tuned_super_twisting_beats_the_defaults_when_resimulated(tmp_path: Path) -> None:
    out = tmp_path / "t"
    p = smc("tune", "--plant", "egr", "--law", "super_twisting", "--duration", "2", "--budget", "8", "--robust", "4",
            "--corners", "--seed", "7", "--objective", "rms_error_rad + 10*chattering_rad", "--out", str(out),
            "--no-progress", "--json")
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    best = read_params_file(out / "best.yaml").for_node("/controller")
    assert best["law"] == "super_twisting"
    k1, k2 = best["super_twisting.k1"], best["super_twisting.k2"]
    assert isinstance(k1, float) and isinstance(k2, float)
    b = summary["bounds"]
    assert check_super_twisting(k1, k2, DisturbanceBounds(b["c"], b["k_min"], b["k_max"])) == []
    # the tuner's scenarios, simulated again here with run_batch (not the executor, not the tuner)
    sc_rows = rows(out / "scenarios.csv")
    assert len(sc_rows) == 8 + 4  # the 2^3 corners and the draws
    axes = {k: np.array([float(r[k]) for r in sc_rows]) for k in sc_rows[0] if k != "index"}

    def worst(gains: dict[str, float]) -> float:
        sc = Scenario(duration_s=2.0, law_params=gains)
        _, metrics = run_batch(sc, axes, workers=1)
        return max(m["rms_error_rad"] + 10.0 * m["chattering_rad"] for m in metrics)

    tuned, default = worst({"k1": k1, "k2": k2}), worst({})
    assert tuned < default
    assert tuned == pytest.approx(summary["best"]["objective"], rel=1e-6)
    # the same file drives smc sim unchanged
    sim = smc("sim", "--duration", "2", "--params-file", str(out / "best.yaml"), "--json")
    assert sim.returncode == 0, sim.stderr
    direct = smc("sim", "--duration", "2", "--param", f"super_twisting.k1={k1!r}", "--param",
                 f"controller.super_twisting.k2={k2!r}", "--json")
    assert json.loads(sim.stdout)["rms_error_rad"] == json.loads(direct.stdout)["rms_error_rad"]
    history = rows(out / "history.csv")
    assert sum(r["simulated"] == "1" for r in history) == 8
    assert history[0]["controller.super_twisting.k1"] == "300.0"
    assert history[0]["controller.super_twisting.k2"] == "20000.0"  # the defaults are the first trial
    assert (out / "objective.png").stat().st_size > 0


def test_tune_refusals_exit_2_in_one_line(tmp_path: Path) -> None:
    for args, expect in ((["--search", "k9=uniform(1,2)"], "expected GAIN=DIST"),
                         (["--search", "super_twisting.k1=uniform(-5,2)"], "outside the declared range"),
                         (["--objective", "rms_error_rad +"], "not an expression"),
                         (["--bounds", "1,2"], "C,KM_MIN,KM_MAX"),
                         (["--quantile", "2"], "within [0, 1]"),
                         (["--vary", "super_twisting.k1=uniform(1,2)"], "what smc tune searches")):
        p = smc("tune", "--out", str(tmp_path / "t"), *args)
        assert p.returncode == 2 and p.stderr.startswith("smc tune: ") and expect in p.stderr, (args, p.stderr)
        assert p.stderr.count("\n") == 1


def test_sim_params_file_refuses_another_plant_or_no_controller(tmp_path: Path) -> None:
    other = tmp_path / "sea.yaml"
    other.write_text("/controller:\n  ros__parameters:\n    plant: sea\n    law: super_twisting\n")
    none = tmp_path / "none.yaml"
    none.write_text("/robot:\n  ros__parameters:\n    temperature_c: 50.0\n")
    cases = ((other, "the controller's plant is 'sea', not 'egr'"), (none, "section(s) /robot name no node"))
    for path, expect in cases:
        p = smc("sim", "--duration", "0.1", "--params-file", str(path))
        assert p.returncode == 2 and expect in p.stderr and p.stderr.count("\n") == 1, p.stderr
    plant = tmp_path / "plant.yaml"  # every node's section is read, the plant's too
    plant.write_text("/plant:\n  ros__parameters:\n    temperature_c: 50.0\n")
    runs = [smc("sim", "--duration", "0.3", "--json", *args) for args in
            (["--params-file", str(plant)], ["--temperature", "50"], [])]
    rms = [json.loads(r.stdout)["rms_error_rad"] for r in runs]
    assert rms[0] == rms[1] != rms[2]


def test_a_campaign_keeps_every_metric_of_smc_sims_table_but_the_timings() -> None:
    """The campaign's metric names (:data:`smc_control.metrics.METRIC_KEYS`) and ``smc sim``'s table keep one list."""
    from smc_control.commands.sim import TABLE_KEYS
    from smc_control.study.campaign import METRICS

    assert tuple(k for k in TABLE_KEYS if k not in ("sim_s", "wall_s")) == METRICS


def test_robust_value_and_corner_scenarios() -> None:
    from smc_control.study.tuning import robust_scenarios, robust_value

    values = np.array([3.0, 1.0, 2.0, 4.0])
    assert robust_value(values, None) == 4.0
    assert robust_value(values, 0.5) == 3.0  # the next value up, not an interpolation
    assert robust_value(np.array([1.0, math.inf]), 0.5) == math.inf
    dists = [parse_vary("plant.temperature_c=uniform(20,100)"), parse_vary("model.resistance_20c_ohm=normal(3.35,0.1)"),
             parse_vary("plant.noise_std_rad=[0,1e-4,5e-5]")]
    sc = robust_scenarios(dists, 3, 1, corners=True)
    corners = {(t, n) for t, n in zip(sc["plant.temperature_c"][:4], sc["plant.noise_std_rad"][:4], strict=True)}
    assert corners == {(20.0, 0.0), (20.0, 1e-4), (100.0, 0.0), (100.0, 1e-4)}
    assert np.all(sc["model.resistance_20c_ohm"][:4] == 3.35)  # an unbounded axis stays at its mean
    drawn = sample(dists, 3, 1)
    assert all(np.array_equal(sc[k][4:], drawn[k]) for k in drawn)  # the draws follow, as without corners


def test_every_axis_of_tunes_default_range_reaches_the_loop() -> None:
    """The default robust range varies what the law is not told (the nominal-model rule): each axis alone, at
    the end of its range, changes the run; a model field the law does not use (the model's load) does not."""
    from smc_control.commands.tune import OPERATING_RANGES

    base = Scenario(plant="egr", law="super_twisting", trajectory="egr_benchmark", duration_s=2.0)
    nominal = run(base).metrics()["rms_error_rad"]
    from smc_control import parameters

    specs = parameters.experiment_specs("egr", "egr_benchmark")
    for item in OPERATING_RANGES["egr"]:
        name, dist = parse_vary(item)
        key = ".".join(parameters.resolve(specs, name, "--vary"))
        sc = parameters.with_values(base, {key: float(dist.args[1])})
        assert sc != base and run(sc).metrics()["rms_error_rad"] != nominal, item
    assert "brake_torque_nm=uniform(0,0.025)" in OPERATING_RANGES["egr"]  # the paper's load, a friction
    told = Scenario(**{**base.__dict__, "model_params": {"load_torque_nm": 0.025}})
    assert run(told).metrics()["rms_error_rad"] == nominal
