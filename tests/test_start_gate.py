"""``smc run``'s start gate (issue 13): the node processes start while the monitor watches the graph, import
everything, and join the graph only when the watch is over (:func:`smc_msgs_py.supervision.wait_for_go`).

What must hold: a gated process is on no graph until it is released; released, it comes up as any node; a stop
signal or a closed gate ends it with exit code 0 and nothing in its log; a node started as ``ros2 run`` starts it
(no gate variable) waits for nothing; and when the watch finds another experiment's nodes, the run is refused
naming only those (its own processes never showed) and leaves no process behind.
"""

from __future__ import annotations

import io
import os
import signal
import time
from pathlib import Path
from typing import Any

import pytest

from smc_control.runtime.processes import NodeProcess, child_pids, is_running, start_node, stop_processes
from smc_msgs_py import topics
from smc_msgs_py.supervision import START_GATE_ENV, wait_for_go

PLANT_MODULE = "smc_plant_sim.nodes.plant_node"


class _NoStdin:
    def readline(self) -> str:
        raise AssertionError("read stdin without the gate variable")


def test_without_the_gate_variable_nothing_is_waited_for(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("sys.stdin", _NoStdin())
    assert wait_for_go({}) is True
    assert wait_for_go({START_GATE_ENV: ""}) is True


@pytest.mark.parametrize(("given", "goes"), [("go\n", True), ("", False), ("stop\n", False)])
def test_the_gate_goes_on_go_only(given: str, goes: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("sys.stdin", io.StringIO(given))
    assert wait_for_go({START_GATE_ENV: "1"}) is goes


def _at_gate(proc: NodeProcess, timeout_s: float = 120.0) -> None:
    """Wait until the process sleeps reading its stdin pipe: imports done, waiting at its gate (Linux wchan)."""
    deadline = time.monotonic() + timeout_s
    while "pipe_read" not in Path(f"/proc/{proc.pid}/wchan").read_text():
        assert proc.alive(), proc.log_tail()
        assert proc.log_path.read_text() == "", f"{proc.name} went past its gate: {proc.log_tail()}"
        assert time.monotonic() < deadline, f"{proc.name} never reached its gate: {proc.log_tail()}"
        time.sleep(0.05)


def _nodes(mon: Any) -> list[str]:
    return [topics.node_fqn(n, ns) for n, ns in mon.node.get_node_names_and_namespaces()
            if not n.startswith("smc_run_monitor_")]


def test_a_gated_node_joins_the_graph_only_when_released(tmp_path: Path, fresh_domain_id: int) -> None:
    from smc_control.runtime.monitor import _Monitor

    mon = _Monitor(fresh_domain_id)
    gated = start_node("plant", PLANT_MODULE, run_dir=tmp_path / "gated", domain_id=fresh_domain_id, gated=True)
    try:
        _at_gate(gated)
        mon.spin(2.0)  # a plant that had joined the graph would show well within this (its participant is local)
        assert _nodes(mon) == [], _nodes(mon)
        assert gated.log_path.read_text() == ""
        gated.release()
        deadline = time.monotonic() + 60.0
        while "/plant" not in _nodes(mon):
            assert gated.alive(), gated.log_tail()
            assert time.monotonic() < deadline, "the released plant never showed in the graph"
            mon.spin(0.1)
    finally:
        codes = stop_processes([gated])
        mon.close()
    assert codes == {"plant": 0}, (codes, gated.log_tail())
    assert "plant egr at" in gated.log_path.read_text()


@pytest.mark.parametrize("how", ["SIGINT", "SIGTERM", "closed gate"])
def test_a_process_stopped_at_its_gate_exits_0_quietly(how: str, tmp_path: Path, fresh_domain_id: int) -> None:
    proc = start_node("plant", PLANT_MODULE, run_dir=tmp_path, domain_id=fresh_domain_id, gated=True)
    try:
        _at_gate(proc)
        if how == "closed gate":
            proc.cancel()
        else:
            proc.send(signal.Signals[how])
        assert proc.wait(30.0), "the process did not end"
    finally:
        stop_processes([proc])
    assert proc.returncode == 0
    assert proc.log_path.read_text() == ""  # no traceback, no node line: rclpy never started


def test_the_watch_refuses_a_namespace_a_hand_started_node_is_in(tmp_path: Path, fresh_domain_id: int) -> None:
    """A plant started as ``ros2 run`` starts it (no gate: it shows in the graph by itself) occupies /occ: an
    experiment into /occ is refused naming that plant only (the experiment's own gated processes never joined the
    graph, or the watch would name /occ/controller, /occ/reference, /occ/recorder too), before any bag is made,
    and the gated processes are gone with empty logs."""
    from smc_control.runtime.errors import OccupiedError
    from smc_control.runtime.experiment import Experiment
    from smc_control.runtime.monitor import _Monitor
    from smc_control.runtime.spec import ExperimentSpec

    hand = start_node("plant", PLANT_MODULE, run_dir=tmp_path / "by_hand", domain_id=fresh_domain_id,
                      extra_args=["-r", "__ns:=/occ"])
    mon = _Monitor(fresh_domain_id)
    try:
        deadline = time.monotonic() + 60.0
        while "/occ/plant" not in _nodes(mon):
            assert hand.alive(), hand.log_tail()
            assert time.monotonic() < deadline, "the hand-started plant never showed in the graph"
            mon.spin(0.1)
        mon.close()
        mon = None
        before = set(child_pids(os.getpid()))
        spec = ExperimentSpec(bag=tmp_path / "bag", duration_s=1.0, domain_id=fresh_domain_id, namespace="/occ",
                              composed=False)
        exp = Experiment(spec)
        with pytest.raises(OccupiedError) as refused:
            exp.start()
        text = str(refused.value)
        assert "/occ/plant" in text and "another experiment is running in namespace /occ" in text, text
        assert not any(f"/occ/{n}" in text for n in ("controller", "reference", "recorder")), text
        assert not (tmp_path / "bag").exists() and exp.procs == {} and exp.exit_codes == {}
        left = [p for p in set(child_pids(os.getpid())) - before if is_running(p)]
        assert left == [], left
        logs = sorted((spec.resolved_run_dir() / "logs").glob("*.log"))
        assert [p.stem for p in logs] == sorted(n for n in ("plant", "controller", "reference", "recorder"))
        assert all(p.read_text() == "" for p in logs), [(p.name, p.read_text()[:300]) for p in logs]
        assert hand.alive()  # the running node was left alone
    finally:
        if mon is not None:
            mon.close()
        stop_processes([hand])


def test_a_stop_signal_during_the_watch_ends_the_waiting_nodes_quietly(tmp_path: Path, fresh_domain_id: int) -> None:
    """``smc run --separate`` stopped (SIGINT to it alone, as ``kill -INT``) while its nodes wait at their gates:
    exit 130, no bag, every node process gone, having exited 0 with an empty log (never on the graph). The watch
    is made 120 s long here (a signal is to come during it, whatever the load: four imports on two cores can take
    longer than the 3 s watch)."""
    import subprocess
    import sys

    bag = tmp_path / "bag"
    longer_watch = ("import dataclasses, sys\n"
                    "from smc_control.commands import run as run_cmd\n"
                    "run = run_cmd.run_experiment\n"
                    "run_cmd.run_experiment = lambda spec, **kw: run(dataclasses.replace(spec, discovery_wait_s=120.0),"
                    " **kw)\n"
                    "sys.exit(run_cmd.main(sys.argv[1:]))\n")
    run = subprocess.Popen([sys.executable, "-c", longer_watch, "--separate", "--duration", "2",
                            "--bag", str(bag), "--domain-id", str(fresh_domain_id)],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 120.0
        waiting: list[int] = []
        while len(waiting) < 4:  # recorder, plant, controller, reference at their gates
            assert run.poll() is None and time.monotonic() < deadline, run.communicate(timeout=30)[0]
            waiting = [p for p in child_pids(run.pid) if "pipe_read" in _wchan(p)]
            time.sleep(0.02)
        run.send_signal(signal.SIGINT)
        out, _ = run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            run.kill()
            run.communicate()
    assert run.returncode == 130, out
    assert "Traceback" not in out and not bag.exists(), out
    assert not [p for p in waiting if is_running(p)]
    logs = sorted((tmp_path / "bag_run" / "logs").glob("*.log"))
    assert len(logs) == 4 and all(p.read_text() == "" for p in logs), [(p.name, p.read_text()[:300]) for p in logs]


def _wchan(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/wchan").read_text()
    except OSError:
        return ""
