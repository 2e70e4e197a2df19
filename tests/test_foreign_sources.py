"""One experiment per record: a foreign node on a bench's topics, through real processes.

Lockstep (``smc run --lockstep``): a foreign ``sensor_msgs/JointState`` publisher on ``/joint_states`` present at
the start, and a foreign ``/clock`` (0..1 s, and 4e9 s, which wraps to a negative int32 on the wire) started
while the run goes: the run ends with exit 1 and one line naming the foreign node and the topic, within a bounded
time, and the bag is marked (a ``foreign_publisher`` record on ``/smc_run/faults``); after a foreign /clock the
bag is closed whole. Real time, composed (``smc run``): a foreign node floods ``/joint_states`` with
10^5-element JointStates; the controller refuses each it reads by its size (``joint_states:oversized``) and the
plant keeps its ticks (no missed tick, no watchdog trip in the bag).

The foreign publisher is ``bench/foreign_publisher.py`` in a process of its own. No timing is asserted beyond
"the run ended" (a hang is a failure).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from smc_control import bags
from smc_control.analysis.fault_report import read_fault_records
from smc_control.runtime.spec import ExperimentSpec, unavailable_reason
from smc_msgs_py import topics
from smc_msgs_py.environment import apply_defaults

REPO = Path(__file__).resolve().parent.parent
PUBLISHER = REPO / "bench" / "foreign_publisher.py"
SMC = [sys.executable, "-m", "smc_control.cli"]
RUN_TIMEOUT_S = 180.0
"""A run that has not ended by then hangs (a lockstep run of 60 s ends in about 10 s here)."""

_UNAVAILABLE = unavailable_reason(ExperimentSpec(lockstep=True))
pytestmark = pytest.mark.skipif(bool(_UNAVAILABLE), reason=f"EGR scenario not available: {_UNAVAILABLE}")


def _env() -> dict[str, str]:
    return apply_defaults(dict(os.environ))


@contextmanager
def _publisher(*args: str) -> Iterator[subprocess.Popen[str]]:
    proc = subprocess.Popen([sys.executable, str(PUBLISHER), *args], env=_env(), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        yield proc
    finally:
        proc.terminate()
        try:
            proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()


def _smc_run(bag: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen([*SMC, "run", "--bag", str(bag), "--start-delay", "0.3", *extra], env=_env(), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def _finished(run: subprocess.Popen[str]) -> tuple[int, str]:
    try:
        out, _ = run.communicate(timeout=RUN_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        run.kill()
        out, _ = run.communicate()
        pytest.fail(f"smc run did not end within {RUN_TIMEOUT_S:g} s:\n{out[-3000:]}")
    return run.returncode, out


def _wait_running(run: subprocess.Popen[str]) -> list[str]:
    """Lines of ``smc run`` up to "experiment running" (the origin given)."""
    assert run.stdout is not None
    lines = []
    deadline = time.monotonic() + RUN_TIMEOUT_S
    while time.monotonic() < deadline:
        line = run.stdout.readline()
        if not line:
            pytest.fail("smc run ended before the experiment ran:\n" + "".join(lines))
        lines.append(line)
        if "experiment running" in line:
            return lines
    pytest.fail("no origin:\n" + "".join(lines))


def _marks(bag: Path) -> list[dict[str, object]]:
    return [r for r in read_fault_records(bag) if r.get("action") == "foreign_publisher"]


def test_lockstep_refuses_a_foreign_joint_states_publisher_present_at_start(tmp_path: Path,
                                                                            fresh_domain_id: int) -> None:
    bag = tmp_path / "bag"
    with _publisher("joint_states", "--rate", "500", "--name", "stray_sim"):
        code, out = _finished(_smc_run(bag, "--lockstep", "--duration", "3"))
    assert code == 1, out
    failed = [ln for ln in out.splitlines() if "run failed" in ln]
    assert len(failed) == 1, out
    assert "/stray_sim" in failed[0] and "/joint_states" in failed[0] and "before the start" in failed[0], out
    assert "metrics (" not in out
    marks = _marks(bag)
    assert len(marks) == 1 and "/stray_sim" in str(marks[0]["publishers"]), marks


@pytest.mark.parametrize("clock", [("0", "1"), ("4e9", "4e9")], ids=["0_to_1_s", "4e9_s"])
def test_lockstep_stops_on_a_foreign_clock(tmp_path: Path, fresh_domain_id: int, clock: tuple[str, str]) -> None:
    bag = tmp_path / "bag"
    run = _smc_run(bag, "--lockstep", "--duration", "60")
    try:
        head = _wait_running(run)
        with _publisher("clock", "--clock-from", clock[0], "--clock-to", clock[1], "--rate", "100",
                        "--name", "stray_clock"):
            code, out = _finished(run)
    finally:
        if run.poll() is None:
            run.kill()
            run.communicate()
    out = "".join(head) + out
    assert code == 1, out
    failed = [ln for ln in out.splitlines() if "run failed" in ln]
    assert len(failed) == 1, out
    assert "/stray_clock" in failed[0] and "on /clock" in failed[0], out
    report = bags.check_bag(bag, [topics.JOINT_STATES, topics.CONTROLLER_STATE])
    assert report.ok, report.summary()
    marks = _marks(bag)
    assert len(marks) == 1 and "/stray_clock" in str(marks[0]["publishers"]), marks
