"""What a live view client costs the loop: one run of the EGR benchmark (composed bench, the nodes at the real-time
priority ``smc run`` gives them) with the live node, in phases:

    no client | a client at 100 Hz | a client at 1 kHz (live_rate_hz 2000: every sample) |
    a client that never reads (``--never-reads-s``) | no client again

and per phase the plant's rate and share of steps without a fresh command (from the bag), the CPU of the bench
process and of the live node (``/proc/<pid>/stat``), each against the no-client phase, the live node's RSS (for
the client that never reads: at its start, its largest and at its end, sampled every 0.5 s), what the client got,
and the CPU of this script's process (the client, and the experiment's monitor). The client that never reads has
a 4 KiB receive buffer; at its end it reads until it has caught up: the largest gap between two of those
``/controller/state`` samples is what the server dropped instead of buffering. Prints a table and the load
average; asserts nothing.

    .venv/bin/python bench/live_cost.py [--phase-s 10] [--never-reads-s 10] [--domain-id N] [--rt-priority N]

``--never-reads-s 60`` is the memory run: the live node's RSS stays bounded for a client that never reads.
"""

from __future__ import annotations

import argparse
import asyncio
import itertools
import json
import os
import socket
import struct
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import websockets
from proc_stats import cpu_seconds, node_priority, rss_kb

from smc_control.runtime import results
from smc_control.runtime.experiment import COMPOSED_PROCESS, LIVE_PROCESS, Experiment
from smc_control.runtime.spec import ExperimentSpec

SUBPROTOCOL = "foxglove.sdk.v1"
"""The protocol's current name (the server of foxglove-sdk 0.30 accepts no other); the same protocol as
``foxglove.websocket.v1``."""
WATCHED = ("/controller/state", "/joint_states")
SLOW_RCVBUF = 4096
CATCH_UP_S = 10.0
"""How long the client that never reads reads at its end to catch up (what the server and the kernel's socket
buffers hold for it: up to tcp_wmem's 4 MiB is the kernel's, not the live node's)."""


class Client(threading.Thread):
    """A Foxglove client subscribed to the 1 kHz channels; ``reads`` False: it never reads after subscribing (a
    4 KiB receive buffer: its TCP window fills at once and the server must drop or disconnect) until it is
    stopped, when it reads what is left until it has caught up."""

    def __init__(self, port: int, reads: bool) -> None:
        super().__init__(daemon=True)
        self.port, self.reads = port, reads
        self.stop = threading.Event()
        self.frames = 0
        self.state_ns: list[int] = []
        self.closed = ""

    def run(self) -> None:
        asyncio.run(self._session())

    async def _session(self) -> None:
        sock = socket.socket()
        if not self.reads:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, SLOW_RCVBUF)
        sock.connect(("127.0.0.1", self.port))
        sock.setblocking(False)
        async with websockets.connect(f"ws://127.0.0.1:{self.port}", subprotocols=[SUBPROTOCOL], max_size=None,
                                      max_queue=1 if not self.reads else 1024, sock=sock,
                                      ping_interval=None) as ws:
            channels: dict[str, int] = {}
            while not all(t in channels for t in WATCHED):
                msg = await ws.recv()
                if isinstance(msg, str) and json.loads(msg).get("op") == "advertise":
                    channels.update({c["topic"]: c["id"] for c in json.loads(msg)["channels"]})
            subs = [{"id": i, "channelId": channels[t]} for i, t in enumerate(WATCHED)]
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            while not self.reads and not self.stop.is_set():
                await asyncio.sleep(0.1)
            end = None if self.reads else time.monotonic() + CATCH_UP_S
            try:
                while not (self.stop.is_set() if end is None else time.monotonic() > end):
                    try:
                        frame = await asyncio.wait_for(ws.recv(), 0.2)
                    except TimeoutError:
                        continue
                    if isinstance(frame, bytes):
                        self.frames += 1
                        sub, log_ns = struct.unpack_from("<IQ", frame, 1)
                        if sub == 0 and not self.reads:
                            self.state_ns.append(log_ns)
                            if time.time_ns() - log_ns < 200_000_000:  # caught up: what was held is read
                                break
            except websockets.ConnectionClosed as err:
                self.closed = str(err)

    def largest_gap_s(self) -> float:
        t = sorted(self.state_ns)
        return max((b - a for a, b in itertools.pairwise(t)), default=0) * 1.0e-9


def _own_cpu_s() -> float:
    """This process's CPU (s): the client's thread and the experiment's monitor, without the node processes."""
    t = os.times()
    return t.user + t.system


def _load() -> str:
    return Path("/proc/loadavg").read_text().strip()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--phase-s", type=float, default=10.0)
    ap.add_argument("--never-reads-s", type=float, default=None, help="length of that phase (default: --phase-s)")
    ap.add_argument("--domain-id", type=int, default=None)
    ap.add_argument("--rt-priority", type=int, default=None, help="the nodes' SCHED_FIFO priority (default: as "
                                                                   "smc run gives it; 0: the default policy)")
    args = ap.parse_args()
    node_priority(args.rt_priority)
    never_s = args.phase_s if args.never_reads_s is None else args.never_reads_s
    port = _free_port()
    tmp = Path(tempfile.mkdtemp(prefix="live_cost_"))
    phases = [("no client", None, None, args.phase_s), ("client 100 Hz", 100.0, True, args.phase_s),
              ("client 1 kHz", 2000.0, True, args.phase_s), ("client never reads", 2000.0, False, never_s),
              ("no client again", None, None, args.phase_s)]
    spec = ExperimentSpec(bag=tmp / "bag", run_dir=tmp / "run", duration_s=1000.0, domain_id=args.domain_id,
                          start_delay_s=0.5, composed=True, live=("127.0.0.1", port))
    rows: list[dict[str, Any]] = []
    print(f"load at start: {_load()}", flush=True)
    exp = Experiment(spec)
    try:
        exp.start()
        origin = exp.wait_for_origin()
        exp.wait_until(1.0)
        for name, rate, reads, length_s in phases:
            client = None
            if rate is not None:
                exp._mon().set_parameters(LIVE_PROCESS, {"live_rate_hz": rate}, timeout_s=30.0)
                client = Client(port, bool(reads))
                client.start()
                exp.wait_until(exp.experiment_time() + 1.0)  # subscribed, readers up
            pids = {k: exp.procs[k].pid for k in (COMPOSED_PROCESS, LIVE_PROCESS)}
            cpu0 = {k: cpu_seconds(p) for k, p in pids.items()}
            own0 = _own_cpu_s()
            t0, w0 = exp.experiment_time(), time.monotonic()
            rss = [rss_kb(pids[LIVE_PROCESS])]
            while exp.experiment_time() < t0 + length_s:
                exp.wait_until(min(t0 + length_s, exp.experiment_time() + 0.5))
                rss.append(rss_kb(pids[LIVE_PROCESS]))
            t1, wall = exp.experiment_time(), time.monotonic() - w0
            cpu = {k: (cpu_seconds(p) - cpu0[k]) / wall for k, p in pids.items()}
            cpu["script"] = (_own_cpu_s() - own0) / wall
            row = {"phase": name, "t": (t0, t1), "cpu": cpu, "rss": rss, "load": _load().split()[:3]}
            if client is not None:
                client.stop.set()
                client.join(5.0)
                row.update(reads=reads, frames=client.frames, gap_s=client.largest_gap_s(), closed=client.closed)
            rows.append(row)
            print(f"{name}: done, load {' '.join(row['load'])}", flush=True)
    finally:
        exp.stop()
    base = rows[0]["cpu"]
    print(f"{'phase':<20} {'plant Hz':>9} {'stale %':>8} {'bench CPU':>10} {'vs none':>8} {'live CPU':>9} "
          f"{'live RSS MB start/max/end':>26} {'frames/s':>9} {'script CPU':>10}  load")
    for r in rows:
        timing = results.plant_timing(spec.bag, r["t"], origin)
        span = r["t"][1] - r["t"][0]
        frames_s = r["frames"] / span if r.get("reads") else 0.0
        rss = f"{r['rss'][0] / 1024:.1f}/{max(r['rss']) / 1024:.1f}/{r['rss'][-1] / 1024:.1f}"
        print(f"{r['phase']:<20} {timing.mean_rate_hz:9.2f} {100 * timing.share_without_fresh_command:8.3f} "
              f"{100 * r['cpu'][COMPOSED_PROCESS]:9.1f}% {r['cpu'][COMPOSED_PROCESS] / base[COMPOSED_PROCESS]:8.2f} "
              f"{100 * r['cpu'][LIVE_PROCESS]:8.1f}% {rss:>26} {frames_s:9.1f} {100 * r['cpu']['script']:9.1f}%  "
              f"{' '.join(r['load'])}")
    for r in rows:
        if r["phase"] == "client never reads":
            print(f"client that never reads: {r['phase']} {r['t'][1] - r['t'][0]:.0f} s, then read "
                  f"{r['frames']} frames to catch up; largest gap between their state samples {r['gap_s']:.2f} s"
                  f"{'; closed: ' + r['closed'] if r['closed'] else ''}; live RSS growth "
                  f"{(max(r['rss']) - r['rss'][0]) / 1024:.1f} MB")
    print(f"bag {spec.bag}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
