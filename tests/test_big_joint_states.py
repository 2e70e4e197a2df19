"""A composed bench beside a flood of huge JointStates: the controller refuses them and the loop keeps its rate.

A foreign process publishes 10^5-element ``sensor_msgs/JointState`` (3.6 MB each) on ``/joint_states`` at 2 kHz
(``bench/foreign_publisher.py``) while every loop node runs in one process on one executor
(``Experiment(composed=True)``, under SCHED_FIFO as ``smc run`` starts it). The controller's reader is raw
and refuses each by its byte length (``joint_states:oversized``), but taking one still copies it twice holding
the GIL: with glibc's default ``malloc`` each copy faulted in fresh pages (7 to 20 ms a take), and the plant
beside it missed ticks and its watchdog tripped (docs/safety.md, the controller).

The composed process here holds plant, reference and controller (``record=False``); a recorder of its own process
records the plant's diagnostics and both input-fault topics only, so what is measured is the loop's process and
not the recorder's handling of 3.6 MB messages. What must hold, read from that bag: no watchdog trip, the
controller counted oversized refusals, and (when the machine kept real time) the plant's rate over the flood
within 3 % of its nominal 1 kHz.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import skip_unless_real_time

from smc_control import bags
from smc_control.commands.run import DEFAULT_RT_PRIORITY
from smc_control.runtime.experiment import Experiment
from smc_control.runtime.spec import ExperimentSpec, unavailable_reason
from smc_msgs_py.layouts import DIAGNOSTIC_EVENTS
from smc_msgs_py.realtime import RT_PRIORITY_ENV

_UNAVAILABLE = unavailable_reason()
pytestmark = pytest.mark.skipif(bool(_UNAVAILABLE), reason=f"EGR scenario not available: {_UNAVAILABLE}")

REPO = Path(__file__).resolve().parent.parent
FLOOD = [sys.executable, str(REPO / "bench" / "foreign_publisher.py"), "joint_states", "--elements", "100000",
         "--rate", "2000", "--name", "big_js"]
RECORDED = ["/plant/diagnostics", "/plant/input_faults", "/controller/input_faults"]


def _columns(bag: Path, topic: str) -> dict[str, np.ndarray]:
    series = bags.read_float_arrays(bag, topic)
    out, offset = {}, 0
    for label, size in zip(series.labels, series.sizes, strict=True):
        out[label] = series.data[:, offset:offset + size]
        offset += size
    return out


def test_a_flood_of_huge_joint_states_is_refused_and_the_composed_loop_keeps_its_rate(
        tmp_path: Path, fresh_domain_id: int, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(RT_PRIORITY_ENV, str(DEFAULT_RT_PRIORITY))   # the nodes as smc run starts them
    env = dict(os.environ, ROS_DOMAIN_ID=str(fresh_domain_id))
    env.pop(RT_PRIORITY_ENV)   # the foreign publisher as a user's tool: no real-time priority
    bag = tmp_path / "bag"
    flood = subprocess.Popen(FLOOD, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    recorder = subprocess.Popen([sys.executable, "-m", "smc_control.nodes.recorder_node", "--ros-args",
                                 "-r", "__node:=flood_recorder", "-p", f"bag_path:={bag}",
                                 "-p", f"topics:=[{', '.join(RECORDED)}]"],
                                env=dict(env, **{RT_PRIORITY_ENV: str(DEFAULT_RT_PRIORITY)}),
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    duration = 10.0
    try:
        time.sleep(1.0)
        spec = ExperimentSpec(duration_s=duration, bag=tmp_path / "unused", run_dir=tmp_path / "run",
                              domain_id=fresh_domain_id, start_delay_s=0.5, record=False, composed=True)
        with Experiment(spec) as exp:
            exp.wait_for_origin()
            exp.wait_until(duration)
        assert flood.poll() is None, "the foreign publisher ended during the run"
    finally:
        flood.send_signal(signal.SIGINT)
        sent = (flood.communicate(timeout=30)[0] or "").strip()
        recorder.send_signal(signal.SIGINT)
        recorder.wait(timeout=30)
    load_after = os.getloadavg()[0]

    diag = _columns(bag, "/plant/diagnostics")
    event, stamp = diag["event"][:, 0], diag["stamp_s"][:, 0]
    periodic = np.nonzero(event == DIAGNOSTIC_EVENTS["periodic"])[0]
    trips = int(np.sum(event == DIAGNOSTIC_EVENTS["watchdog_tripped"]))
    first, last = periodic[1], periodic[-1]   # the loop runs from the first command on
    steps = diag["steps"][last, 0] - diag["steps"][first, 0]
    rate_hz = steps / (stamp[last] - stamp[first])
    missed = int(diag["ticks_missed"][last, 0] - diag["ticks_missed"][first, 0])
    faults = _columns(bag, "/controller/input_faults")
    oversized = int(faults["joint_states:oversized"][-1, 0])
    what = (f"plant {rate_hz:.0f} Hz over {stamp[last] - stamp[first]:.1f} s, {missed} ticks missed, {trips} watchdog "
            f"trip(s); controller refused {oversized} oversized; publisher {sent}; load {load_after:.1f}")
    assert oversized > 0, what
    assert trips == 0, what
    skip_unless_real_time(bag, load_after, what)
    assert rate_hz >= 970.0, what
