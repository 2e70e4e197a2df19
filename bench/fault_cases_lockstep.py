"""Fault cases of foreign sources, for the lead's fault table: each a real ``smc run`` beside a foreign node.

    .venv/bin/python bench/fault_cases_lockstep.py [--domain-id N] [--out DIR] [--only NAME,NAME]

A benchmark, not a test: it asserts nothing and prints the markdown table ``| case | what happened | figure |``.
Each ``case_NAME(domain, out)`` runs ``smc`` as a user would (``[sys.executable, "-m", "smc_control.cli", "run",
...]``) and the foreign publisher (``bench/foreign_publisher.py``) in a process of its own, and returns its rows:

* ``foreign_joint_states``: a foreign JointState publisher (500 Hz) present when ``smc run --lockstep`` starts;
* ``foreign_clock_0_1``: a foreign ``/clock`` sweeping 0..1 s, started once the lockstep run goes;
* ``foreign_clock_4e9``: the same at 4e9 s (wraps to a negative int32 on the wire);
* ``big_joint_state``: 10^5-element JointStates at 2 kHz beside a composed real-time ``smc run`` of 4 s (plant
  rate, watchdog trips, ticks missed, longest period from the bag's ``/plant/diagnostics``; the controller's
  ``joint_states:oversized`` log line; exit code).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from smc_msgs_py.environment import apply_defaults

REPO = Path(__file__).resolve().parent.parent
SMC = [sys.executable, "-m", "smc_control.cli"]
PUBLISHER = [sys.executable, str(REPO / "bench" / "foreign_publisher.py")]
Row = tuple[str, str, str]


def _env(domain: int) -> dict[str, str]:
    env = apply_defaults(dict(os.environ))
    env["ROS_DOMAIN_ID"] = str(domain)
    return env


def _failed_line(text: str) -> str:
    lines = [ln for ln in text.splitlines() if "run failed" in ln]
    line = lines[0] if lines else "(no failure line)"
    return line[:300]


def _marked(bag: Path) -> str:
    from smc_control import bags
    from smc_control.analysis.fault_report import read_fault_records
    from smc_msgs_py import topics

    if not (bag / "metadata.yaml").is_file():
        return "no metadata.yaml"
    marks = [r for r in read_fault_records(bag) if r.get("action") == "foreign_publisher"]
    whole = bags.check_bag(bag, [topics.JOINT_STATES, topics.CONTROLLER_STATE]).ok
    return f"bag {'whole' if whole else 'not whole'}, {len(marks)} foreign_publisher mark(s)"


def _lockstep(domain: int, out: Path, name: str, pub_args: list[str], at_start: bool, duration: float) -> Row:
    d = out / name
    d.mkdir(parents=True, exist_ok=True)
    bag = d / "bag"
    env = _env(domain)
    pub = None
    if at_start:
        pub = subprocess.Popen([*PUBLISHER, *pub_args], env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
        time.sleep(1.0)
    t0 = time.monotonic()
    run = subprocess.Popen([*SMC, "run", "--lockstep", "--duration", f"{duration:g}", "--bag", str(bag),
                            "--start-delay", "0.3"], env=env, text=True, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT)
    head = ""
    if not at_start:
        assert run.stdout is not None
        while "experiment running" not in head and run.poll() is None:
            head += run.stdout.readline()
        pub = subprocess.Popen([*PUBLISHER, *pub_args], env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    try:
        text, _ = run.communicate(timeout=300)
        code = str(run.returncode)
    except subprocess.TimeoutExpired:
        run.kill()
        text, _ = run.communicate()
        code = "hung (killed at 300 s)"
    wall = time.monotonic() - t0
    if pub is not None:
        pub.terminate()
        pub.wait(20)
    text = head + text
    return (name, _failed_line(text), f"exit {code} after {wall:.1f} s; {_marked(bag)}")


def case_foreign_joint_states(domain: int, out: Path) -> list[Row]:
    return [_lockstep(domain, out, "foreign_joint_states", ["joint_states", "--rate", "500", "--name", "stray_sim"],
                      at_start=True, duration=3.0)]


def case_foreign_clock_0_1(domain: int, out: Path) -> list[Row]:
    return [_lockstep(domain, out, "foreign_clock_0_1", ["clock", "--clock-from", "0", "--clock-to", "1",
                                                         "--rate", "100", "--name", "stray_clock"],
                      at_start=False, duration=60.0)]


def case_foreign_clock_4e9(domain: int, out: Path) -> list[Row]:
    return [_lockstep(domain, out, "foreign_clock_4e9", ["clock", "--clock-from", "4e9", "--rate", "100",
                                                         "--name", "stray_clock"],
                      at_start=False, duration=60.0)]


def _column(series: object, name: str) -> np.ndarray:
    offset = 0
    for label, size in zip(series.labels, series.sizes, strict=True):  # type: ignore[attr-defined]
        if label == name:
            return series.data[:, offset]  # type: ignore[attr-defined,no-any-return]
        offset += size
    raise KeyError(name)


def case_big_joint_state(domain: int, out: Path) -> list[Row]:
    from smc_control import bags
    from smc_msgs_py.layouts import DIAGNOSTIC_EVENTS

    d = out / "big_joint_state"
    d.mkdir(parents=True, exist_ok=True)
    bag = d / "bag"
    env = _env(domain)
    pub = subprocess.Popen([*PUBLISHER, "joint_states", "--elements", "100000", "--rate", "2000", "--name",
                            "big_js"], env=env, text=True, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    time.sleep(1.0)
    done = subprocess.run([*SMC, "run", "--duration", "4", "--bag", str(bag), "--start-delay", "0.3"], env=env,
                          text=True, capture_output=True, timeout=300, check=False)
    pub.terminate()
    sent = (pub.communicate(timeout=20)[0] or "").strip()
    figure = f"exit {done.returncode}; publisher {sent}"
    try:
        diag = bags.read_float_arrays(bag, "/plant/diagnostics")
        ev = _column(diag, "event")
        periodic = ev == DIAGNOSTIC_EVENTS["periodic"]
        figure += (f"; plant {int(_column(diag, 'steps')[-1])} steps, mean rate "
                   f"{_column(diag, 'mean_rate_hz')[-1]:.0f} Hz, ticks missed {int(_column(diag, 'ticks_missed')[-1])},"
                   f" watchdog trips {int(np.sum(ev == DIAGNOSTIC_EVENTS['watchdog_tripped']))}, longest period "
                   f"{np.nanmax(_column(diag, 'window_max_period_s')[periodic]) * 1e3:.1f} ms")
    except (bags.BagError, KeyError, ValueError) as err:
        figure += f"; no diagnostics ({err})"
    logs = "".join(p.read_text(errors="replace") for p in (d / "bag_run" / "logs").glob("*.log"))
    refused = re.findall(r"joint state refused unread[^\n]*", logs)
    what = f"{len(refused)} oversized log line(s)" + (f": {refused[-1][:160]}" if refused else "")
    return [("big_joint_state (10^5 elements, 2 kHz, composed)", what, figure)]


CASES: dict[str, Callable[[int, Path], list[Row]]] = {
    "foreign_joint_states": case_foreign_joint_states,
    "foreign_clock_0_1": case_foreign_clock_0_1,
    "foreign_clock_4e9": case_foreign_clock_4e9,
    "big_joint_state": case_big_joint_state,
}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "") or 171))
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--only", default="", help="comma-separated case names")
    args = p.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="fault_cases_lockstep_"))
    names = [n for n in args.only.split(",") if n] or list(CASES)
    print(f"load before: {Path('/proc/loadavg').read_text().strip()}")
    rows: list[Row] = []
    for k, name in enumerate(names):
        rows += CASES[name](args.domain_id + k, out / name)

    def cell(s: str) -> str:
        return s.replace("|", "\\|").replace("\n", " ")

    print("| case | what happened | figure |")
    print("|---|---|---|")
    for row in rows:
        print("| " + " | ".join(cell(c) for c in row) + " |")
    print(f"load after: {Path('/proc/loadavg').read_text().strip()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
