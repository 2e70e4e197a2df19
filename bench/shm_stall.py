"""Does killing a reader stall its writer? Fast DDS shared memory against loopback UDP, in the same minutes.

Each arm is a writer process publishing a 3-element ``Float64MultiArray`` about every 0.5 ms (and answering
nothing), and a reader process that is started, heard from, and killed with SIGKILL, ``--kills`` times. The
writer times every ``publish()`` call; a call that takes ``--stall-s`` or more is a stall. The two arms run at
once on two domains, so they share the machine's load: ``shm`` (``SMC_DDS_TRANSPORT=shm``: Fast DDS's
shared memory, what ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` gives) and ``udp`` (the project's default, the
loopback-UDP profile of ``smc_msgs_py.environment``).

Over shared memory a reader killed while it holds its port's lock leaves the writer waiting on that lock; Fast
DDS 2.14 gives up after 1 s (its boost ``interprocess_mutex`` lock timeout), and its port watchdog works in thirds
of a second: the stalls come at 0.33 s and 1.0 s. ``publish()`` holds the GIL, so the whole writer process stops.

    .venv/bin/python bench/shm_stall.py --kills 80 --domain-id 21
"""

from __future__ import annotations

import argparse
import json
import os
import random
import select
import signal
import subprocess
import sys
import time

from smc_msgs_py.environment import TRANSPORT_ENV, apply_defaults

ARMS = ("shm", "udp")


def writer(stall_s: float) -> None:
    import rclpy
    from std_msgs.msg import Float64MultiArray

    rclpy.init()
    node = rclpy.create_node("stall_writer")
    pub = node.create_publisher(Float64MultiArray, "stall_probe", 10)
    msg = Float64MultiArray(data=[0.0, 1.0, 2.0])
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    calls, stalls, worst = 0, [], 0.0
    while not stop:
        t0 = time.monotonic()
        pub.publish(msg)
        took = time.monotonic() - t0
        calls += 1
        worst = max(worst, took)
        if took >= stall_s:
            stalls.append(round(took, 3))
        time.sleep(0.0005)
    print(json.dumps({"publishes": calls, "worst_s": round(worst, 4), "stalls_s": stalls}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def reader() -> None:
    import rclpy
    from std_msgs.msg import Float64MultiArray

    rclpy.init()
    node = rclpy.create_node("stall_reader")
    heard = []

    def on_msg(_msg: Float64MultiArray) -> None:
        if not heard:
            heard.append(1)
            print("heard", flush=True)

    node.create_subscription(Float64MultiArray, "stall_probe", on_msg, 10)
    while True:
        rclpy.spin_once(node, timeout_sec=0.1)


class Arm:
    def __init__(self, transport: str, domain: int, stall_s: float) -> None:
        self.transport = transport
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
        for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTRTPS_DEFAULT_PROFILES_FILE"):
            self.env.pop(key, None)
        self.env[TRANSPORT_ENV] = transport
        apply_defaults(self.env)
        self.writer = self._spawn("writer", str(stall_s))
        self.reader: subprocess.Popen[str] | None = None
        self.kills = 0
        self.unheard = 0

    def _spawn(self, role: str, *args: str) -> subprocess.Popen[str]:
        return subprocess.Popen([sys.executable, __file__, "--role", role, *args], env=self.env,
                                stdout=subprocess.PIPE, text=True)

    def start_reader(self) -> None:
        self.reader = self._spawn("reader")

    def kill_reader(self, hear_timeout_s: float) -> None:
        assert self.reader is not None and self.reader.stdout is not None
        ready, _, _ = select.select([self.reader.stdout], [], [], hear_timeout_s)
        if not ready:
            self.unheard += 1
        time.sleep(0.3 + 0.05 * random.random())
        self.reader.kill()
        self.reader.wait()
        self.kills += 1

    def finish(self) -> dict:
        self.writer.send_signal(signal.SIGTERM)
        out, _ = self.writer.communicate(timeout=60)
        result = json.loads(out.strip().splitlines()[-1])
        return {"transport": self.transport, "kills": self.kills, "readers_never_heard": self.unheard, **result}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--kills", type=int, default=80, help="readers killed per arm (default 80)")
    p.add_argument("--domain-id", type=int, default=21, help="first of the two domains used (default 21)")
    p.add_argument("--stall-s", type=float, default=0.25, help="a publish() at least this long is a stall")
    p.add_argument("--role", choices=("writer", "reader"), help=argparse.SUPPRESS)
    p.add_argument("rest", nargs="*", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.role == "writer":
        writer(float(args.rest[0]))
        return 0
    if args.role == "reader":
        reader()
        return 0
    arms = [Arm(t, args.domain_id + i, args.stall_s) for i, t in enumerate(ARMS)]
    time.sleep(2.0)
    started = time.time()
    for _ in range(args.kills):
        for arm in arms:
            arm.start_reader()
        for arm in arms:
            arm.kill_reader(hear_timeout_s=10.0)
    time.sleep(2.0)
    load = os.getloadavg()
    print(f"{args.kills} reader kills per arm in {time.time() - started:.0f} s, load average "
          f"{load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f}")
    for arm in arms:
        r = arm.finish()
        stalls = r["stalls_s"]
        near_1s = sum(1 for s in stalls if s >= 0.9)
        print(f"{r['transport']:>8}: {r['publishes']} publishes, worst {r['worst_s'] * 1e3:.1f} ms; "
              f"{len(stalls)} stalls >= {args.stall_s:g} s ({near_1s} of about 1 s): {stalls}; "
              f"readers never heard: {r['readers_never_heard']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
