"""``smc run`` as a supervisor, with real processes: stop signals, its own death, and output paths.

* SIGTERM or SIGHUP to ``smc run`` (a CI timeout, a closed terminal): the nodes are stopped in order, the bag is
  closed (metadata written, it reads back), and ``smc run`` exits 128 + N; no node is left.
* SIGKILL of ``smc run``: the nodes die with it (PR_SET_PDEATHSIG) within :data:`ORPHAN_BOUND_S`, and the
  recorder (sent SIGTERM) still closes the bag.
* An existing or unwritable ``--bag`` exits 2, one line, before any node starts.
* A full disk (a 2 MB tmpfs: this machine lets root mount one) stops the recording with one line that names
  ``smc bag repair``, and the repair gives back a bag that reads.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from conftest import smc_in_process

from smc_control import bags
from smc_control.commands.bag import repair_bag
from smc_control.runtime.processes import child_pids, clean_dead_dds_segments, is_running
from smc_control.runtime.spec import unavailable_reason
from smc_msgs_py import topics

_UNAVAILABLE = unavailable_reason()
pytestmark = pytest.mark.skipif(bool(_UNAVAILABLE), reason=f"EGR scenario not available: {_UNAVAILABLE}")

ORPHAN_BOUND_S = 5.0
"""The nodes of a SIGKILLed ``smc run`` must be gone within this (the kernel signals them at once; 5 s leaves room
for a loaded machine)."""


def smc_run_args(bag: Path, domain: int, *extra: str, duration: float = 30.0) -> list[str]:
    return ["run", "--duration", f"{duration:g}", "--bag", str(bag), "--start-delay", "0.3", "--domain-id",
            str(domain), *extra]


def smc_run_cmd(bag: Path, domain: int, *extra: str, duration: float = 30.0) -> list[str]:
    return [sys.executable, "-m", "smc_control.cli", *smc_run_args(bag, domain, *extra, duration=duration)]




@contextmanager
def started_run(cmd: list[str], log: Path, wait_for: str = "experiment running",
                timeout_s: float = 90.0) -> Iterator[subprocess.Popen[bytes]]:
    """``smc run`` started with its output in ``log``; yields once ``wait_for`` is printed. Kills what is left."""
    with log.open("wb") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
    nodes: list[int] = []
    try:
        deadline = time.monotonic() + timeout_s
        while wait_for not in log.read_text(errors="replace"):
            assert proc.poll() is None, log.read_text()
            assert time.monotonic() < deadline, f"no {wait_for!r} within {timeout_s:g} s: {log.read_text()}"
            time.sleep(0.05)
        nodes = child_pids(proc.pid)
        yield proc
    finally:
        for pid in [proc.pid, *nodes]:
            if is_running(pid):
                os.kill(pid, signal.SIGKILL)
        proc.wait(10)
        clean_dead_dds_segments()


FORMS = {"separate": (("--separate",), 4), "composed (the default)": ((), 1)}
"""``smc run``'s forms: the flags, and the node processes it starts."""


@pytest.mark.parametrize(("sig", "form"), [(signal.SIGTERM, "separate"), (signal.SIGHUP, "separate"),
                                           (signal.SIGTERM, "composed (the default)")])
def test_a_stop_signal_to_smc_run_stops_the_nodes_and_closes_the_bag(sig: signal.Signals, form: str, tmp_path: Path,
                                                                     fresh_domain_id: int) -> None:
    bag = tmp_path / "bag"
    flags, processes = FORMS[form]
    with started_run(smc_run_cmd(bag, fresh_domain_id, *flags), tmp_path / "out.txt") as proc:
        nodes = child_pids(proc.pid)
        assert len(nodes) == processes, nodes
        time.sleep(0.5)
        proc.send_signal(sig)
        code = proc.wait(60)
        out = (tmp_path / "out.txt").read_text()
        assert code == 128 + sig, out
        assert f"stopped by {sig.name}" in out and "Traceback" not in out
        assert [p for p in nodes if is_running(p)] == []
    assert (bag / "metadata.yaml").is_file()
    report = bags.check_bag(bag, [topics.JOINT_STATES, topics.CONTROLLER_STATE])
    assert report.ok, report.summary()
    assert report.topics[topics.JOINT_STATES].count > 300  # about 0.3 s of pre-roll + 0.5 s at 1 kHz


@pytest.mark.parametrize("form", list(FORMS))
def test_the_nodes_die_with_a_killed_smc_run(form: str, tmp_path: Path, fresh_domain_id: int) -> None:
    bag = tmp_path / "bag"
    flags, processes = FORMS[form]
    with started_run(smc_run_cmd(bag, fresh_domain_id, *flags), tmp_path / "out.txt") as proc:
        nodes = child_pids(proc.pid)
        assert len(nodes) == processes, nodes
        proc.send_signal(signal.SIGKILL)
        t0 = time.monotonic()
        while any(is_running(p) for p in nodes) and time.monotonic() - t0 < ORPHAN_BOUND_S:
            time.sleep(0.02)
        gone_s = time.monotonic() - t0
        left = [p for p in nodes if is_running(p)]
        assert left == [], f"nodes {left} survived smc run by {gone_s:.2f} s"
        print(f"the nodes of a SIGKILLed smc run were gone {gone_s * 1e3:.0f} ms after the kill")
    # the recorder got SIGTERM from the kernel and closed its bag
    deadline = time.monotonic() + 10.0
    while not (bag / "metadata.yaml").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert bags.check_bag(bag, [topics.JOINT_STATES]).ok


@contextmanager
def mounted_tmpfs(where: Path, options: str) -> Iterator[Path]:
    """A small tmpfs at ``where`` (root only; the test is skipped where mounting is not permitted)."""
    where.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)], capture_output=True,
                          text=True, check=False)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


def test_a_bag_path_that_exists_or_cannot_be_written_exits_2_before_any_node_starts(tmp_path: Path) -> None:
    existing = tmp_path / "old"
    existing.mkdir()
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    cases = [(existing, "exists already"), (blocker / "bag", f"{blocker} is a file, not a folder")]
    with mounted_tmpfs(tmp_path / "ro", "ro,size=1m") as read_only:
        cases.append((read_only / "bag", "Read-only file system"))
        _refused_before_start(cases)
    assert list(existing.iterdir()) == []  # nothing written into the old folder
    assert not (tmp_path / "old_run").exists()


def _refused_before_start(cases: list[tuple[Path, str]]) -> None:
    for bag, pattern in cases:
        done = smc_in_process(*smc_run_args(bag, 131, duration=1.0))
        assert done.returncode == 2, done.stdout + done.stderr
        assert pattern in done.stderr and "Traceback" not in done.stderr, done.stderr
        assert len(done.stderr.strip().splitlines()) == 1, done.stderr
        assert "experiment running" not in done.stdout


def test_a_full_disk_stops_recording_with_one_line_and_a_bag_repair_restores(tmp_path: Path,
                                                                              fresh_domain_id: int) -> None:
    with mounted_tmpfs(tmp_path / "small", "size=2m") as small:
        bag = small / "bag"
        cmd = smc_run_cmd(bag, fresh_domain_id, "--run-dir", str(tmp_path / "run"), "--param",
                          "recorder.chunk_compression=none", duration=20.0)  # compressed, 2 MB take 50 s
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
        out = done.stdout + done.stderr
        assert done.returncode == 1, out
        assert "Traceback" not in out, out
        lines = [line for line in out.splitlines() if "No space left on device" in line]
        assert len(lines) == 1, out
        assert f"smc bag repair {bag}" in lines[0] and "recording stopped" in lines[0], lines
        assert "experiment running" in out and "metrics" not in out
        # the user frees some room (the repair needs a few kB for metadata.yaml, and the size of the bag for a
        # rewritten copy; with less it cuts the file in place)
        subprocess.run(["mount", "-o", "remount,size=3m", str(small)], check=True)
        report = repair_bag(bag)
        print(report.summary().splitlines()[0])
        assert report.status == "repaired"
        check = bags.check_bag(bag, [topics.JOINT_STATES, topics.CONTROLLER_STATE])
        assert check.ok, check.summary()
        assert check.topics[topics.JOINT_STATES].count > 500


def test_ctrl_c_on_ros2_launch_stops_every_node_cleanly(tmp_path: Path, fresh_domain_id: int) -> None:
    """Stands for Ctrl-C on ``ros2 launch smc_control egr_benchmark.launch.py``: the terminal sends SIGINT to every
    process of its group and launch forwards one more SIGINT to each node, so each node gets two at once. Each
    stops cleanly (exit 0, no "terminate called"/"Fatal Python error": a second signal raised KeyboardInterrupt
    inside an executor callback and aborted plant and controller, exit -6), and the recorder closes its bag."""
    from smc_control.runtime.processes import start_node, stop_processes

    bag = tmp_path / "bag"
    modules = {"recorder": "smc_control.nodes.recorder_node", "plant": "smc_plant_sim.nodes.plant_node",
               "controller": "smc_control.nodes.controller_node", "reference": "smc_plant_sim.nodes.reference_node"}
    extra = {"recorder": ["-p", f"bag_path:={bag}"], "reference": ["-p", "wait_subscribers:=2"]}
    procs = {name: start_node(name, module, run_dir=tmp_path, domain_id=fresh_domain_id,
                              extra_args=["-r", "__ns:=/ctrlc", *extra.get(name, [])])
             for name, module in modules.items()}
    try:
        deadline = time.monotonic() + 120.0
        while "control starts" not in procs["plant"].log_path.read_text():  # the loop closed: callbacks at 1 kHz
            assert time.monotonic() < deadline and all(p.popen.poll() is None for p in procs.values()), \
                {n: p.log_path.read_text()[-2000:] for n, p in procs.items()}
            time.sleep(0.2)
        time.sleep(1.0)
        for p in procs.values():  # the terminal's SIGINT to the group
            os.kill(p.popen.pid, signal.SIGINT)
        time.sleep(0.03)  # launch's, a moment later (at once, the kernel would merge the two)
        for p in procs.values():
            os.kill(p.popen.pid, signal.SIGINT)
        codes = {n: p.popen.wait(30) for n, p in procs.items()}
    finally:
        stop_processes(list(procs.values()))
    logs = {n: p.log_path.read_text() for n, p in procs.items()}
    for name, code in codes.items():
        assert code == 0, (name, code, logs[name][-3000:])
        assert "terminate called" not in logs[name] and "Fatal Python error" not in logs[name], logs[name][-3000:]
    assert (bag / "metadata.yaml").is_file()
    counts = {t: info.count for t, info in bags.list_topics(bag).items()}
    # the loop was recorded up to the signals (1 s of it: about 1000 samples each on a quiet machine, 64 commands
    # were seen under a load of 7.7 on 2 cores)
    assert counts["/ctrlc/joint_states"] > 20 and counts["/ctrlc/controller/commands"] > 20, counts


def test_sigusr1_writes_a_nodes_stacks_to_its_log_and_the_node_runs_on(tmp_path: Path, fresh_domain_id: int) -> None:
    """What ``stop_processes`` sends a node that ignored SIGINT for 5 s, before its SIGTERM (a node stuck in a DDS
    call runs no Python handler; faulthandler's runs in C): every thread's stack goes to the node's log, and a
    node that is not stuck carries on and still stops cleanly on SIGINT."""
    from smc_control.runtime.processes import start_node, stop_processes
    from smc_msgs_py.supervision import STACK_DUMP_SIGNAL

    proc = start_node("reference", "smc_plant_sim.nodes.reference_node", run_dir=tmp_path, domain_id=fresh_domain_id)
    try:
        deadline = time.monotonic() + 60.0
        while "trajectory " not in proc.log_tail(50) and time.monotonic() < deadline and proc.alive():
            time.sleep(0.2)
        time.sleep(0.5)
        proc.send(STACK_DUMP_SIGNAL)
        time.sleep(1.0)
        log = proc.log_tail(400)
        assert proc.alive(), log
        assert "most recent call first" in log and "spin_nodes" in log, log
    finally:
        codes = stop_processes([proc])
    assert codes == {"reference": 0}, proc.log_tail(20)
