"""``smc run --fault``: faults injected into the real node processes, recorded, and reported by ``smc analyze``.

One run (EGR benchmark, super-twisting on S2, ``command_timeout_s`` 50 ms), three faults:

    t = 0.6 s  controller stopped (SIGSTOP) for 0.4 s: the watchdog trips, the loop closes again after SIGCONT
    t = 1.4 s  controller restarted (SIGKILL, a new process 0.2 s later): trip, then the new controller closes it
    t = 12 s   controller killed: trip, the valve closes on its spring (the safe state), the loop stays open
               (the restarted controller has 10.4 s to come up: a new interpreter, numba's cached kernels and DDS
               discovery take about 2.6 s of CPU; beside the running bench on a loaded machine they took 4.4 s,
               and more than 6.4 s once)

The run must go on through all three (exit 0, whole bag); the bag holds the faults; ``smc analyze --json``
reports each one with trip latencies within the timeout plus a few periods, and the valve closed within 1.5 s.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from smc_control import bags
from smc_control.analysis.fault_report import read_fault_records
from smc_control.fault_plan import parse_fault, parse_faults
from smc_control.runtime.spec import unavailable_reason
from smc_msgs_py import topics
from smc_msgs_py.schema import ParameterError

_UNAVAILABLE = unavailable_reason()

TIMEOUT_S = 0.05
TRIP_SLACK_S = 0.03
"""A trip comes at the first plant tick after the timeout ran out: timeout + one period on a quiet machine; the
slack covers a loaded one (the fault's own time is taken just before the signal is sent)."""
FAULTS = ("controller:stop:0.4@0.6", "controller:restart:0.2@1.4", "controller:kill@12")


@pytest.fixture(scope="module")
def fault_run(tmp_path_factory: pytest.TempPathFactory, module_domain_id: int) -> Iterator[dict[str, Any]]:
    if _UNAVAILABLE:
        pytest.skip(f"EGR scenario not available: {_UNAVAILABLE}")
    tmp = tmp_path_factory.mktemp("fault_injection")
    bag = tmp / "bag"
    cmd = [sys.executable, "-m", "smc_control.cli", "run", "--duration", "13", "--bag", str(bag),
           "--start-delay", "0.3", "--domain-id", str(module_domain_id),
           "--param", f"plant.command_timeout_s={TIMEOUT_S}"]
    for f in FAULTS:
        cmd += ["--fault", f]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=180, check=False)
    analyzed = subprocess.run([sys.executable, "-m", "smc_control.cli", "analyze", str(bag), "--json"],
                              capture_output=True, text=True, timeout=120, check=False)
    yield {"bag": bag, "run": run, "analyzed": analyzed}


def test_the_run_goes_on_through_the_faults(fault_run: dict[str, Any]) -> None:
    run = fault_run["run"]
    assert run.returncode == 0, run.stdout + run.stderr
    for f in FAULTS:
        assert f"fault {f} inject" in run.stdout, run.stdout
    assert "node exit codes" not in run.stdout  # the exits the faults caused are no failure
    report = bags.check_bag(fault_run["bag"], topics.EXPERIMENT_TOPICS)
    assert report.ok, report.summary()


def test_the_bag_records_each_fault_step(fault_run: dict[str, Any]) -> None:
    records = read_fault_records(fault_run["bag"])
    steps = [(r["fault"], r["phase"]) for r in records]
    assert steps == [("controller:stop:0.4@0.6", "inject"), ("controller:stop:0.4@0.6", "continue"),
                     ("controller:restart:0.2@1.4", "inject"), ("controller:restart:0.2@1.4", "restart"),
                     ("controller:kill@12", "inject")]
    late = [r["t_exp_s"] - r["t_s"] for r in records]
    print(f"fault steps done {min(late) * 1e3:.1f} to {max(late) * 1e3:.1f} ms after their planned times")
    # never early; late only by the monitor's spin step (20 ms) on a quiet machine, more on a loaded one: the
    # analysis measures from the recorded time, not the planned one
    assert min(late) >= -1e-9
    assert max(late) < 1.0, records


def test_analyze_reports_trip_safe_and_recovery_times(fault_run: dict[str, Any]) -> None:
    done = fault_run["analyzed"]
    assert done.returncode == 0, done.stderr
    faults = json.loads(done.stdout)["faults"]
    assert [f["fault"] for f in faults] == list(FAULTS)
    for f in faults:
        # What is measured: ``watchdog_trip_s`` runs from the fault's injection (the monitor's clock read just before
        # it sends the signal) to the stamp of the plant tick that tripped; the watchdog itself counts from the
        # arrival of the last command it accepted, ``trip_command_age_s`` before that tick. That command came before
        # the injection, by one command interval on a quiet machine, by several when the loaded controller (no
        # real-time priority) had not answered for a few periods (measured 47.2 to 47.8 ms from the injection for a
        # 50 ms timeout: the last command at least 2.2 to 2.8 ms before it). So the exact lower bound is on the
        # watchdog's own count: the plant never trips before the timeout ran out, and trips within a tick (plus
        # the slack of a loaded machine) after it. From the injection, the trip comes after it and no later than
        # the timeout plus that slack (the controller was silenced at the injection).
        lead = f["trip_command_age_s"] - f["watchdog_trip_s"]
        print(f"{f['fault']}: trip {f['watchdog_trip_s']} (command age {f['trip_command_age_s']}: last command "
              f"{lead * 1e3:.2f} ms before the injection), safe {f['safe_s']}, recovery {f['recovery_s']}")
        assert TIMEOUT_S < f["trip_command_age_s"] <= TIMEOUT_S + TRIP_SLACK_S, f
        assert 0.0 < f["watchdog_trip_s"] <= TIMEOUT_S + TRIP_SLACK_S, f
    stop, restart, kill = faults
    assert 0.4 <= stop["recovery_s"] <= 0.4 + 0.5, stop
    assert 0.2 <= restart["recovery_s"] <= 10.4, restart  # a new process: interpreter, kernels, DDS discovery
    assert kill["recovery_s"] is None
    # the killed controller leaves 0 V: the spring closes the valve, well within 1.5 s, after the trip
    assert kill["safe_s"] is not None and kill["watchdog_trip_s"] < kill["safe_s"] <= 1.5, kill


def test_analyze_refuses_a_trajectory_the_bag_contradicts(fault_run: dict[str, Any]) -> None:
    done = subprocess.run([sys.executable, "-m", "smc_control.cli", "analyze", str(fault_run["bag"]),
                           "--trajectory", "egr_step"], capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 2, done.stdout + done.stderr
    assert "records trajectory 'egr_benchmark'" in done.stderr and "Traceback" not in done.stderr


@pytest.mark.parametrize("text", ["controller:kill", "recorder:kill@1", "controller:explode@1", "controller:stop@1",
                                  "controller:stop:-1@1", "controller:kill:2@1", "plant:kill@nan"])
def test_bad_fault_specs_are_refused(text: str) -> None:
    with pytest.raises(ParameterError, match="--fault"):
        parse_fault(text)


def test_overlapping_faults_of_one_node_are_refused() -> None:
    with pytest.raises(ParameterError, match="still under an earlier fault"):
        parse_faults(["controller:stop:2@1", "controller:kill@2"])
    assert [f.text for f in parse_faults(["plant:kill@3", "controller:restart@1"])] == ["controller:restart@1",
                                                                                        "plant:kill@3"]


def test_a_bad_fault_exits_2_before_any_node_starts(tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, "-m", "smc_control.cli", "run", "--bag", str(tmp_path / "b"),
                           "--duration", "2", "--fault", "controller:kill@5"], capture_output=True, text=True,
                          timeout=60, check=False)
    assert done.returncode == 2 and "after the end of the run" in done.stderr, done.stderr
    assert not (tmp_path / "b").exists()


def test_analyze_warns_when_metadata_and_storage_disagree(fault_run: dict[str, Any], tmp_path: Path) -> None:
    import shutil

    bag = tmp_path / "bag"
    shutil.copytree(fault_run["bag"], bag)
    meta = bag / "metadata.yaml"
    text = meta.read_text()
    n = bags.list_topics(bag)[topics.JOINT_STATES].count
    meta.write_text(text.replace(f"message_count: {n}\n", f"message_count: {n + 7}\n", 1))
    assert bags.list_topics(bag)[topics.JOINT_STATES].count == n + 7
    done = subprocess.run([sys.executable, "-m", "smc_control.cli", "analyze", str(bag)], capture_output=True,
                          text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    warnings = [line for line in done.stderr.splitlines() if "warning" in line]
    assert any(f"metadata says {n + 7} messages, storage holds {n}" in w for w in warnings), done.stderr
    clean = subprocess.run([sys.executable, "-m", "smc_control.cli", "analyze", str(fault_run["bag"])],
                           capture_output=True, text=True, timeout=120, check=False)
    assert "warning" not in clean.stderr, clean.stderr
