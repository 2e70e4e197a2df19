"""What a live view client costs the loop: one run of the EGR benchmark (composed bench) with the live node, in
phases of ``--phase-s`` each:

    no client | a client at 100 Hz | a client at 1 kHz (live_rate_hz 2000: every sample) | a client that never reads

and per phase the plant's rate and share of steps without a fresh command (from the bag), the CPU of the bench
process and of the live node (``/proc/<pid>/stat``), each against the no-client phase, and the live node's RSS
at the phase's end (bounded for the client that never reads). Prints a table and the load average; asserts nothing.

    .venv/bin/python bench/live_cost.py [--phase-s 10] [--domain-id N]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import websockets
from proc_stats import cpu_seconds, rss_kb

from smc_control.runtime import results
from smc_control.runtime.experiment import COMPOSED_PROCESS, LIVE_PROCESS, Experiment
from smc_control.runtime.spec import ExperimentSpec

SUBPROTOCOL = "foxglove.sdk.v1"
"""The protocol's current name (the server of foxglove-sdk 0.30 accepts no other); the same protocol as
``foxglove.websocket.v1``."""
WATCHED = ("/controller/state", "/joint_states")


class Client(threading.Thread):
    """A Foxglove client subscribed to the 1 kHz channels; ``reads`` False: it never reads after subscribing
    (its TCP window fills and the server must drop or disconnect it)."""

    def __init__(self, port: int, reads: bool) -> None:
        super().__init__(daemon=True)
        self.port, self.reads = port, reads
        self.stop = threading.Event()
        self.frames = 0

    def run(self) -> None:
        asyncio.run(self._session())

    async def _session(self) -> None:
        async with websockets.connect(f"ws://127.0.0.1:{self.port}", subprotocols=[SUBPROTOCOL], max_size=None,
                                      max_queue=1 if not self.reads else 1024) as ws:
            channels: dict[str, int] = {}
            while not all(t in channels for t in WATCHED):
                msg = await ws.recv()
                if isinstance(msg, str) and json.loads(msg).get("op") == "advertise":
                    channels.update({c["topic"]: c["id"] for c in json.loads(msg)["channels"]})
            subs = [{"id": i, "channelId": channels[t]} for i, t in enumerate(WATCHED)]
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            while not self.stop.is_set():
                if not self.reads:
                    await asyncio.sleep(0.1)
                    continue
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.2)
                except TimeoutError:
                    continue
                self.frames += isinstance(frame, bytes)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--phase-s", type=float, default=10.0)
    ap.add_argument("--domain-id", type=int, default=None)
    args = ap.parse_args()
    port = _free_port()
    tmp = Path(tempfile.mkdtemp(prefix="live_cost_"))
    phases = [("no client", None, None), ("client 100 Hz", 100.0, True), ("client 1 kHz", 2000.0, True),
              ("client never reads", 2000.0, False)]
    spec = ExperimentSpec(bag=tmp / "bag", run_dir=tmp / "run", duration_s=1000.0, domain_id=args.domain_id,
                          start_delay_s=0.5, composed=True, live=("127.0.0.1", port))
    rows: list[dict[str, Any]] = []
    exp = Experiment(spec)
    try:
        exp.start()
        origin = exp.wait_for_origin()
        exp.wait_until(1.0)
        for name, rate, reads in phases:
            client = None
            if rate is not None:
                exp._mon().set_parameters(LIVE_PROCESS, {"live_rate_hz": rate}, timeout_s=30.0)
                client = Client(port, bool(reads))
                client.start()
                exp.wait_until(exp.experiment_time() + 1.0)  # subscribed, readers up
            pids = {k: exp.procs[k].pid for k in (COMPOSED_PROCESS, LIVE_PROCESS)}
            cpu0 = {k: cpu_seconds(p) for k, p in pids.items()}
            t0, w0 = exp.experiment_time(), time.monotonic()
            exp.wait_until(t0 + args.phase_s)
            t1, wall = exp.experiment_time(), time.monotonic() - w0
            cpu = {k: (cpu_seconds(p) - cpu0[k]) / wall for k, p in pids.items()}
            rows.append({"phase": name, "t": (t0, t1), "cpu": cpu, "live_rss_kb": rss_kb(pids[LIVE_PROCESS]),
                         "frames": client.frames if client else 0, "load": os.getloadavg()})
            if client is not None:
                client.stop.set()
                client.join(5.0)
    finally:
        exp.stop()
    base = rows[0]["cpu"]
    print(f"{'phase':<20} {'plant Hz':>9} {'stale %':>8} {'bench CPU':>10} {'vs none':>8} {'live CPU':>9} "
          f"{'live RSS MB':>12} {'frames/s':>9}  load")
    for r in rows:
        timing = results.plant_timing(spec.bag, r["t"], origin)
        span = r["t"][1] - r["t"][0]
        print(f"{r['phase']:<20} {timing.mean_rate_hz:9.2f} {100 * timing.share_without_fresh_command:8.3f} "
              f"{100 * r['cpu'][COMPOSED_PROCESS]:9.1f}% {r['cpu'][COMPOSED_PROCESS] / base[COMPOSED_PROCESS]:8.2f} "
              f"{100 * r['cpu'][LIVE_PROCESS]:8.1f}% {r['live_rss_kb'] / 1024:12.1f} {r['frames'] / span:9.1f}  "
              f"{' '.join(f'{x:.2f}' for x in r['load'])}")
    print(f"bag {spec.bag}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
