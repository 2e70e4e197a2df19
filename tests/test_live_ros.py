"""The live view on a running bench, through a real WebSocket client speaking the Foxglove protocol.

One experiment (EGR, super-twisting on S2) with the live node beside it (``ExperimentSpec.live``, what
``smc run --live`` starts). A client written here from the public protocol (subprotocol ``foxglove.sdk.v1``, the
name foxglove-sdk gives ``foxglove.websocket.v1``: JSON ops, binary message data frames with opcode 1) connects,
reads the channels and their schemas, subscribes to the controller's state, sets ``super_twisting.k1`` from the
parameters capability, tries an out-of-range value and floods sets; bad clients send garbage first, one leaves in
the middle of a frame. Then a slow client subscribes to the 1 kHz channels at ``live_rate_hz`` 2000 and never
reads for :data:`SLOW_S`. The tests then check what the clients got, the value the node holds (read back through
rclpy's get_parameters, as ``smc param get`` reads it), the bag's parameter events, and the live node's memory
while the slow client did not read.
"""

from __future__ import annotations

import asyncio
import base64
import itertools
import json
import os
import socket
import struct
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

websockets = pytest.importorskip("websockets")

from smc_control import bags, live  # noqa: E402
from smc_control.runtime.experiment import LIVE_PROCESS, Experiment  # noqa: E402
from smc_control.runtime.spec import ExperimentSpec, unavailable_reason  # noqa: E402

_UNAVAILABLE = unavailable_reason()
pytestmark = pytest.mark.skipif(bool(_UNAVAILABLE), reason=f"EGR scenario not available: {_UNAVAILABLE}")

SUBPROTOCOL = "foxglove.sdk.v1"
"""The protocol's current name (the server of foxglove-sdk 0.30 accepts no other); the same protocol as
``foxglove.websocket.v1``."""
K1 = "controller.super_twisting.k1"
NEW_K1 = 123.25
RATE_HZ = 100.0
WATCH_S = 2.0
FLOOD = 60
SLOW_S = 8.0
"""How long the slow client does not read (the bench script's memory run does it for 60 s: bench/live_cost.py
``--never-reads-s 60``)."""
SLOW_RCVBUF = 4096


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Client:
    """What a Foxglove client saw."""

    server_info: dict[str, Any] = field(default_factory=dict)
    channels: dict[str, dict[str, Any]] = field(default_factory=dict)
    state: list[tuple[int, dict[str, Any]]] = field(default_factory=list)
    replies: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    statuses: list[dict[str, Any]] = field(default_factory=list)
    k1_before: Any = None
    k1_held: Any = None
    live_alive_after_bad_client: bool = False
    slow: dict[str, Any] = field(default_factory=dict)
    exit_codes: dict[str, int] = field(default_factory=dict)
    bag: Path = Path()


async def _read(ws: Any, out: Client, until: Any, timeout_s: float) -> None:
    """Read frames into ``out`` until ``until()`` or ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not until() and time.monotonic() < deadline:
        try:
            frame = await asyncio.wait_for(ws.recv(), max(0.01, deadline - time.monotonic()))
        except TimeoutError:
            break
        if isinstance(frame, bytes):
            assert frame[0] == 1, f"binary opcode {frame[0]}"
            _, _, log_time = struct.unpack_from("<BIQ", frame)
            out.state.append((log_time, json.loads(frame[13:])))
            continue
        msg = json.loads(frame)
        op = msg.get("op")
        if op == "serverInfo":
            out.server_info = msg
        elif op == "advertise":
            out.channels.update({c["topic"]: c for c in msg["channels"]})
        elif op == "status":
            out.statuses.append(msg)
        elif op == "parameterValues":
            out.replies.setdefault(str(msg.get("id")), []).extend(msg["parameters"])


BAD_FRAMES: list[bytes | str] = [
    b"\x07garbage",
    "not json at all",
    json.dumps({"op": "no_such_op"}),
    json.dumps({"op": "subscribe", "subscriptions": [{"id": 9, "channelId": 999999}]}),
    json.dumps({"op": "setParameters", "parameters": [{"name": "nobody.x", "value": 1}], "id": "x"}),
]


async def _bad_clients(port: int) -> int:
    """Each bad frame from a client of its own (the server may drop it); then one that leaves mid-handshake.
    Returns how many of them the server closed."""
    closed = 0
    for frame in BAD_FRAMES:
        async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL]) as ws:
            try:
                await ws.send(frame)
                await asyncio.sleep(0.1)
                await ws.send(json.dumps({"op": "getParameters", "parameterNames": [K1], "id": "alive"}))
                await asyncio.wait_for(ws.recv(), 0.5)
            except (TimeoutError, websockets.ConnectionClosed):
                closed += 1
    with socket.create_connection(("127.0.0.1", port)) as raw:
        raw.sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\n")
    _leave_mid_frame(port)
    return closed


def _leave_mid_frame(port: int) -> None:
    """A client that completes the handshake, then sends 10 bytes of a text frame announcing 1000, and leaves."""
    key = base64.b64encode(os.urandom(16)).decode()
    with socket.create_connection(("127.0.0.1", port), timeout=5.0) as raw:
        raw.sendall(f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                    f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                    f"Sec-WebSocket-Protocol: {SUBPROTOCOL}\r\n\r\n".encode())
        answer = b""
        while b"\r\n\r\n" not in answer:
            answer += raw.recv(4096)
        assert answer.startswith(b"HTTP/1.1 101"), answer[:200]
        raw.sendall(bytes([0x81, 0x80 | 126]) + struct.pack(">H", 1000) + os.urandom(4) + b"x" * 10)


def _rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


async def _slow_client(port: int, pid: int) -> dict[str, Any]:
    """Subscribe to the 1 kHz channels with a 4 KiB receive buffer and read nothing for ``SLOW_S`` (the live node's
    RSS sampled meanwhile), then read until caught up (what the server and the kernel's socket buffers hold)."""
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, SLOW_RCVBUF)
    sock.connect(("127.0.0.1", port))
    sock.setblocking(False)
    out: dict[str, Any] = {"stamps_ns": [], "closed": False}
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], max_size=None, max_queue=1,
                                  ping_interval=None, sock=sock) as ws:  # no pings: its own would time out
        channels: dict[str, int] = {}
        while not {"/controller/state", "/joint_states"} <= set(channels):
            msg = json.loads(await asyncio.wait_for(ws.recv(), 10.0))
            if msg.get("op") == "advertise":
                channels.update({c["topic"]: c["id"] for c in msg["channels"]})
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": 0, "channelId": channels["/controller/state"]}, {"id": 1, "channelId": channels["/joint_states"]}]}))
        await asyncio.sleep(1.0)  # the readers made, the queues full
        rss = [_rss_kb(pid)]
        for _ in range(int(SLOW_S / 0.5)):
            await asyncio.sleep(0.5)
            rss.append(_rss_kb(pid))
        out["rss_kb"] = rss
        end = time.monotonic() + 10.0
        try:
            while time.monotonic() < end:
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.2)
                except TimeoutError:
                    continue
                if isinstance(frame, bytes) and struct.unpack_from("<I", frame, 1)[0] == 0:
                    out["stamps_ns"].append(struct.unpack_from("<Q", frame, 5)[0])
                    if time.time_ns() - out["stamps_ns"][-1] < 200_000_000:
                        break  # caught up: all that was held for it is read
        except websockets.ConnectionClosed:
            out["closed"] = True
    return out


async def _session(port: int, out: Client) -> None:
    await _bad_clients(port)
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], max_size=None) as ws:
        await _read(ws, out, lambda: "/controller/state" in out.channels and "/plant/diagnostics" in out.channels,
                    20.0)
        state = out.channels["/controller/state"]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": state["id"]}]}))
        await _read(ws, out, lambda: bool(out.state), 10.0)  # the first sample: the reader is up
        out.state.clear()
        await _read(ws, out, lambda: False, WATCH_S)
        await ws.send(json.dumps({"op": "getParameters", "parameterNames": [K1], "id": "before"}))
        await _read(ws, out, lambda: "before" in out.replies, 10.0)
        await ws.send(json.dumps({"op": "setParameters", "parameters": [{"name": K1, "value": NEW_K1}], "id": "set"}))
        await _read(ws, out, lambda: "set" in out.replies, 10.0)
        await ws.send(json.dumps({"op": "setParameters", "parameters": [{"name": K1, "value": -5.0}], "id": "bad"}))
        await _read(ws, out, lambda: "bad" in out.replies and any(s["level"] == 2 for s in out.statuses), 10.0)
        await ws.send(json.dumps({"op": "getParameters", "parameterNames": [], "id": "all"}))
        await _read(ws, out, lambda: "all" in out.replies, 15.0)
        for i in range(FLOOD):  # a flood of sets: the same value, as fast as the socket takes them
            await ws.send(json.dumps({"op": "setParameters", "parameters": [{"name": K1, "value": NEW_K1}],
                                      "id": f"flood{i}"}))
        await _read(ws, out, lambda: f"flood{FLOOD - 1}" in out.replies, 30.0)


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory, module_domain_id: int) -> Iterator[Client]:
    tmp = tmp_path_factory.mktemp("live")
    port = _free_port()
    spec = ExperimentSpec(bag=tmp / "bag", run_dir=tmp / "run", duration_s=60.0, domain_id=module_domain_id,
                          start_delay_s=0.5, composed=True, live=("127.0.0.1", port))
    out = Client(bag=spec.bag)
    exp = Experiment(spec)
    try:
        exp.start()
        exp.wait_for_origin()
        out.k1_before = exp.get_parameters("controller", ["super_twisting.k1"])["super_twisting.k1"]
        asyncio.run(_session(port, out))
        out.live_alive_after_bad_client = exp.procs[LIVE_PROCESS].alive()
        out.k1_held = exp.get_parameters("controller", ["super_twisting.k1"])["super_twisting.k1"]
        assert exp.set_parameters(LIVE_PROCESS, {"live_rate_hz": 2000.0}) == [(True, "")]
        out.slow = asyncio.run(_slow_client(port, exp.procs[LIVE_PROCESS].pid))
        exp.wait_until(exp.experiment_time() + 0.3)
    finally:
        out.exit_codes = exp.stop()
    yield out


def test_channels_are_advertised_with_json_schemas_of_named_fields(client: Client) -> None:
    assert client.server_info.get("capabilities") and "parameters" in client.server_info["capabilities"]
    state = client.channels["/controller/state"]
    assert state["encoding"] == "json" and state["schemaEncoding"] == "jsonschema"
    props = json.loads(state["schema"])["properties"]
    for name in ("position_rad", "velocity_estimate_rad_s", "reference_rad", "reference_rate_rad_s", "error_rad",
                 "sliding", "sliding_rate", "command", "command_unit", "saturated", "law", "gains"):
        assert name in props, name
    diag = json.loads(client.channels["/plant/diagnostics"]["schema"])["properties"]
    for name in ("window_rate_hz", "share_without_fresh_command", "watchdog", "command_age_s"):
        assert name in diag, name
    for topic in ("/joint_states", "/reference", "/faults", "/diagnostics"):
        assert topic in client.channels, topic


def test_the_state_arrives_at_live_rate_hz_with_named_values(client: Client) -> None:
    stamps = [m["stamp_s"] for _, m in client.state]
    assert len(stamps) > 10
    span = stamps[-1] - stamps[0]
    rate = (len(stamps) - 1) / span
    assert rate == pytest.approx(RATE_HZ, rel=0.05), f"{len(stamps)} samples in {span:.3f} s"
    last = client.state[-1][1]
    assert last["law"] == "super_twisting" and last["command_unit"] == "volts"
    assert "k1" in last["gains"] or last["gains"]  # the law's gains, by name
    assert len(last["position_rad"]) == 1 and len(last["error_rad"]) == 1
    assert client.state[-1][0] == round(last["stamp_s"] * 1e9)  # logged at the sample's own time


def test_a_value_set_from_the_panel_is_the_nodes_and_an_out_of_range_one_is_refused_with_its_reason(
        client: Client) -> None:
    [before] = client.replies["before"]
    assert before["name"] == K1 and before["value"] == pytest.approx(client.k1_before)
    [after] = client.replies["set"]
    assert after["value"] == pytest.approx(NEW_K1)
    [kept] = client.replies["bad"]
    assert kept["value"] == pytest.approx(NEW_K1)  # the old value stays
    refusals = [s for s in client.statuses if s["level"] == 2 and K1 in s["message"]]
    assert refusals and "-5" in refusals[0]["message"] and "range" in refusals[0]["message"]
    assert client.k1_held == pytest.approx(NEW_K1)  # what the node holds (rclpy get_parameters)


def test_the_panel_lists_every_nodes_parameters_as_node_dot_name(client: Client) -> None:
    names = {p["name"] for p in client.replies["all"]}
    assert {K1, "controller.law", "plant.temperature_c", "reference.horizon_s"} <= names
    assert not {n for n in names if n.endswith("use_sim_time")}


def test_the_change_is_in_the_bag_as_a_parameter_event(client: Client) -> None:
    changes = []
    for _, msg in bags.read_messages(client.bag, "/parameter_events"):
        changes += [(msg.node, p.name, p.value.double_value) for p in msg.changed_parameters]
    assert ("/controller", "super_twisting.k1", NEW_K1) in changes
    assert ("/controller", "super_twisting.k1", -5.0) not in changes


def test_a_flood_of_parameter_sets_is_limited_and_answered(client: Client) -> None:
    answered = [k for k in client.replies if k.startswith("flood")]
    assert len(answered) == FLOOD
    limited = [s for s in client.statuses if "parameter sets a second" in s["message"]]
    assert limited and limited[0]["level"] == 2
    assert client.k1_held == pytest.approx(NEW_K1)


def test_a_client_that_never_reads_is_dropped_or_throttled_not_buffered(client: Client) -> None:
    """The live node's memory stays within the documented bound while a client reads nothing of two 1 kHz channels,
    and what the server held for it is not every sample: the client was disconnected, or when it reads at last,
    the samples it gets have a gap of over a second (a reading client's are milliseconds apart): the kernel's socket
    buffers hold the oldest (up to tcp_wmem's 4 MiB, about 3 s of the two channels), the server's backlog the
    newest, and what came between was dropped."""
    rss = client.slow["rss_kb"]
    growth = (max(rss) - rss[0]) * 1024
    assert growth < live.QUEUED_BYTES_BOUND, f"live node RSS grew {growth / 2**20:.1f} MiB: {rss}"
    print(f"live node RSS {rss[0] / 1024:.1f} MiB, grew {growth / 2**20:.2f} MiB")
    stamps = sorted(client.slow["stamps_ns"])
    gap_s = max((b - a for a, b in itertools.pairwise(stamps)), default=0) * 1e-9
    assert client.slow["closed"] or gap_s > 1.0, f"{len(stamps)} samples, largest gap {gap_s:.3f} s"


def test_bad_clients_harm_nothing(client: Client) -> None:
    assert client.live_alive_after_bad_client
    assert client.state  # the good client after them was served
    assert all(code == 0 for code in client.exit_codes.values()), client.exit_codes


def test_closing_the_parameter_bridge_ends_a_call_in_flight(fresh_domain_id: int) -> None:
    """The panel's calls run in the server's threads; the live node's stop closes the bridge while one may wait
    for a node: the call gives up with a refusal naming the stop, and the bridge's executor and node are shut
    down only once it has."""
    import threading

    from smc_control.nodes.live_params import ParameterBridge
    from smc_msgs_py.schema import ParameterError

    bridge = ParameterBridge("/nobody_here", timeout_s=60.0)
    errors: list[BaseException] = []

    def call() -> None:
        try:
            bridge.get([K1])
        except BaseException as err:  # whatever the call raised is the test's finding
            errors.append(err)

    thread = threading.Thread(target=call, daemon=True)
    thread.start()
    time.sleep(0.5)  # the call is waiting for the controller's parameter service
    bridge.close()
    thread.join(20.0)
    assert not thread.is_alive(), "the call in flight went on after close()"
    assert len(errors) == 1 and isinstance(errors[0], ParameterError), errors
    assert "stopping" in str(errors[0])
