"""Process environment defaults every project process applies before rclpy starts.

DDS must never leave this machine unless the user says so: discovery is limited to
localhost (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) by default. A user who wants
another range sets the variable explicitly; we never override an explicit choice.

The transport (``SMC_DDS_TRANSPORT``, docs/safety.md "Killed processes and Fast DDS shared memory"):

* ``udp`` (the default): UDP on 127.0.0.1 only, no shared memory, through a Fast DDS XML profile written by
  :func:`loopback_profile_path` (its sockets bind 127.0.0.1 alone, so nothing leaves the machine). Over shared
  memory a reader process that is killed can stall the processes writing to it for 0.3 to 1 s (the writer
  waits on a lock the dead process held, in its ``publish()``, which holds the GIL; ``bench/shm_stall.py``), so
  a crashing ``ros2 topic echo`` beside the bench could trip the plant's watchdog: the loop must not depend on
  its neighbours. rmw_fastrtps adds shared memory whenever the range is ``LOCALHOST``, so this choice sets the
  range to ``SYSTEM_DEFAULT``: the profile, not the range, keeps discovery on the loopback. Processes of both
  kinds discover each other (a ``ros2`` tool in a plain ROS shell sees the bench). Each participant announces
  itself every 0.25 s (Fast DDS's default is 3 s): over unicast a participant that joins learns of the others
  only from their next announcement, and with 3 s a recorder left running missed the first 1.3 s of a new
  publisher's messages (measured here; shared memory's discovery does not wait).
* ``shm``: what the RMW picks with ``LOCALHOST`` (Fast DDS's shared memory between local processes, and UDP),
  with the risk above.

Left unset, ``udp`` applies only to rmw_fastrtps_cpp, and only when the user has set neither a Fast DDS profile
file (``FASTRTPS_DEFAULT_PROFILES_FILE``) nor a discovery range other than ``LOCALHOST``: their choice stands,
silently. Set to ``udp`` explicitly in those cases, one warning line says it is ignored.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from collections.abc import Iterator, MutableMapping
from pathlib import Path

__all__ = ["DEFAULTS", "DEFAULT_TRANSPORT", "LOOPBACK_UDP_PROFILE", "TRANSPORTS", "TRANSPORT_ENV", "apply_defaults",
           "loopback_profile_path", "transport_applied"]

DEFAULTS = {
    "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
    "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
}

TRANSPORT_ENV = "SMC_DDS_TRANSPORT"
TRANSPORTS = ("udp", "shm")
DEFAULT_TRANSPORT = "udp"
PROFILES_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"

LOOPBACK_UDP_PROFILE = """<?xml version="1.0" encoding="UTF-8"?>
<!-- Written by smc_msgs_py.environment (SMC_DDS_TRANSPORT=udp): UDP on 127.0.0.1 only, no shared memory. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>smc_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="smc_udp_loopback" is_default_profile="true">
      <rtps>
        <userTransports><transport_id>smc_udp_loopback</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
          </discovery_config>
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
"""


def _profile_location(directory: Path | None = None) -> Path:
    folder = Path(directory) if directory is not None else Path(tempfile.gettempdir())
    return folder / f"smc-fastdds-udp-loopback-{os.getuid()}.xml"


def loopback_profile_path(directory: Path | None = None) -> Path:
    """The loopback-UDP profile as a file (written once per user, rewritten only if its text differs)."""
    path = _profile_location(directory)
    try:
        if path.read_text() == LOOPBACK_UDP_PROFILE:
            return path
    except OSError:
        pass
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_text(LOOPBACK_UDP_PROFILE)
    tmp.replace(path)
    return path


def _apply_transport(target: MutableMapping[str, str]) -> None:
    given = target.get(TRANSPORT_ENV, "").strip()
    choice = given or DEFAULT_TRANSPORT
    if choice not in TRANSPORTS:
        print(f"{TRANSPORT_ENV}={choice}: not a transport; choose one of {', '.join(TRANSPORTS)}", file=sys.stderr)
        raise SystemExit(2)
    if choice == "shm" or target.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") != "rmw_fastrtps_cpp":
        return
    ours = str(_profile_location())
    profile = target.get(PROFILES_ENV, "")
    if profile and profile != ours:  # (the file is written only when it is used)
        if given:
            print(f"{TRANSPORT_ENV}=udp ignored: {PROFILES_ENV} is set ({profile}); that profile decides the "
                  "transport", file=sys.stderr)
        return
    rng = target.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "")
    # SYSTEM_DEFAULT without our profile is the user's own range (this function sets both together)
    mine = rng in ("", "LOCALHOST") or (rng == "SYSTEM_DEFAULT" and profile == ours)
    if not mine and not (given and rng == "SYSTEM_DEFAULT"):
        if given:
            print(f"{TRANSPORT_ENV}=udp ignored: ROS_AUTOMATIC_DISCOVERY_RANGE={rng} asks for more than this "
                  "machine", file=sys.stderr)
        return
    target[PROFILES_ENV] = str(loopback_profile_path())
    target["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"


def apply_defaults(env: MutableMapping[str, str] | None = None) -> MutableMapping[str, str]:
    """Fill in the project's defaults where the variable is unset (or empty), then apply ``SMC_DDS_TRANSPORT``."""
    target = os.environ if env is None else env
    for key, value in DEFAULTS.items():
        if not target.get(key):
            target[key] = value
    _apply_transport(target)
    return target


@contextlib.contextmanager
def transport_applied(transport: str | None) -> Iterator[None]:
    """This process's environment with ``SMC_DDS_TRANSPORT=transport`` applied, for an ``rclpy.init`` inside the
    block (a participant reads it when it is created); the environment is restored afterwards."""
    if transport is None:
        yield
        return
    saved = dict(os.environ)
    env = dict(os.environ)
    env[TRANSPORT_ENV] = transport
    apply_defaults(env)
    os.environ.update(env)
    try:
        yield
    finally:
        for key in set(os.environ) - set(saved):
            del os.environ[key]
        os.environ.update(saved)
