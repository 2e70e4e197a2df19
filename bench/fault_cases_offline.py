"""Fault cases of the offline tools (``smc campaign``, ``smc tune``, ``smc sim --grid``), run as a user runs them.

Each ``case_NAME(domain, out)`` runs the real ``smc`` commands (``python -m smc_control.cli ...``) and returns rows
(case, what happened, figure) read from their exit codes, output and files. ``domain`` is the ROS domain given to
the children (the offline tools start no ROS node; it keeps them in the caller's range anyway).

    .venv/bin/python bench/fault_cases_offline.py [--domain N] [--out DIR]

prints the markdown table of every case.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

SMC = [sys.executable, "-m", "smc_control.cli"]
DASK = Path(sys.executable).with_name("dask")
VARY = ["--vary", "temperature_c=uniform(20,100)"]
Row = tuple[str, str, str]


def _env(domain: int) -> dict[str, str]:
    return {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


def _run(args: list[str], domain: int, timeout: float = 600) -> tuple[subprocess.CompletedProcess[str], float, float]:
    """(completed process, wall s, peak RSS of the child in MB)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([*SMC, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=_env(domain))
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    wall = time.perf_counter() - t0
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err), wall, _peak_rss_mb()


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024  # the largest child so far


def _rows(path: Path) -> int:
    return max(0, path.read_text().count("\n") - 1) if path.exists() else 0


def _last(stderr: str) -> str:
    lines = stderr.strip().splitlines()
    return lines[-1] if lines else ""


def _wait_rows(path: Path, n: int, proc: subprocess.Popen[str], timeout: float = 300) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if (got := _rows(path)) >= n:
            return got
        time.sleep(0.1)
    return _rows(path)


def case_param_names(domain: int, out: Path) -> list[Row]:
    """Old, ambiguous and bare parameter names: one line, exit 2, naming the spelling to use; nothing starts."""
    rows: list[Row] = []
    for args in (["sim", "--param", "law.k1=250"], ["sim", "--param", "param_set=bench"],
                 ["run", "--domain-id", str(domain), "--duration", "1", "--bag", str(out / "bag"),
                  "--param", "k1=250"]):
        done, wall, _ = _run(args, domain)
        lines = done.stderr.strip().splitlines()
        rows.append((f"smc {' '.join(args[:1] + args[-2:])}", f"exit {done.returncode}, {len(lines)} line(s) "
                     f"in {wall:.1f} s; bag made: {(out / 'bag').exists()}", _last(done.stderr)))
    return rows


def case_campaign_1e9(domain: int, out: Path) -> list[Row]:
    p, wall, _ = _run(["campaign", "--scenarios", "1000000000", *VARY, "--out", str(out / "c1e9")], domain)
    rss = _peak_rss_mb()
    return [("campaign --scenarios 1e9", f"exit {p.returncode}: {_last(p.stderr)}",
             f"refused in {wall:.1f} s, peak RSS of the children so far {rss:.0f} MB")]


def case_grid_too_large(domain: int, out: Path) -> list[Row]:
    temps = ",".join(f"{20 + 0.1 * i:.1f}" for i in range(801))
    loads = ",".join(f"{1e-4 * i:.4f}" for i in range(251))
    p, wall, _ = _run(["sim", "--grid", f"temperature_c={temps}", "--grid", f"load_torque_nm={loads}"], domain)
    return [("sim --grid 801 x 251", f"exit {p.returncode}: {_last(p.stderr)}", f"refused in {wall:.1f} s")]


def case_objective_div0(domain: int, out: Path) -> list[Row]:
    p, wall, _ = _run(["tune", "--objective", "rms_error_rad + 1/0", "--budget", "2", "--robust", "4",
                       "--no-progress", "--out", str(out / "t")], domain)
    return [("tune --objective 'rms_error_rad + 1/0'", f"exit {p.returncode}: {_last(p.stderr)}",
             f"refused in {wall:.1f} s, {'no' if not (out / 't' / 'history.csv').exists() else 'a'} history.csv")]


CAMPAIGN = ["campaign", "--scenarios", "3000", "--duration", "0.5", "--batch-size", "5", *VARY, "--seed", "7",
            "--no-progress"]


def case_worker_killed(domain: int, out: Path) -> list[Row]:
    d = out / "worker"
    t0 = time.perf_counter()
    proc = subprocess.Popen([*SMC, *CAMPAIGN, "--workers", "2", "--out", str(d)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=_env(domain))
    seen = _wait_rows(d / "scenarios.csv", 200, proc)
    workers = [c for c in psutil.Process(proc.pid).children() if "spawn_main" in " ".join(c.cmdline())]
    if workers:
        workers[0].kill()
    _, err = proc.communicate(timeout=900)
    wall = time.perf_counter() - t0
    lines = err.strip().splitlines()
    return [("a local worker killed mid-campaign", f"exit {proc.returncode}; stderr: {' / '.join(lines)}",
             f"killed at {seen} rows; {_rows(d / 'scenarios.csv')} of 3000 rows, {wall:.1f} s in all")]


def case_scheduler_killed(domain: int, out: Path) -> list[Row]:
    d = out / "scheduler"
    info = out / "scheduler.json"
    env = _env(domain)
    sched = subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0", "--scheduler-file",
                              str(info), "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             env=env)
    worker = None
    try:
        while not info.exists() or not info.read_text().strip():
            time.sleep(0.2)
        time.sleep(0.2)
        address = json.loads(info.read_text())["address"]
        worker = subprocess.Popen([str(DASK), "worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                                   "--nworkers", "2", "--no-dashboard"], stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL, env=env)
        time.sleep(8)
        proc = subprocess.Popen([*SMC, *CAMPAIGN, "--scheduler", address, "--out", str(d)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=env)
        seen = _wait_rows(d / "scenarios.csv", 500, proc)
        sched.kill()
        t_kill = time.perf_counter()
        _, err = proc.communicate(timeout=600)
        after = time.perf_counter() - t_kill
    finally:
        for q in (worker, sched):
            if q is not None:
                q.kill()
                q.wait()
    lines = err.strip().splitlines()
    kept = _rows(d / "scenarios.csv")
    rows = [("the scheduler killed mid-campaign", f"exit {proc.returncode}; {len(lines)} line(s) of stderr: "
             f"{' / '.join(lines)}", f"killed at {seen} rows, {kept} kept; ended {after:.1f} s after the kill")]
    p, wall, _ = _run([*CAMPAIGN, "--workers", "2", "--out", str(d), "--resume", "--json"], domain)
    if p.returncode == 0:
        c = json.loads(p.stdout)["campaign"]
        rows.append(("--resume after it (local cluster)", f"exit 0, complete {c['complete']}",
                     f"{c['resumed']} rows kept, {c['run']} run (3000 - kept = {3000 - c['resumed']}), {wall:.1f} s"))
    else:
        rows.append(("--resume after it (local cluster)", f"exit {p.returncode}: {_last(p.stderr)}", "-"))
    return rows


CASES = [case_campaign_1e9, case_grid_too_large, case_objective_div0, case_worker_killed, case_scheduler_killed]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "150")))
    parser.add_argument("--out", default=None, help="working folder (default: a temporary one)")
    ns = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(ns.out or tmp)
        out.mkdir(parents=True, exist_ok=True)
        print(f"load average before: {Path('/proc/loadavg').read_text().strip()}")
        table = [row for case in CASES for row in case(ns.domain, out)]
        print(f"load average after: {Path('/proc/loadavg').read_text().strip()}\n")
    print("| case | what happened | figure |\n|---|---|---|")
    for row in table:
        print("| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
