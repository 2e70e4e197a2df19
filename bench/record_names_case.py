"""A fault case for the records by name: a foreign publisher of anonymous arrays on ``/controller/state``.

    .venv/bin/python bench/record_names_case.py [--domain-id N] [--out DIR]

For the fault table (``bench/fault_cases.py``: ``("record_names_case", "case_foreign_record")``): a default
``smc run`` of 4 s beside a publisher of ``std_msgs/Float64MultiArray`` without a layout at 100 Hz on the
controller's record topic. The recorder writes the records as ``smc_msgs/msg/ControllerState`` and refuses what
is not a record (counted, ``record_malformed`` on ``/recorder/faults``); ``smc analyze`` reads the bag. The figures:
the record topic's type in the bag and its count against the controller's, the refusals counted, the analysis'
exit code. A benchmark, not a test: it asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FOREIGN = """
import time, rclpy
from std_msgs.msg import Float64MultiArray
rclpy.init()
node = rclpy.create_node("foreign_state")
pub = node.create_publisher(Float64MultiArray, "/controller/state", 10)
msg = Float64MultiArray(data=[1.0, 2.0, 3.0])
t_end = time.monotonic() + float(__import__("sys").argv[1])
while time.monotonic() < t_end:
    pub.publish(msg)
    time.sleep(0.01)
"""


def case_foreign_record(domain: int, out: Path) -> list[tuple[str, str, str]]:
    from smc_control import bags

    out.mkdir(parents=True, exist_ok=True)
    bag = out / "bag"
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_LOG_DIR=str(out / "log"))
    foreign = subprocess.Popen([sys.executable, "-c", FOREIGN, "40"], env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.0)
        run = subprocess.run([sys.executable, "-m", "smc_control.cli", "run", "--duration", "4", "--bag", str(bag),
                              "--start-delay", "0.3", "--domain-id", str(domain)], env=env, capture_output=True,
                             text=True, timeout=240, check=False)
    finally:
        foreign.terminate()
        foreign.wait(30)
    topics = bags.list_topics(bag) if bag.exists() else {}
    state = topics.get("/controller/state")
    commands = topics.get("/controller/commands")
    refused = [r for r in bags.read_recorder_faults(bag) if r.get("fault") == "record_malformed"] if topics else []
    analyzed = subprocess.run([sys.executable, "-m", "smc_control.cli", "analyze", str(bag), "--json"], env=env,
                              capture_output=True, text=True, timeout=240, check=False)
    what = "smc run 4 s beside a 100 Hz publisher of anonymous Float64MultiArray on /controller/state"
    figure = (f"run exit {run.returncode}; /controller/state in the bag: "
              f"{state.msgtype if state else 'missing'}, {state.count if state else 0} records "
              f"({commands.count if commands else 0} commands); refused "
              f"{sum(int(r['refused']) for r in refused)} ({refused[0]['first'] if refused else '-'}); "
              f"smc analyze exit {analyzed.returncode}")
    return [("record", what, figure)]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "141")))
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args()
    print(f"loadavg {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        for row in case_foreign_record(args.domain_id, args.out or Path(tmp)):
            print("| " + " | ".join(row) + " |")
    print(f"loadavg {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
