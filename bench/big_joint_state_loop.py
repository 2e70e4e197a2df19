"""The loop's process beside a flood of 10^5-element JointStates, the recorder in a process of its own.

    .venv/bin/python bench/big_joint_state_loop.py [--domain-id N] [--out DIR] [--seconds S]

A benchmark, not a test (tests/test_big_joint_states.py asserts the same run): a foreign publisher
(``bench/foreign_publisher.py``, 3.6 MB each, 2 kHz) beside ``Experiment(composed=True, record=False)`` under
SCHED_FIFO as ``smc run`` starts it; a recorder process records ``/plant/diagnostics`` and both input-fault topics.
Prints one markdown row ``| case | what happened | figure |`` as ``bench/fault_cases_lockstep.py`` does;
``case_big_joint_state_loop(domain, out)`` returns it.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
FLOOD = [sys.executable, str(REPO / "bench" / "foreign_publisher.py"), "joint_states", "--elements", "100000",
         "--rate", "2000", "--name", "big_js"]
RECORDED = ["/plant/diagnostics", "/plant/input_faults", "/controller/input_faults"]
Row = tuple[str, str, str]


def _columns(bag: Path, topic: str) -> dict[str, np.ndarray]:
    from smc_control import bags

    series = bags.read_float_arrays(bag, topic)
    out, offset = {}, 0
    for label, size in zip(series.labels, series.sizes, strict=True):
        out[label] = series.data[:, offset:offset + size]
        offset += size
    return out


def case_big_joint_state_loop(domain: int, out: Path, seconds: float = 10.0) -> list[Row]:
    from smc_control.commands.run import DEFAULT_RT_PRIORITY
    from smc_control.runtime.experiment import Experiment
    from smc_control.runtime.spec import ExperimentSpec
    from smc_msgs_py.environment import apply_defaults
    from smc_msgs_py.layouts import DIAGNOSTIC_EVENTS
    from smc_msgs_py.realtime import RT_PRIORITY_ENV

    out.mkdir(parents=True, exist_ok=True)
    bag = out / "bag"
    env = dict(apply_defaults(dict(os.environ)))
    env["ROS_DOMAIN_ID"] = str(domain)
    env.pop(RT_PRIORITY_ENV, None)   # the foreign publisher as a user's tool: no real-time priority
    flood = subprocess.Popen(FLOOD, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    rt = os.environ.get(RT_PRIORITY_ENV) or str(DEFAULT_RT_PRIORITY)
    recorder = subprocess.Popen([sys.executable, "-m", "smc_control.nodes.recorder_node", "--ros-args",
                                 "-r", "__node:=flood_recorder", "-p", f"bag_path:={bag}",
                                 "-p", f"topics:=[{', '.join(RECORDED)}]"],
                                env=dict(env, **{RT_PRIORITY_ENV: rt}), stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
    saved = os.environ.get(RT_PRIORITY_ENV)
    os.environ[RT_PRIORITY_ENV] = rt   # the nodes as smc run starts them
    try:
        time.sleep(1.0)
        spec = ExperimentSpec(duration_s=seconds, bag=out / "unused", run_dir=out / "run", domain_id=domain,
                              start_delay_s=0.5, record=False, composed=True)
        with Experiment(spec) as exp:
            exp.wait_for_origin()
            exp.wait_until(seconds)
    finally:
        if saved is None:
            os.environ.pop(RT_PRIORITY_ENV, None)
        else:
            os.environ[RT_PRIORITY_ENV] = saved
        flood.send_signal(signal.SIGINT)
        sent = (flood.communicate(timeout=30)[0] or "").strip()
        recorder.send_signal(signal.SIGINT)
        recorder.wait(timeout=30)
    diag = _columns(bag, "/plant/diagnostics")
    event, stamp = diag["event"][:, 0], diag["stamp_s"][:, 0]
    periodic = np.nonzero(event == DIAGNOSTIC_EVENTS["periodic"])[0]
    first, last = periodic[1], periodic[-1]   # the loop runs from the first command on
    span = stamp[last] - stamp[first]
    rate = (diag["steps"][last, 0] - diag["steps"][first, 0]) / span
    missed = int(diag["ticks_missed"][last, 0] - diag["ticks_missed"][first, 0])
    trips = int(np.sum(event == DIAGNOSTIC_EVENTS["watchdog_tripped"]))
    longest = float(np.nanmax(diag["window_max_period_s"][periodic[1:], 0])) * 1e3
    refused = int(_columns(bag, "/controller/input_faults")["joint_states:oversized"][-1, 0])
    return [("big_joint_state_loop (10^5 elements, 2 kHz, composed loop, recorder apart)",
             f"controller refused {refused} unread (joint_states:oversized)",
             f"plant {rate:.0f} Hz over {span:.1f} s, ticks missed {missed}, watchdog trips {trips}, longest period "
             f"{longest:.1f} ms; publisher {sent}")]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "") or 171))
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--seconds", type=float, default=10.0)
    args = p.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="big_joint_state_loop_"))
    print(f"load before: {Path('/proc/loadavg').read_text().strip()}")
    rows = case_big_joint_state_loop(args.domain_id, out, args.seconds)
    print("| case | what happened | figure |")
    print("|---|---|---|")
    for row in rows:
        print("| " + " | ".join(c.replace("|", "\\|") for c in row) + " |")
    print(f"load after: {Path('/proc/loadavg').read_text().strip()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
