"""The recorder's CPU at 4 k msgs/s: a real recorder process and tests/test_recorder.py's publisher (4 topics at
1 kHz) for N s; prints the recorder's CPU seconds per second of publishing and what it recorded.

    ROS_DOMAIN_ID=N python bench/recorder_cpu.py [SECONDS]
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path[:0] = [str(Path(__file__).parent), str(Path(__file__).parent.parent / "tests")]
from proc_stats import cpu_seconds  # noqa: E402
from test_recorder import PUBLISHER, TOPICS  # noqa: E402

from smc_control.bags import list_topics  # noqa: E402


def main() -> int:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 10.0
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        rec = subprocess.Popen([sys.executable, "-m", "smc_control.nodes.recorder_node", "--ros-args",
                                "-p", f"bag_path:={bag}", "-p", "discovery_period_s:=0.1"],
                               env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        script = Path(tmp) / "pub.py"
        script.write_text(PUBLISHER)
        args = [sys.executable, str(script), str(seconds), json.dumps(TOPICS), json.dumps(list(TOPICS))]
        pub = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, text=True)
        while not bag.exists():
            time.sleep(0.05)
        time.sleep(2.0)  # start-up and the publisher's wait for the subscriptions
        c0, t0 = cpu_seconds(rec.pid), time.monotonic()
        time.sleep(max(seconds - 1.0, 0.5))
        c1, t1 = cpu_seconds(rec.pid), time.monotonic()
        out, _ = pub.communicate(timeout=seconds + 60)
        rec.send_signal(signal.SIGINT)
        rec.wait(timeout=30)
        sent = json.loads(out.strip().splitlines()[-1])
        got = {t: s.count for t, s in list_topics(bag).items() if t in TOPICS}
    print(f"recorder CPU {100.0 * (c1 - c0) / (t1 - t0):.1f} % of a core over {t1 - t0:.1f} s; sent {sent}; "
          f"recorded {got}; all kept: {got == sent}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
