"""The plant's rate under a flood on its command input, against its rate without one, in the same run.

    .venv/bin/python bench/command_flood.py [--phase-s 4] [--rate 20000] [--domain-id N] [--rt-priority 0]

A benchmark, not a test: it prints figures; nothing is asserted. One plant process (EGR, 1 kHz, normal priority
by default, as under ``ros2 run``) and, in turn:

* ``quiet``: nothing on its command input;
* ``flood valid``: a flooder process publishing well-formed commands (0.5 V, the project's layout) at ``--rate``
  messages per second on ``controller/commands``;
* ``flood NaN``: the same with a NaN value;
* ``quiet again``.

The flooder publishes prepared CDR bytes (``publish`` of ``bytes``), paced on the steady clock; its achieved rate
is printed. Per phase, from the plant's own ``/plant/diagnostics`` records (read by this process): the plant's
step rate (steps / stamp time between the first and last periodic record of the phase, the first 0.5 s of each
phase left out), the longest time between two of its own ticks (``window_max_period_s``), commands accepted and
refused, and the ratio of the rate to the quiet phase's. CPU per process (utime + stime over wall time).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from proc_stats import cpu_seconds, node_priority

from smc_msgs_py.environment import apply_defaults

SETTLE_S = 0.5


def flood(kind: str, rate_hz: float, seconds: float) -> int:
    """Publish ``rate_hz`` commands per second for ``seconds`` (``kind``: valid or nan); prints what was sent."""
    apply_defaults()
    import rclpy
    from rclpy.node import Node
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64MultiArray

    from smc_msgs_py import qos, topics
    from smc_msgs_py.conversions import make_command_msg, set_float_data

    rclpy.init()
    node = Node("flooder")
    pub = node.create_publisher(Float64MultiArray, topics.relative(topics.COMMAND_INPUT), qos.LOOP_READ)
    msg = make_command_msg("voltage", 1)
    set_float_data(msg, [math.nan if kind == "nan" else 0.5])
    wire = serialize_message(msg)
    # wait until the plant's reader is matched (a flood into nobody measures nothing)
    deadline = time.monotonic() + 10.0
    while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    sent = 0
    t0 = time.monotonic()
    end = t0 + seconds
    while True:
        now = time.monotonic()
        if now >= end:
            break
        due = int((now - t0) * rate_hz)
        for _ in range(min(due - sent, 1000)):
            pub.publish(wire)
            sent += 1
    wall = time.monotonic() - t0
    print(f"{sent} {wall:.6f}", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


class Watcher:
    """The plant's periodic diagnostics records, as they come (this process's own node)."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.experimental import EventsExecutor
        from rclpy.node import Node
        from std_msgs.msg import Float64MultiArray

        from smc_msgs_py import qos
        from smc_msgs_py.conversions import read_record

        rclpy.init()
        self.node = Node("flood_watcher")
        self.records: list[dict[str, float]] = []
        self._read = read_record

        def on_diag(msg: Any) -> None:
            rec = {k: float(v[0]) for k, v in self._read(msg).items() if len(v)}
            rec["wall"] = time.monotonic()
            if rec.get("event") == 0.0:
                self.records.append(rec)

        self.node.create_subscription(Float64MultiArray, "/plant/diagnostics", on_diag, qos.RECORD)
        self.executor = EventsExecutor()
        self.executor.add_node(self.node)

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown()


def phase_figures(records: list[dict[str, float]], w0: float, w1: float) -> dict[str, float]:
    rows = [r for r in records if w0 + SETTLE_S <= r["wall"] <= w1]
    if len(rows) < 2:
        return {"rate_hz": math.nan, "max_period_ms": math.nan, "accepted": math.nan, "rejected": math.nan,
                "superseded": math.nan}
    a, b = rows[0], rows[-1]
    return {
        "rate_hz": (b["steps"] - a["steps"]) / (b["stamp_s"] - a["stamp_s"]),
        "max_period_ms": 1e3 * max(r["window_max_period_s"] for r in rows[1:]),
        "accepted": b["commands_accepted"] - a["commands_accepted"],
        "rejected": b["commands_rejected"] - a["commands_rejected"],
        "superseded": b.get("commands_superseded", math.nan) - a.get("commands_superseded", math.nan),
    }


def _phase(a: argparse.Namespace, watcher: Watcher, pid: int, kind: str | None) -> tuple[dict[str, float], str,
                                                                                         float]:
    """One phase: (figures, what the flooder sent, plant cpu in cores)."""
    cpu0, w0 = cpu_seconds(pid), time.monotonic()
    flooder = None
    if kind is not None:
        env = apply_defaults(dict(os.environ))
        flooder = subprocess.Popen([sys.executable, __file__, "--flooder", kind, "--rate", str(a.rate),
                                    "--seconds", str(a.phase_s + SETTLE_S)], stdout=subprocess.PIPE, text=True,
                                   env=env)
    watcher.spin(a.phase_s + (2 * SETTLE_S if kind is not None else SETTLE_S))
    w1 = time.monotonic()
    sent = ""
    if flooder is not None:
        out, _ = flooder.communicate(timeout=30)
        n, wall = [*out.split(), "0", "1"][:2]
        sent = f"{int(n) / float(wall):.0f} msg/s sent"
    return phase_figures(watcher.records, w0, w1), sent, (cpu_seconds(pid) - cpu0) / (w1 - w0)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--phase-s", type=float, default=4.0, help="length of each phase (s, default 4)")
    p.add_argument("--rate", type=float, default=20000.0, help="flood rate (messages/s, default 20000)")
    p.add_argument("--rounds", type=int, default=3, help="rounds of quiet, valid flood, NaN flood (default 3)")
    p.add_argument("--domain-id", type=int, default=None)
    p.add_argument("--rt-priority", type=int, default=0,
                   help="SCHED_FIFO priority of the plant, 0 = none (default: none, as under ros2 run)")
    p.add_argument("--flooder", choices=("valid", "nan"), help=argparse.SUPPRESS)
    p.add_argument("--seconds", type=float, default=0.0, help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(a.domain_id)
    if a.flooder:
        return flood(a.flooder, a.rate, a.seconds)
    node_priority(a.rt_priority)
    from smc_control.runtime.processes import start_node, stop_processes

    run_dir = Path(tempfile.mkdtemp(prefix="command_flood_"))
    load_before = os.getloadavg()
    plant = start_node("plant", "smc_plant_sim.nodes.plant_node", run_dir=run_dir, domain_id=a.domain_id,
                       extra_args=["-p", "diagnostics_rate_hz:=10.0"])
    watcher = Watcher()
    results: list[tuple[str, dict[str, float], str, float]] = []
    try:
        deadline = time.monotonic() + 60.0
        while len(watcher.records) < 3:
            if time.monotonic() > deadline or not plant.alive:
                raise SystemExit(f"the plant did not come up:\n{plant.log_tail()}")
            watcher.spin(0.1)
        for _ in range(a.rounds):
            for name, kind in (("quiet", None), ("flood valid", "valid"), ("flood NaN", "nan")):
                results.append((name, *_phase(a, watcher, plant.pid, kind)))
    finally:
        watcher.close()
        stop_processes([plant])
    print(f"command flood: {a.rate:g} msg/s, {a.rounds} rounds of 3 phases of {a.phase_s:g} s, plant priority "
          f"{a.rt_priority}; load average before {load_before}, after {os.getloadavg()}")
    for name, f, sent, cpu in results:
        print(f"  {name:12s} rate {f['rate_hz']:7.1f} Hz, max period {f['max_period_ms']:7.2f} ms, accepted "
              f"{f['accepted']:6.0f}, refused {f['rejected']:6.0f}, superseded {f['superseded']:6.0f}, plant cpu "
              f"{cpu:.2f} cores  {sent}")
    quiet = statistics.median(f["rate_hz"] for name, f, _, _ in results if name == "quiet")
    for phase in ("quiet", "flood valid", "flood NaN"):
        rates = [f["rate_hz"] for name, f, _, _ in results if name == phase]
        worst = max(f["max_period_ms"] for name, f, _, _ in results if name == phase)
        med = statistics.median(rates)
        print(f"  median {phase:12s} {med:7.1f} Hz = {med / quiet:6.1%} of quiet (min {min(rates):.1f} Hz), "
              f"longest period {worst:.2f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
