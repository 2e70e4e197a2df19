"""Lockstep mode (``smc run --lockstep``): determinism, agreement with the offline simulator and with real time.

Three short experiments over real DDS (localhost, a domain of this module's own): two lockstep runs of the same
scenario, one with a process per node and one composed (every node in one process, ``smc run --composed``), and
one real-time run, composed (its steps get a fresh command far more often than with a process per node on this
2-core machine: 3 % without one against 23 %, docs/timing.md). No timing is asserted: lockstep results must not
depend on timing at all, and the real-time run is compared on a tracking metric with a documented tolerance.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from conftest import skip_unless_real_time

from smc_control import bags, simulator
from smc_control.runtime import results
from smc_control.runtime.experiment import Experiment
from smc_control.runtime.spec import LOCKSTEP_START_NS, ExperimentSpec, unavailable_reason
from smc_msgs_py import topics

DURATION_S = 1.2
LOCKSTEP_TOPICS = (topics.JOINT_STATES, topics.CONTROLLER_COMMANDS, topics.CONTROLLER_STATE, topics.REFERENCE,
                   topics.PLANT_DIAGNOSTICS)
RMS_REL_TOL = 0.10
"""Real time vs lockstep: relative tolerance on the RMS tracking error over 0..DURATION_S (the hold and the first
step of the EGR benchmark; docs/timing.md)."""
RMS_ABS_TOL_RAD = 2.0e-3


_UNAVAILABLE = unavailable_reason(ExperimentSpec(lockstep=True))
pytestmark = pytest.mark.skipif(bool(_UNAVAILABLE), reason=f"EGR scenario not available: {_UNAVAILABLE}")


@dataclass
class Runs:
    lock_a: Path
    lock_b: Path
    realtime: Path
    origin_a: int
    load_after_realtime: float
    """The 1-minute load average just after the real-time run."""


def _run(bag: Path, lockstep: bool, start_delay_s: float, composed: bool) -> int:
    spec = ExperimentSpec(duration_s=DURATION_S, bag=bag, lockstep=lockstep, start_delay_s=start_delay_s,
                          composed=composed)
    with Experiment(spec) as exp:
        origin = exp.wait_for_origin()
        exp.wait_until(DURATION_S + 0.05)
        exp.finish()
    return origin


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory, module_domain_id: int) -> Iterator[Runs]:
    tmp = tmp_path_factory.mktemp("lockstep")
    origin_a = _run(tmp / "lock_a", True, 0.0, composed=False)
    _run(tmp / "lock_b", True, 0.0, composed=True)
    _run(tmp / "realtime", False, 0.0, composed=True)
    yield Runs(tmp / "lock_a", tmp / "lock_b", tmp / "realtime", origin_a, os.getloadavg()[0])


def _counts(bag: Path) -> dict[str, int]:
    return {t: s.count for t, s in bags.list_topics(bag).items() if t in LOCKSTEP_TOPICS}


def test_lockstep_runs_are_identical(runs: Runs) -> None:
    """Separate processes or one composed process: the same bag, message for message."""
    counts_a, counts_b = _counts(runs.lock_a), _counts(runs.lock_b)
    assert set(counts_a) == set(LOCKSTEP_TOPICS)
    assert counts_a == counts_b
    js_a = bags.read_topic(runs.lock_a, topics.JOINT_STATES)
    js_b = bags.read_topic(runs.lock_b, topics.JOINT_STATES)
    assert isinstance(js_a, bags.JointStateSeries) and isinstance(js_b, bags.JointStateSeries)
    np.testing.assert_array_equal(js_a.t_stamp_ns, js_b.t_stamp_ns)
    np.testing.assert_array_equal(js_a.position, js_b.position)
    np.testing.assert_array_equal(js_a.velocity, js_b.velocity)
    for topic in (topics.CONTROLLER_COMMANDS, topics.CONTROLLER_STATE, topics.REFERENCE):
        a, b = bags.read_topic(runs.lock_a, topic), bags.read_topic(runs.lock_b, topic)
        assert isinstance(a, bags.FloatArraySeries) and isinstance(b, bags.FloatArraySeries)
        np.testing.assert_array_equal(a.data, b.data, err_msg=topic)


def test_lockstep_time_base(runs: Runs) -> None:
    """Sim time: the first sample at LOCKSTEP_START_NS, exactly one period apart, every sample answered once."""
    js = bags.read_topic(runs.lock_a, topics.JOINT_STATES)
    assert isinstance(js, bags.JointStateSeries)
    assert js.t_stamp_ns[0] == LOCKSTEP_START_NS
    assert set(np.diff(js.t_stamp_ns).tolist()) == {1_000_000}
    state = results.read_state(runs.lock_a)
    stamps = np.round(state["stamp_s"].ravel() * 1e9).astype(np.int64)
    np.testing.assert_array_equal(stamps, js.t_stamp_ns[: len(stamps)])
    assert len(js) - len(stamps) in (0, 1)  # the plant may hold on a last sample whose answer came after the end
    assert runs.origin_a == LOCKSTEP_START_NS  # start delay 0: origin = first sample


def test_lockstep_equals_offline_simulator(runs: Runs) -> None:
    """Same core, same sampling, origin at the first sample: the node loop IS the offline loop, sample by sample."""
    state = results.read_state(runs.lock_a)
    t = state["t_s"].ravel()
    assert t[0] == 0.0
    sim = simulator.run(simulator.Scenario(plant="egr", law="super_twisting", trajectory="egr_benchmark",
                                           duration_s=float(t[-1]), config={"surface": "s2"}))
    n = len(t)
    assert len(sim.t_s) == n
    np.testing.assert_allclose(t, sim.t_s, rtol=0.0, atol=1e-12)
    assert np.max(np.abs(state["position_rad"].ravel() - sim.position[:, 0])) < 1e-9
    assert np.max(np.abs(state["command"].ravel() - sim.command[:, 0])) < 1e-9
    assert np.max(np.abs(state["reference_rad"].ravel() - sim.reference[:, 0])) < 1e-12


def _rms_error(bag: Path) -> float:
    state = results.read_state(bag)
    t = state["t_s"].ravel()
    keep = (t >= 0.0) & (t <= DURATION_S)
    err = state["reference_rad"].ravel()[keep] - state["position_rad"].ravel()[keep]
    return float(np.sqrt(np.mean(err**2)))


def test_lockstep_and_realtime_agree(runs: Runs) -> None:
    """The real-time loop adds transport delay and jitter; on the RMS tracking error it stays within
    RMS_REL_TOL (+ RMS_ABS_TOL_RAD) of the lockstep run (docs/timing.md gives the measured spread)."""
    lock, real = _rms_error(runs.lock_a), _rms_error(runs.realtime)
    assert lock > 0.0
    skip_unless_real_time(runs.realtime, runs.load_after_realtime, f"RMS {real:.4f} against {lock:.4f} rad")
    assert abs(real - lock) <= RMS_REL_TOL * lock + RMS_ABS_TOL_RAD, (real, lock)
