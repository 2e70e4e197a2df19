"""The composed bench (``smc run --composed``): every node in one process, the same graph and the same bag.

Real processes over real DDS (localhost, a domain of each test's own). What must hold: the graph shows the four
nodes with their usual names and topics although one process holds them; the loop closes and tracks as the
offline simulator does; a SIGTERM to the process closes the bag (metadata written, every topic readable).
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import skip_unless_real_time

from smc_control import bags, simulator
from smc_control.nodes.bench_node import COMPOSED_ORDER
from smc_control.runtime import results
from smc_control.runtime.experiment import COMPOSED_MODULE, COMPOSED_PROCESS, Experiment
from smc_control.runtime.processes import start_node, stop_processes, write_params_file
from smc_control.runtime.spec import ExperimentSpec, unavailable_reason
from smc_msgs_py import topics

_UNAVAILABLE = unavailable_reason()
pytestmark = pytest.mark.skipif(bool(_UNAVAILABLE), reason=f"EGR scenario not available: {_UNAVAILABLE}")

DURATION_S = 1.2
NODES = {topics.PLANT_NODE, topics.CONTROLLER_NODE, topics.REFERENCE_NODE, topics.RECORDER_NODE}


def _rms(t: np.ndarray, ref: np.ndarray, pos: np.ndarray) -> float:
    keep = (t >= 0.0) & (t <= DURATION_S)
    return float(np.sqrt(np.mean((ref[keep] - pos[keep]) ** 2)))


def test_composed_bench_shows_the_same_graph_and_tracks(tmp_path: Path, fresh_domain_id: int) -> None:
    """`ros2 node list` / `ros2 topic info` stand-in: the graph API of a separate rclpy node."""
    bag = tmp_path / "bag"
    with Experiment(ExperimentSpec(duration_s=DURATION_S, bag=bag, composed=True)) as exp:
        exp.wait_for_origin()
        assert list(exp.procs) == [COMPOSED_PROCESS]
        node = exp._mon().node
        names = {name for name, ns in node.get_node_names_and_namespaces() if ns == "/"}
        assert names >= NODES, names
        for topic, publisher in ((topics.JOINT_STATES, topics.PLANT_NODE),
                                 (topics.CONTROLLER_COMMANDS, topics.CONTROLLER_NODE),
                                 (topics.REFERENCE, topics.REFERENCE_NODE)):
            assert {i.node_name for i in node.get_publishers_info_by_topic(topic)} == {publisher}, topic
        exp.wait_until(DURATION_S + 0.05)
    load_after = os.getloadavg()[0]
    assert exp.exit_codes == {COMPOSED_PROCESS: 0}, exp.procs[COMPOSED_PROCESS].log_tail()
    counts = {t: s.count for t, s in bags.list_topics(bag).items()}
    assert all(counts.get(t, 0) > 0 for t in topics.EXPERIMENT_TOPICS), counts
    state = results.read_state(bag)
    real = _rms(state["t_s"].ravel(), state["reference_rad"].ravel(), state["position_rad"].ravel())
    sim = simulator.run(simulator.Scenario(plant="egr", law="super_twisting", trajectory="egr_benchmark",
                                           duration_s=DURATION_S, config={"surface": "s2"}))
    offline = _rms(sim.t_s, sim.reference[:, 0], sim.position[:, 0])
    skip_unless_real_time(bag, load_after, f"RMS {real:.4f} against {offline:.4f} rad offline")
    assert abs(real - offline) <= 0.10 * offline + 2.0e-3, (real, offline)


def test_sigterm_to_a_composed_bench_with_its_recorder_closes_the_bag(tmp_path: Path, fresh_domain_id: int) -> None:
    """Stands for ``ros2 run smc_control bench`` (every node) stopped by SIGTERM, as a closed terminal or a CI
    timeout stops it: the loop stops, the recorder drains and closes the bag, exit 0."""
    bag = tmp_path / "bag"
    params = write_params_file(tmp_path / "params.yaml", {topics.RECORDER_NODE: {"bag_path": str(bag)}})
    proc = start_node(COMPOSED_PROCESS, COMPOSED_MODULE, run_dir=tmp_path, params_file=params,
                      domain_id=fresh_domain_id, program_args=["--nodes", ",".join(COMPOSED_ORDER)])
    try:
        deadline = time.monotonic() + 60.0
        while "control starts" not in proc.log_path.read_text(errors="replace"):
            assert proc.alive() and time.monotonic() < deadline, proc.log_tail()
            time.sleep(0.1)
        time.sleep(1.0)
        proc.send(signal.SIGTERM)
        assert proc.wait(15.0), "the composed process ignored SIGTERM"
        assert proc.returncode == 0, proc.log_tail()
    finally:
        stop_processes([proc])
    report = bags.check_bag(bag, (topics.JOINT_STATES, topics.CONTROLLER_STATE))
    assert report.ok, report.summary()
    counts = {t: s.count for t, s in bags.list_topics(bag).items()}
    # the loop ran until the signal (1 s of it: about 1000 of each on a quiet machine, 107 in 0.5 s seen at a load
    # of 8 on 2 cores), and what was received before it is in the bag
    assert counts[topics.JOINT_STATES] > 50 and counts[topics.CONTROLLER_COMMANDS] > 50, counts
