"""The offline tools under bad input and a failing cluster: limits refused before anything is allocated, an
objective checked before any scenario runs, a campaign that loses a worker or its scheduler, ``--resume``.
Small counts and short trajectories: the machine is slow."""

from __future__ import annotations

import csv
import json
import resource
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest
from conftest import smc_in_process

from smc_control.batch import run_batch
from smc_control.simulator import Scenario
from smc_msgs_py.schema import ParameterError

SMC = [sys.executable, "-m", "smc_control.cli"]
DASK = Path(sys.executable).with_name("dask")
VARY = ["--vary", "temperature_c=uniform(20,100)"]


def smc(*args: str, timeout: float = 300, memory_bytes: int | None = None) -> subprocess.CompletedProcess[str]:
    """In this process, or in a process of its own with at most ``memory_bytes`` of address space."""
    if memory_bytes is None:
        return smc_in_process(*args)

    def limit() -> None:  # the child may not take more than this address space: a big allocation fails
        if memory_bytes is not None:
            resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))
    return subprocess.run([*SMC, *args], capture_output=True, text=True, timeout=timeout, preexec_fn=limit)


def rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def one_line(stderr: str, expect: str, prefix: str = "smc campaign: ") -> None:
    assert stderr.startswith(prefix) and stderr.count("\n") == 1 and expect in stderr, stderr


def wait_rows(path: Path, n: int, proc: subprocess.Popen[str], timeout: float = 180) -> int:
    """Rows (header excluded) in the campaign's streamed scenarios.csv once there are at least ``n``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        got = max(0, path.read_text().count("\n") - 1) if path.exists() else 0
        if got >= n:
            return got
        time.sleep(0.1)
    raise AssertionError(f"fewer than {n} rows in {path} while the campaign ran")


def test_huge_campaign_is_refused_before_any_allocation(tmp_path: Path) -> None:
    # 1e9 scenarios: 8 GB for one sampled axis alone; the child may have 4 GB of address space
    p = smc("campaign", "--scenarios", "1000000000", *VARY, "--out", str(tmp_path / "c"), memory_bytes=4 << 30)
    assert p.returncode == 2, p.stderr
    one_line(p.stderr, "--scenarios 1000000000: 1000000000 scenarios exceed the limit of 1000000 (SMC_MAX_SCENARIOS")
    assert not (tmp_path / "c" / "scenarios.csv").exists()
    p = smc("tune", "--robust", "2000000", "--out", str(tmp_path / "t"), memory_bytes=4 << 30)
    assert p.returncode == 2, p.stderr
    one_line(p.stderr, "SMC_MAX_SCENARIOS", "smc tune: ")


def test_grid_and_batch_memory_limits(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    values = ",".join(str(20 + 0.2 * i) for i in range(401))
    loads = ",".join(str(1e-4 * i) for i in range(250))
    p = smc("sim", "--grid", f"temperature_c={values}", "--grid", f"load_torque_nm={loads}", memory_bytes=4 << 30)
    assert p.returncode == 2, p.stderr
    one_line(p.stderr, "--grid: 100250 scenarios exceed the limit of 100000 (SMC_MAX_GRID", "smc sim: ")
    # the traces of a batch: 3000 scenarios of the 12 s benchmark are 4 signals x 12001 samples x 8 B each
    monkeypatch.setenv("SMC_MAX_BATCH_BYTES", "1e9")
    with pytest.raises(ParameterError, match=r"run_batch \(3000 scenarios\): 1152096000 bytes .* SMC_MAX_BATCH_BYTES"):
        run_batch(Scenario(), {"plant.temperature_c": [20.0] * 3000})
    p = smc("campaign", "--scenarios", "3000", "--batch-size", "3000", *VARY, "--out", str(tmp_path / "c"))
    assert p.returncode == 2, p.stderr
    one_line(p.stderr, "--batch-size 3000 (3000 scenarios): 1152096000 bytes of traces in one batch exceed")


def test_objective_is_evaluated_before_any_scenario_runs(tmp_path: Path) -> None:
    out = tmp_path / "t"
    p = smc("tune", "--objective", "rms_error_rad + 1/0", "--budget", "1", "--robust", "1", "--duration", "0.2",
            "--workers", "1", "--no-progress", "--out", str(out))
    assert p.returncode == 2, p.stderr
    one_line(p.stderr, "--objective 'rms_error_rad + 1/0': ZeroDivisionError", "smc tune: ")
    assert not (out / "history.csv").exists()


CAMPAIGN = ["campaign", "--scenarios", "10", "--duration", "0.3", "--batch-size", "3", "--workers", "1", *VARY,
            "--seed", "5", "--no-progress"]


def test_resume_runs_only_the_unfinished_batches(tmp_path: Path) -> None:
    out = tmp_path / "c"
    assert smc(*CAMPAIGN, "--out", str(out)).returncode == 0
    full = (out / "scenarios.csv").read_text()
    lines = full.splitlines(keepends=True)
    # as a campaign killed while writing: scenarios 0..5 (batches 0 and 1) whole, scenario 6's row cut short
    (out / "scenarios.csv").write_text("".join(lines[:7]) + lines[7][:25])
    p = smc(*CAMPAIGN, "--out", str(out), "--resume", "--json")
    assert p.returncode == 0, p.stderr
    c = json.loads(p.stdout)["campaign"]
    assert (c["resumed"], c["run"], c["done"], c["complete"]) == (6, 4, 10, True)  # batches 2 and 3 only
    assert (out / "scenarios.csv").read_text() == full
    p = smc(*[a if a != "5" else "6" for a in CAMPAIGN], "--out", str(out), "--resume")
    assert p.returncode == 2, p.stderr
    one_line(p.stderr, "was run with other arguments (seed)")
    p = smc(*CAMPAIGN, "--out", str(tmp_path / "none"), "--resume")
    assert p.returncode == 2 and "holds no campaign" in p.stderr, p.stderr


def _workers_of(pid: int) -> list[psutil.Process]:
    """The local cluster's worker processes (children started by multiprocessing, not its resource tracker)."""
    return [c for c in psutil.Process(pid).children() if "spawn_main" in " ".join(c.cmdline())]


def test_a_lost_worker_costs_no_scenario_and_no_hang(tmp_path: Path) -> None:
    out = tmp_path / "c"
    proc = subprocess.Popen([*SMC, "campaign", "--scenarios", "300", "--duration", "0.5", "--batch-size", "2",
                             "--workers", "2", *VARY, "--no-progress", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_rows(out / "scenarios.csv", 10, proc)
        workers = _workers_of(proc.pid)
        assert len(workers) == 2, workers
        workers[0].send_signal(signal.SIGKILL)
        _, stderr = proc.communicate(timeout=600)
    finally:
        proc.kill()
    assert "Traceback" not in stderr, stderr
    assert "Dask worker(s) lost; their batches are rescheduled" in stderr, stderr  # told, not silent
    if proc.returncode == 0:
        assert [int(r["index"]) for r in rows(out / "scenarios.csv")] == list(range(300))
    else:
        assert proc.returncode == 1 and stderr.count("\n") == 2, stderr
        assert 10 <= len(rows(out / "scenarios.csv")) < 300


@pytest.fixture
def dask_scheduler(tmp_path: Path) -> Iterator[tuple[str, subprocess.Popen[bytes]]]:
    """``dask scheduler`` and one ``dask worker`` on 127.0.0.1 (ports chosen by the OS, no dashboard)."""
    info = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0", "--scheduler-file",
                               str(info), "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not info.exists() or not info.read_text().strip():
            assert time.monotonic() < deadline and procs[0].poll() is None, "the scheduler did not start"
            time.sleep(0.2)
        time.sleep(0.2)
        address = json.loads(info.read_text())["address"]
        procs.append(subprocess.Popen([str(DASK), "worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                                       "--nworkers", "1", "--no-dashboard"], stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(1, timeout=90)
        yield address, procs[0]
    finally:
        for p in reversed(procs):
            p.kill()
            p.wait()


def test_a_lost_scheduler_keeps_the_rows_done(tmp_path: Path,
                                              dask_scheduler: tuple[str, subprocess.Popen[bytes]]) -> None:
    address, scheduler = dask_scheduler
    out = tmp_path / "c"
    proc = subprocess.Popen([*SMC, "campaign", "--scenarios", "3000", "--duration", "0.5", "--batch-size", "5",
                             "--scheduler", address, *VARY, "--no-progress", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        seen = wait_rows(out / "scenarios.csv", 20, proc)
        scheduler.kill()
        _, stderr = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert proc.returncode == 1, stderr
    one_line(stderr, "lost the Dask scheduler")
    kept = rows(out / "scenarios.csv")
    assert seen <= len(kept) < 3000 and f"; {len(kept)} of 3000 scenarios kept in {out}" in stderr, stderr
    assert [int(r["index"]) for r in kept] == sorted(int(r["index"]) for r in kept)
    assert json.loads((out / "summary.json").read_text())["campaign"]["complete"] is False
