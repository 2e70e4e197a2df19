"""Does the loop hold beside busy neighbours? A default ``smc run`` beside each kind of neighbour, and without one.

    .venv/bin/python bench/neighbours.py [--seconds 60] [--repeat 3] [--cases quiet,params,killed,busy]
                                         [--transport udp,shm] [--separate] [--domain-id N] [--out DIR]

Each run is ``smc run`` as a user types it (composed, the default transport unless ``--transport`` names one),
``--seconds`` long, with one neighbour process on the same domain started once the bench's nodes are up:

* ``quiet``: no neighbour (the reference the others are read against, same minutes);
* ``params``: parameter sets on the controller as fast as they are answered (``super_twisting.k1`` between two
  values, one request at a time, as a slider in a live view sends them);
* ``killed``: every second a tool joins (an rclpy process reading ``/joint_states``), reads for about 0.6 s and
  is killed, 4 of 5 with SIGKILL (what a crashing ``ros2 topic echo`` does);
* ``busy``: 200 parameter sets a second (two requests in flight), 20 extra readers of ``/joint_states`` and a
  foreign publisher of malformed samples (``/joint_states`` with other joint names at 500 Hz).

Figures per run, read from the bag by the project's reader: the plant's mean rate, watchdog trips, the longest
period between two plant samples, the share of steps without a fresh command, and the neighbour's own count
(parameter sets answered, tools killed). Before every run the neighbours of the previous one are gone; SIGKILLed
tools leave Fast DDS shared-memory files behind, as on a user's machine, unless ``--clean-shm`` is given.

A benchmark, not a test: it asserts nothing and prints a markdown table (also ``DIR/table.md``).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

from smc_msgs_py.environment import TRANSPORT_ENV, apply_defaults

CASES = ("quiet", "params", "killed", "busy")
HERE = Path(__file__).resolve()


# -- the neighbours (run as ``neighbours.py --role ROLE``) --------------------------------------------------------
def _wait_for_controller(node: object, timeout_s: float = 120.0) -> None:
    import rclpy

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if ("controller", "/") in node.get_node_names_and_namespaces():  # type: ignore[attr-defined]
            return
        rclpy.spin_once(node, timeout_sec=0.1)  # type: ignore[arg-type]
    raise SystemExit("no controller node came up")


def role_params(seconds: float, in_flight: int, rate_hz: float) -> dict[str, float]:
    """Set ``super_twisting.k1`` back and forth; ``in_flight`` requests at once, at most ``rate_hz`` (0: as fast as
    answered)."""
    import rclpy
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    rclpy.init()
    node = rclpy.create_node("neighbour_params")
    _wait_for_controller(node)
    client = node.create_client(SetParameters, "/controller/set_parameters")
    client.wait_for_service(timeout_sec=60.0)
    values = (250.0, 260.0)
    sent = answered = refused = 0
    pending: list[object] = []
    t_end = time.monotonic() + seconds
    next_t = time.monotonic()
    while time.monotonic() < t_end:
        while len(pending) < in_flight and (rate_hz <= 0 or time.monotonic() >= next_t):
            req = SetParameters.Request(
                parameters=[Parameter("super_twisting.k1", value=values[sent % 2]).to_parameter_msg()])
            pending.append(client.call_async(req))
            sent += 1
            next_t += 1.0 / rate_hz if rate_hz > 0 else 0.0
        rclpy.spin_once(node, timeout_sec=0.001)
        for fut in [f for f in pending if f.done()]:  # type: ignore[attr-defined]
            pending.remove(fut)
            answered += 1
            result = fut.result()  # type: ignore[attr-defined]
            refused += sum(1 for r in result.results if not r.successful)
    node.destroy_node()
    rclpy.try_shutdown()
    return {"sets_answered": answered, "sets_per_s": answered / seconds, "sets_refused": refused}


def _spin_until_stopped(node: object) -> None:
    """Spin ``node`` until SIGTERM or SIGINT, then leave rclpy cleanly."""
    import rclpy

    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
    try:
        while True:
            rclpy.spin_once(node, timeout_sec=0.1)  # type: ignore[arg-type]
    except KeyboardInterrupt:
        pass
    node.destroy_node()  # type: ignore[attr-defined]
    rclpy.try_shutdown()


def role_reader(n_readers: int) -> None:
    """``n_readers`` subscriptions to ``/joint_states`` (default QoS, as ``ros2 topic echo``), until killed."""
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node(f"neighbour_reader_{os.getpid()}")
    for _ in range(n_readers):
        node.create_subscription(JointState, "/joint_states", lambda _m: None, qos_profile_sensor_data)
    _spin_until_stopped(node)


def role_malformed(rate_hz: float) -> None:
    """``/joint_states`` with other joint names at ``rate_hz``, until killed."""
    import rclpy
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node("neighbour_malformed")
    pub = node.create_publisher(JointState, "/joint_states", 10)
    msg = JointState(name=["not_a_joint"], position=[0.0])
    node.create_timer(1.0 / rate_hz, lambda: pub.publish(msg))
    _spin_until_stopped(node)


def _spawn(role: str, *args: str, env: dict[str, str]) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, str(HERE), "--role", role, *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)


def _stop(proc: subprocess.Popen[bytes], sig: int = signal.SIGTERM) -> None:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(10)


def role_killed(seconds: float, env: dict[str, str]) -> dict[str, float]:
    """Every second a reader tool joins, reads for about 0.6 s and is killed (4 of 5 with SIGKILL)."""
    rng = random.Random(1)
    killed = terminated = 0
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        t0 = time.monotonic()
        tool = _spawn("reader", "1", env=env)
        time.sleep(max(0.0, 0.6 + rng.uniform(-0.2, 0.2)))
        if rng.random() < 0.8:
            _stop(tool, signal.SIGKILL)
            killed += 1
        else:
            _stop(tool, signal.SIGTERM)
            terminated += 1
        time.sleep(max(0.0, 1.0 - (time.monotonic() - t0)))
    return {"tools_sigkilled": killed, "tools_sigtermed": terminated}


def role_busy(seconds: float, env: dict[str, str]) -> dict[str, float]:
    readers = _spawn("reader", "20", env=env)
    malformed = _spawn("malformed", "500", env=env)
    try:
        return role_params(seconds, in_flight=2, rate_hz=200.0)
    finally:
        _stop(readers)
        _stop(malformed)


# -- the runs ----------------------------------------------------------------------------------------------------
def _figures(bag: Path) -> dict[str, float]:
    import numpy as np

    from smc_control import bags
    from smc_control.runtime import results
    from smc_plant_sim.registry import PLANT_JOINTS

    joints = PLANT_JOINTS["egr"]  # the plant's samples (a busy neighbour publishes others)
    timing = results.plant_timing(bag, joint_names=joints)
    stamps = bags.read_joint_states(bag, names=joints).t_stamp_ns
    worst = int(np.argmax(np.diff(stamps))) if stamps.size > 1 else 0
    return {"rate_hz": timing.mean_rate_hz, "trips": timing.watchdog_trips,
            "max_period_ms": timing.max_period_s * 1e3, "p99_period_ms": timing.p99_period_s * 1e3,
            "stale_pct": 100.0 * timing.share_without_fresh_command,
            "longest_at_s": (stamps[worst] - stamps[0]) * 1e-9, "span_s": (stamps[-1] - stamps[0]) * 1e-9,
            "foreign_samples": timing.foreign_samples}


def one_run(case: str, seconds: float, transport: str | None, domain: int, out: Path, separate: bool,
            clean_shm: bool) -> dict[str, object]:
    env = apply_defaults({**os.environ, "ROS_DOMAIN_ID": str(domain),
                          **({TRANSPORT_ENV: transport} if transport else {})})
    run_dir = out / f"{case}-{transport or 'default'}-{time.strftime('%H%M%S')}"
    bag = run_dir / "bag"
    run_dir.mkdir(parents=True)
    if clean_shm:
        subprocess.run([sys.executable, "-c", "import conftest; conftest._clean_shm()"],
                       cwd=HERE.parent.parent / "tests", check=False)
    load_before = os.getloadavg()[0]
    cmd = [sys.executable, "-m", "smc_control.cli", "run", "--duration", f"{seconds + 4:g}", "--bag", str(bag),
           "--domain-id", str(domain), *(["--separate"] if separate else [])]
    log = (run_dir / "smc_run.log").open("wb")
    bench = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    own: dict[str, float] = {}
    try:
        if case == "params":
            own = _run_role("params", seconds, env)
        elif case == "killed":
            own = role_killed(seconds, env)
        elif case == "busy":
            own = _run_role("busy", seconds, env)
        code = bench.wait(seconds + 240)
    finally:
        if bench.poll() is None:
            bench.kill()
        log.close()
    row: dict[str, object] = {"case": case, "transport": transport or "default", "exit": code,
                              "load": round(load_before, 2), **own}
    try:
        row.update(_figures(bag))
    except Exception as err:
        row["error"] = str(err)[:200]
    return row


def _run_role(role: str, seconds: float, env: dict[str, str]) -> dict[str, float]:
    """A neighbour in a process of its own (its rclpy context apart from this script's), its figures as JSON."""
    proc = subprocess.run([sys.executable, str(HERE), "--role", role, "--seconds", f"{seconds:g}"], env=env,
                          capture_output=True, text=True, timeout=seconds + 240, check=False)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    return json.loads(lines[-1]) if lines else {"neighbour_error": proc.stderr[-200:]}  # type: ignore[dict-item]


def _table(rows: list[dict[str, object]]) -> str:
    head = ("| case | transport | exit | load | rate (Hz) | trips | longest period (ms) | p99 (ms) | stale (%) | "
            "neighbour |")
    lines = [head, "|" + "---|" * 10]
    for r in rows:
        own = ", ".join(f"{k} {v:.0f}" if isinstance(v, float) else f"{k} {v}" for k, v in r.items()
                        if k.startswith(("sets", "tools", "neighbour")))
        if "error" in r:
            lines.append(f"| {r['case']} | {r['transport']} | {r['exit']} | {r['load']} | bag: {r['error']} |||||"
                         f" {own} |")
            continue
        lines.append(f"| {r['case']} | {r['transport']} | {r['exit']} | {r['load']} | {r['rate_hz']:.1f} | "
                     f"{r['trips']} | {r['max_period_ms']:.1f} at {r['longest_at_s']:.1f} of {r['span_s']:.0f} s | "
                     f"{r['p99_period_ms']:.2f} | {r['stale_pct']:.2f} |"
                     f" {own} |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--role", choices=("params", "reader", "malformed", "busy"), help=argparse.SUPPRESS)
    ap.add_argument("role_args", nargs="*", help=argparse.SUPPRESS)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--transport", default="", help="comma-separated SMC_DDS_TRANSPORT values, udp and shm "
                                                     "(default: unset, the project's default)")
    ap.add_argument("--separate", action="store_true", help="one process per node (smc run --separate)")
    ap.add_argument("--clean-shm", action="store_true", help="remove dead processes' shared-memory files first")
    ap.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0") or 0) or 142)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    if args.role == "params":
        print(json.dumps(role_params(args.seconds, in_flight=1, rate_hz=0.0)), flush=True)
        return 0
    if args.role == "busy":
        print(json.dumps(role_busy(args.seconds, dict(os.environ))), flush=True)
        return 0
    if args.role == "reader":
        role_reader(int(args.role_args[0]) if args.role_args else 1)
        return 0
    if args.role == "malformed":
        role_malformed(float(args.role_args[0]) if args.role_args else 500.0)
        return 0
    cases = [c for c in args.cases.split(",") if c]
    unknown = sorted(set(cases) - set(CASES))
    if unknown:
        print(f"neighbours.py: --cases {','.join(unknown)}: accepted {', '.join(CASES)}", file=sys.stderr)
        return 2
    transports = [t for t in args.transport.split(",") if t] or [None]
    out = args.out or Path(f"/tmp/neighbours-{os.getpid()}")
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for i in range(args.repeat):
        for transport in transports:
            for case in cases:
                row = one_run(case, args.seconds, transport, args.domain_id, out, args.separate, args.clean_shm)
                rows.append(row)
                print(f"[{i + 1}/{args.repeat}] {json.dumps(row)}", flush=True)
    table = _table(rows)
    (out / "table.md").write_text(table + "\n")
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
