"""Domain isolation and loopback-only DDS, checked on real processes.

* Two talker/listener pairs run at the same time on two ``ROS_DOMAIN_ID``s, on the same topic name: each
  listener hears its own talker and never the other domain's.
* With the project's default environment (``smc_msgs_py.environment.apply_defaults``:
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``), no RTPS packet of the run leaves the loopback interface: while a
  talker and a listener run, a raw ``AF_PACKET`` socket (root only) sees every frame on every interface; UDP
  datagrams whose payload starts with ``b"RTPS"`` are counted per interface. Frames on ``lo`` are the positive
  control (discovery of the pair goes over loopback UDP), so a capture that sees nothing fails the test rather
  than passing it. This test only listens: it never sends a frame itself.

RTPS packets are attributed to a domain by their UDP destination port (RTPS port mapping, PB = 7400, DG = 250:
every port of domain ``d`` lies in ``[7400 + 250 d, 7400 + 250 (d + 1))``); the zero asserted is for this run's
domain, and packets of other domains (other work on the machine) are reported, not asserted on.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import pytest
from conftest import DOMAIN_HI, DOMAIN_LO

from smc_msgs_py.environment import apply_defaults

RTPS_PORT_BASE, RTPS_DOMAIN_GAIN = 7400, 250
ETH_P_ALL = 0x0003

TALKER = r'''
import sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("iso_talker")
pub = node.create_publisher(String, "/iso_chatter", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
tag = sys.argv[1]
n = 0
def tick():
    global n
    pub.publish(String(data=f"{tag}:{n}"))
    n += 1
node.create_timer(0.02, tick)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
    pass
finally:
    node.destroy_node()
    rclpy.try_shutdown()
'''

LISTENER = r'''
import json, sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
want, linger_s, give_up_s = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
rclpy.init()
node = rclpy.create_node("iso_listener")
heard = {}
def on_msg(msg):
    tag = msg.data.split(":")[0]
    heard[tag] = heard.get(tag, 0) + 1
node.create_subscription(String, "/iso_chatter", on_msg, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
t0 = time.monotonic()
t_enough = None
while time.monotonic() - t0 < give_up_s:
    rclpy.spin_once(node, timeout_sec=0.05)
    if t_enough is None and sum(heard.values()) >= want:
        t_enough = time.monotonic()
    if t_enough is not None and time.monotonic() - t_enough > linger_s:
        break
print(json.dumps(heard), flush=True)
node.destroy_node()
rclpy.try_shutdown()
'''


def _env(tmp_path: Path, domain: int, name: str, transport: str = "udp") -> dict[str, str]:
    """The project's default environment (discovery range left to apply_defaults) on ``domain``, with
    ``SMC_DDS_TRANSPORT=transport``."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS", "FASTRTPS_DEFAULT_PROFILES_FILE")}
    env["SMC_DDS_TRANSPORT"] = transport
    apply_defaults(env)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_LOG_DIR"] = str(tmp_path / "ros_log" / name)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _scripts(tmp_path: Path) -> tuple[Path, Path]:
    talker, listener = tmp_path / "talker.py", tmp_path / "listener.py"
    talker.write_text(TALKER)
    listener.write_text(LISTENER)
    return talker, listener


def _stop(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _run_pairs(tmp_path: Path, domains: dict[str, int], want: int = 25, linger_s: float = 1.0,
               transport: str = "udp") -> dict[str, dict]:
    """Start a talker (tag = key) and a listener on each domain at once; returns what each listener heard."""
    talker, listener = _scripts(tmp_path)
    talkers = [subprocess.Popen([sys.executable, str(talker), tag], env=_env(tmp_path, d, f"talker_{tag}", transport),
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
               for tag, d in domains.items()]
    listeners = {tag: subprocess.Popen([sys.executable, str(listener), str(want), str(linger_s), "30"],
                                       env=_env(tmp_path, d, f"listener_{tag}", transport), stdout=subprocess.PIPE,
                                       stderr=subprocess.PIPE, text=True)
                 for tag, d in domains.items()}
    heard: dict[str, dict] = {}
    try:
        for tag, proc in listeners.items():
            out, err = proc.communicate(timeout=60)
            assert proc.returncode == 0, err
            heard[tag] = json.loads(out.strip().splitlines()[-1])
    finally:
        for proc in [*listeners.values(), *talkers]:
            _stop(proc)
    return heard


def _other_domain(domain: int) -> int:
    """A domain of the test run's own range, half the range away from ``domain``."""
    span = DOMAIN_HI - DOMAIN_LO + 1
    return DOMAIN_LO + (domain - DOMAIN_LO + span // 2) % span


def test_two_domains_in_parallel_do_not_hear_each_other(tmp_path: Path, fresh_domain_id: int) -> None:
    domains = {"A": fresh_domain_id, "B": _other_domain(fresh_domain_id)}
    heard = _run_pairs(tmp_path, domains)
    print(f"domains {domains}: heard {heard}")
    for tag in domains:
        assert heard[tag].get(tag, 0) >= 25, f"listener {tag} did not hear its own talker: {heard}"
        assert set(heard[tag]) == {tag}, f"listener {tag} heard another domain: {heard}"


# ----------------------------------------------------------------------------------------------------------
# Capture


def rtps_udp_ports(frame: bytes) -> tuple[int, int] | None:
    """(source port, destination port) if ``frame`` (Ethernet II, optional 802.1Q tags) is an RTPS UDP datagram.

    IPv4 (header length from IHL, only the first fragment can be recognised) and IPv6 (UDP as the first next
    header; extension headers are not followed) are understood; anything else gives None.
    """
    if len(frame) < 14:
        return None
    off = 12
    (ethertype,) = struct.unpack_from("!H", frame, off)
    while ethertype in (0x8100, 0x88A8) and len(frame) >= off + 6:
        off += 4
        (ethertype,) = struct.unpack_from("!H", frame, off)
    off += 2
    if ethertype == 0x0800 and len(frame) >= off + 20:
        ihl = (frame[off] & 0x0F) * 4
        if frame[off + 9] != 17:
            return None
        udp = off + ihl
    elif ethertype == 0x86DD and len(frame) >= off + 40:
        if frame[off + 6] != 17:
            return None
        udp = off + 40
    else:
        return None
    if len(frame) < udp + 12:
        return None
    sport, dport = struct.unpack_from("!HH", frame, udp)
    return (sport, dport) if frame[udp + 8 : udp + 12] == b"RTPS" else None


def rtps_domain(port: int) -> int:
    """The DDS domain an RTPS port belongs to (-1 below the base port)."""
    return (port - RTPS_PORT_BASE) // RTPS_DOMAIN_GAIN if port >= RTPS_PORT_BASE else -1


def test_frame_classifier_on_built_frames() -> None:
    def ipv4_udp(payload: bytes, proto: int = 17) -> bytes:
        eth = b"\x00" * 12 + struct.pack("!H", 0x0800)
        ip = struct.pack("!BBHHHBBH4s4s", 0x45, 0, 20 + 8 + len(payload), 0, 0, 64, proto, 0,
                         bytes([127, 0, 0, 1]), bytes([127, 0, 0, 1]))
        return eth + ip + struct.pack("!HHHH", 40000, 7650, 8 + len(payload), 0) + payload

    assert rtps_udp_ports(ipv4_udp(b"RTPS\x02\x03" + b"\x00" * 14)) == (40000, 7650)
    assert rtps_udp_ports(ipv4_udp(b"XXXX" + b"\x00" * 16)) is None
    assert rtps_udp_ports(ipv4_udp(b"RTPS" + b"\x00" * 16, proto=6)) is None
    assert rtps_udp_ports(b"\x00" * 10) is None
    # port 7650 = 7400 + 250 * 1: domain 1 (its discovery multicast port)
    assert rtps_domain(7650) == 1 and rtps_domain(7400 + 250 * 7 + 11) == 7 and rtps_domain(5000) == -1


class Capture:
    """Counts RTPS datagrams per (interface, domain) seen by one raw socket on all interfaces, in a thread."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.ntohs(ETH_P_ALL))
        self.sock.settimeout(0.2)
        self.counts: Counter[tuple[str, int]] = Counter()
        self.frames = 0
        self.ports: dict[tuple[str, int], set[tuple[int, int]]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                frame, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            self.frames += 1
            ports = rtps_udp_ports(frame)
            if ports is not None:
                key = (str(addr[0]), rtps_domain(ports[1]))
                self.counts[key] += 1
                self.ports.setdefault(key, set()).add(ports)

    def __enter__(self) -> Capture:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.sock.close()


def _interfaces() -> list[str]:
    return [name for _, name in socket.if_nameindex()]


@pytest.mark.parametrize("transport", ["shm", "udp"])
def test_no_dds_packet_leaves_loopback_by_default(transport: str, tmp_path: Path, fresh_domain_id: int) -> None:
    others = [name for name in _interfaces() if name != "lo"]
    if not others:
        pytest.skip("no non-loopback interface to listen on")
    try:
        capture = Capture()
    except PermissionError as err:
        pytest.skip(f"raw AF_PACKET sockets not permitted here (needs root or CAP_NET_RAW): {err}")
    env = _env(tmp_path, fresh_domain_id, "probe", transport)
    # udp (SMC_DDS_TRANSPORT): the range is SYSTEM_DEFAULT and the loopback profile alone keeps DDS local
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == ("LOCALHOST" if transport == "shm" else "SYSTEM_DEFAULT")
    with capture:
        time.sleep(0.3)  # the capture thread is up before the first participant announces itself
        heard = _run_pairs(tmp_path, {"A": fresh_domain_id}, want=25, linger_s=1.5, transport=transport)
        time.sleep(0.3)
    ours = {iface: n for (iface, dom), n in capture.counts.items() if dom == fresh_domain_id}
    foreign = {f"{iface}/domain {dom} ports {sorted(capture.ports[(iface, dom)])[:4]}": n
               for (iface, dom), n in capture.counts.items() if dom != fresh_domain_id and iface != "lo"}
    print(f"{transport}: domain {fresh_domain_id}, interfaces {others}: {capture.frames} frames seen; RTPS "
          f"datagrams of the run per interface {ours}; other domains off loopback {foreign}; heard {heard}")
    assert heard["A"].get("A", 0) >= 25, heard
    # positive control: the capture does see the run's RTPS traffic on loopback
    assert ours.get("lo", 0) > 0, f"capture saw no RTPS datagram of domain {fresh_domain_id} on lo: {capture.counts}"
    leaked = {iface: n for iface, n in ours.items() if iface != "lo"}
    assert not leaked, f"RTPS datagrams of domain {fresh_domain_id} on non-loopback interfaces: {leaked}"
