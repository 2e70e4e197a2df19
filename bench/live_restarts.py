"""The live node started and stopped again and again, alone on a domain with this script publishing its 1 kHz
topics: a signal at a random moment of its start-up, or once a client is connected, has subscribed to every
channel and unsubscribed a few times (the readers made and destroyed), is subscribed again and asks for
parameters (the panel's calls then wait, in the server's threads, for bench nodes that are not there when the
signal comes). Counts the runs that did not end cleanly (exit code not 0, or a traceback or ``InvalidHandle`` on
stderr) and prints the last lines of each one's stderr.

    .venv/bin/python bench/live_restarts.py [--runs 20] [--domain-id N]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time

import websockets

SUBPROTOCOL = "foxglove.sdk.v1"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def _client(port: int, deadline: float, proc: subprocess.Popen[str], sig: int) -> bool:
    """Connect (retrying until ``deadline``), subscribe to every channel, ask for parameters, and send the node
    ``sig`` while still connected; True if connected."""
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], open_timeout=1.0)
        except (OSError, TimeoutError, websockets.InvalidHandshake):
            await asyncio.sleep(0.1)
            continue
        async with ws:
            channels: list[int] = []
            end = time.monotonic() + 3.0
            while len(channels) < 6 and time.monotonic() < end:
                msg = json.loads(await asyncio.wait_for(ws.recv(), 3.0))
                if msg.get("op") == "advertise":
                    channels += [c["id"] for c in msg["channels"]]
            subscribe = json.dumps({"op": "subscribe",
                                    "subscriptions": [{"id": i, "channelId": c} for i, c in enumerate(channels)]})
            for _ in range(random.randint(0, 8)):  # subscribed and unsubscribed: the readers made and destroyed
                await ws.send(subscribe)
                await asyncio.sleep(random.uniform(0.01, 0.1))
                await ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": list(range(len(channels)))}))
                await asyncio.sleep(random.uniform(0.01, 0.1))
            await ws.send(subscribe)
            await ws.send(json.dumps({"op": "getParameters", "parameterNames": [], "id": "all"}))
            await ws.send(json.dumps({"op": "setParameters", "id": "set",
                                      "parameters": [{"name": "controller.super_twisting.k1", "value": 1.0}]}))
            await asyncio.sleep(random.uniform(0.0, 0.6))  # the panel's calls in flight
            proc.send_signal(sig)
            await asyncio.sleep(0.5)
        return True
    return False


def publish(stop: threading.Event) -> None:
    """``/controller/state`` and ``/joint_states`` at about 1 kHz (what the live node's readers take)."""
    import rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    rclpy.init()
    node = rclpy.create_node("live_restarts_publisher")
    state = node.create_publisher(Float64MultiArray, "controller/state", 10)
    joints = node.create_publisher(JointState, "joint_states", 10)
    msg, js = Float64MultiArray(data=[0.0] * 40), JointState(name=["valve"], position=[0.0])
    while not stop.is_set():
        state.publish(msg)
        joints.publish(js)
        time.sleep(0.001)
    node.destroy_node()
    rclpy.shutdown()


def one_run(i: int, domain: int) -> tuple[int, str, str]:
    port = _free_port()
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    proc = subprocess.Popen([sys.executable, "-m", "smc_control.nodes.live_node", "--ros-args", "-p", f"port:={port}",
                             "-p", "live_rate_hz:=1000.0"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    sig = random.choice([signal.SIGINT, signal.SIGTERM])
    if i % 2 == 0:
        how = "start-up"
        time.sleep(random.uniform(0.0, 4.0))
    else:
        how = "client"
        try:
            connected = asyncio.run(_client(port, time.monotonic() + 15.0, proc, sig))
        except (OSError, TimeoutError, websockets.ConnectionClosed):
            connected = True
        how += "" if connected else " (never connected)"
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=20.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        err += "\n(did not stop within 20 s: killed)"
    return proc.returncode, f"{how}, {signal.Signals(sig).name}", err


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0") or 0))
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    random.seed(args.seed)
    os.environ.update(ROS_DOMAIN_ID=str(args.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    stop = threading.Event()
    publisher = threading.Thread(target=publish, args=(stop,), daemon=True)
    publisher.start()
    bad = 0
    for i in range(args.runs):
        code, how, err = one_run(i, args.domain_id)
        broken = code != 0 or "Traceback" in err or "InvalidHandle" in err
        bad += broken
        print(f"run {i:3d} ({how}): exit {code}{'  <-- ' if broken else ''}", flush=True)
        if broken:
            print("    " + "\n    ".join(err.strip().splitlines()[-12:]), flush=True)
    print(f"{bad} of {args.runs} runs did not end cleanly")
    stop.set()
    publisher.join(5.0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
