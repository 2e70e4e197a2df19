"""The fault table: each adversarial case against real processes, one figure each, on this commit.

    .venv/bin/python bench/fault_cases.py [--domain-id N] [--only 1,4,7] [--out DIR]

A benchmark, not a test: it asserts nothing; it prints the markdown table ``| case | what happened | figure |``
(also written to ``DIR/table.md``). Each case starts the processes with the project's own commands (``smc run``,
``smc analyze``, ``smc bag repair``, the nodes' modules), does the attack and reads its figure from the exit code,
the printed line or the bag (the project's bag reader). Cases:

1. SIGTERM to ``smc run``; 2. SIGHUP; 3. SIGKILL (nodes gone, ``smc bag repair``); 4. ``--fault`` stop, restart
and kill (``smc analyze --json``); 5. stale commands after two stalls; 6. two command sources (+3 V and -3 V at
1 kHz); 7. a 20 kHz flood (``bench/command_flood.py``, 3 rounds); 8. oversized input (10 MB ``law``, 10^6- and
10^4-element commands, ``data_offset`` 7, ``stride`` 999); 9. a full disk (a 2 MB tmpfs, root only); 10. an
existing or unwritable ``--bag``; 11. ``smc bag repair`` on a truncated bag and on a garbage metadata.yaml, ``smc
analyze`` on counts that disagree; 12. params-file errors and a recorder's misspelt key; 13. what anyone on the
domain can set (12 V, a 60 s watchdog) and what ``lock_safety`` makes read-only; 14. the law's period bound in the
docs against the code, and ``smc analyze --trajectory egr_step`` on an ``egr_benchmark`` bag; 15. the controller's
``output_limit`` read back from the bag; 16 to 18. a default run beside a parameter flood, tools killed beside it,
and busy neighbours (``bench/neighbours.py``), each beside the same run without; 19 to 22. a foreign
``/joint_states`` or ``/clock`` in a lockstep run, a 10^5-element ``JointState`` flood beside a composed run
(``bench/fault_cases_lockstep.py``); 23 to 27. the offline tools' limits, an objective that fails, a Dask worker
and scheduler killed mid-campaign and ``--resume`` (``bench/fault_cases_offline.py``); 28. the loop's process
beside a 10^5-element ``JointState`` flood (``bench/big_joint_state_loop.py``); 29 to 31. the recorder's bag budget,
a foreign flood of huge messages on a recorded topic, the read-back's peak memory on a 60 s bag
(``bench/fault_cases_records.py``; ``--long-bag`` there for a longer one); 32. the private APIs as used; 33. old
and ambiguous parameter names; 34. a missing params file to every node; 35. a compressed split bag and its
repair; 36. a foreign anonymous ``/controller/state`` beside a run recorded by name
(``bench/record_names_case.py``); 37. bad plugins through ``smc sim`` and ``smc run``, a plugin named like a
built-in, a plugin law's NaN through the nodes (``bench/plugin_faults.py``).

Every process runs in ``--domain-id`` (default: ``ROS_DOMAIN_ID``, else 141), discovery on localhost. The
machine's load average is printed before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from smc_control.runtime.processes import child_pids, is_running
from smc_msgs_py.environment import apply_defaults

REPO = Path(__file__).resolve().parent.parent
SMC = [sys.executable, "-m", "smc_control.cli"]
Row = tuple[str, str, str]


@dataclass
class Ctx:
    domain: int
    out: Path
    _bag: Path | None = None

    def dir(self, name: str) -> Path:
        d = self.out / name
        if d.exists():
            shutil.rmtree(d)
        d.mkdir(parents=True)
        return d

    def plain_bag(self) -> Path:
        """A short, clean ``smc run`` bag (2 s of the EGR benchmark), made once for the cases that need one."""
        if self._bag is None:
            d = self.dir("plain")
            done = run([*SMC, "run", "--duration", "2", "--bag", str(d / "bag"), "--start-delay", "0.3",
                        "--domain-id", str(self.domain)], timeout=240)
            if done.returncode != 0:
                raise RuntimeError(f"the plain run failed: {done.stdout[-2000:]} {done.stderr[-2000:]}")
            self._bag = d / "bag"
        return self._bag


def run(cmd: list[str], timeout: float = 120.0, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False, cwd=cwd,
                          env=apply_defaults(dict(os.environ)))


def one_line(text: str, pattern: str = "") -> str:
    """The first line of ``text`` holding ``pattern`` (the last non-empty line when none does), shortened."""
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    hits = [ln for ln in lines if pattern and pattern in ln]
    line = hits[0] if hits else (lines[-1] if lines else "(nothing printed)")
    return (line[:200] + "...") if len(line) > 200 else line


def first_line(done: subprocess.CompletedProcess[str]) -> str:
    """The first line a command printed (stdout, else stderr)."""
    lines = (done.stdout.strip() or done.stderr.strip() or "(nothing printed)").splitlines()
    return (lines[0][:200] + "...") if len(lines[0]) > 200 else lines[0]




@contextmanager
def started_run(cmd: list[str], log: Path, timeout_s: float = 120.0) -> Iterator[tuple[subprocess.Popen[bytes],
                                                                                         dict[int, str]]]:
    """``smc run`` with its output in ``log``, yielded with its node pids once "experiment running" is printed;
    whatever is left afterwards is SIGKILLed."""
    with log.open("wb") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=apply_defaults(dict(os.environ)))
    nodes: dict[int, str] = {}
    try:
        deadline = time.monotonic() + timeout_s
        while "experiment running" not in log.read_text(errors="replace"):
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"smc run did not come up: {log.read_text()[-2000:]}")
            time.sleep(0.05)
        nodes = {pid: _node_name(pid) for pid in child_pids(proc.pid)}
        yield proc, nodes
    finally:
        for pid in [proc.pid, *nodes]:
            if is_running(pid):
                os.kill(pid, signal.SIGKILL)
        proc.wait(10)


def _node_name(pid: int) -> str:
    """The node a child of ``smc run`` runs (its module's last part: plant_node, recorder_node, ...)."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return str(pid)
    mods = [
        argv[i + 1].decode() for i, a in enumerate(argv[:-1]) if a == b"-m"]
    return mods[0].rsplit(".", 1)[-1].removesuffix("_node") if mods else str(pid)


def _gone_ms(nodes: dict[int, str], t0: float, limit_s: float = 30.0) -> tuple[float, str]:
    """(ms until every node is gone, when each went: "plant 12, ...")."""
    when: dict[str, float] = {}
    while len(when) < len(nodes) and time.monotonic() - t0 < limit_s:
        for pid, name in nodes.items():
            if name not in when and not is_running(pid):
                when[name] = (time.monotonic() - t0) * 1e3
        time.sleep(0.005)
    each = ", ".join(f"{n} {ms:.0f}" for n, ms in sorted(when.items(), key=lambda e: e[1]))
    left = [n for n in nodes.values() if n not in when]
    return (max(when.values()) if when and not left else float("nan")), each + (f"; left {left}" if left else "")


def _bag_state(bag: Path) -> str:
    from smc_control import bags
    from smc_msgs_py import topics

    if not (bag / "metadata.yaml").is_file():
        return "no metadata.yaml"
    report = bags.check_bag(bag, [topics.JOINT_STATES, topics.CONTROLLER_STATE])
    n = report.topics[topics.JOINT_STATES].count if topics.JOINT_STATES in report.topics else 0
    return f"metadata.yaml, check {'ok' if report.ok else 'FAILED'}, {n} joint_states"


def smc_run_cmd(ctx: Ctx, bag: Path, duration: float, *extra: str) -> list[str]:
    return [*SMC, "run", "--duration", f"{duration:g}", "--bag", str(bag), "--start-delay", "0.3", "--domain-id",
            str(ctx.domain), *extra]


# -- cases ----------------------------------------------------------------------------------------------------------
def _stop_signal(ctx: Ctx, case: str, sig: signal.Signals) -> list[Row]:
    d = ctx.dir(f"case{case}")
    bag = d / "bag"
    with started_run(smc_run_cmd(ctx, bag, 30.0), d / "out.txt") as (proc, nodes):
        time.sleep(1.0)
        t0 = time.monotonic()
        proc.send_signal(sig)
        gone, each = _gone_ms(nodes, t0)  # polled while smc run stops them (it reaps them when it exits)
        code = proc.wait(60)
    out = (d / "out.txt").read_text()
    trace = "traceback" if "Traceback" in out else "no traceback"
    return [(case, f"{sig.name} to smc run ({len(nodes)} nodes): {one_line(out, 'stopped by')}",
             f"exit {code}; every node gone {gone:.0f} ms after the signal ({each} ms); {_bag_state(bag)}; "
             f"{trace}")]


def case_1(ctx: Ctx) -> list[Row]:
    return _stop_signal(ctx, "1", signal.SIGTERM)


def case_2(ctx: Ctx) -> list[Row]:
    return _stop_signal(ctx, "2", signal.SIGHUP)


def case_3(ctx: Ctx) -> list[Row]:
    d = ctx.dir("case3")
    bag = d / "bag"
    with started_run(smc_run_cmd(ctx, bag, 30.0), d / "out.txt") as (proc, nodes):
        time.sleep(1.0)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGKILL)
        gone, each = _gone_ms(nodes, t0)
    deadline = time.monotonic() + 10.0
    while not (bag / "metadata.yaml").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    before = _bag_state(bag)
    rep = run([*SMC, "bag", "repair", str(bag)])
    return [("3", f"SIGKILL of smc run ({len(nodes)} nodes); bag afterwards: {before}",
             f"every node gone {gone:.0f} ms after the kill ({each} ms); smc bag repair exit {rep.returncode}: "
             f"{first_line(rep)}; then {_bag_state(bag)}")]


FAULTS = ("controller:stop:0.4@0.6", "controller:restart:0.2@1.4", "controller:kill@12")


def case_4(ctx: Ctx) -> list[Row]:
    d = ctx.dir("case4")
    bag = d / "bag"
    cmd = smc_run_cmd(ctx, bag, 13.0, "--param", "plant.command_timeout_s=0.05")
    for f in FAULTS:
        cmd += ["--fault", f]
    done = run(cmd, timeout=300)
    (d / "out.txt").write_text(done.stdout + done.stderr)
    ana = run([*SMC, "analyze", str(bag), "--json"], timeout=180)
    rows: list[Row] = []
    try:
        faults = json.loads(ana.stdout)["faults"]
    except (ValueError, KeyError):
        return [("4", f"smc run exit {done.returncode}; smc analyze exit {ana.returncode}",
                 one_line(done.stdout + done.stderr + ana.stderr))]

    def ms(v: Any) -> str:
        return "none" if v is None else f"{v * 1e3:.0f} ms"

    restarted = sorted((d / "bag_run").glob("restart_*/logs/controller.log"))
    came_up = any("control starts" in p.read_text(errors="replace") for p in restarted)
    for f in faults:
        if f["fault"].startswith("controller:restart") and not came_up:
            f["fault"] += " (the new controller never logged 'control starts')"
        rows.append(("4", f"{f['fault']} (smc run exit {done.returncode}, command_timeout_s 0.05)",
                     f"trip {ms(f.get('watchdog_trip_s'))}, safe {ms(f.get('safe_s'))}, "
                     f"recovery {ms(f.get('recovery_s'))}"))
    return rows


STOPS = ((0.8, 1.0), (2.0, 3.0))


def case_5(ctx: Ctx) -> list[Row]:
    from smc_control.analysis.fault_report import read_fault_records
    from smc_control.runtime import results

    d = ctx.dir("case5")
    bag = d / "bag"
    cmd = smc_run_cmd(ctx, bag, 6.0, "--param", "plant.command_timeout_s=0.05")
    for dur, t in STOPS:
        cmd += ["--fault", f"controller:stop:{dur:g}@{t:g}"]
    done = run(cmd, timeout=300)
    (d / "out.txt").write_text(done.stdout + done.stderr)
    if not (bag / "metadata.yaml").exists():
        return [("5", f"smc run exit {done.returncode}", one_line(done.stdout + done.stderr))]
    diag = results.diagnostics(bag)
    ages = diag["window_max_command_age_s"][:, 0]
    limit = float(diag["max_command_age_s"][0, 0])
    stale = float(diag["commands_stale"][-1, 0])
    rows: list[Row] = [("5", f"two stalls (stop:0.8@1, stop:2@3), smc run exit {done.returncode}",
                        f"oldest sample an applied command answered {np.nanmax(ages) * 1e3:.2f} ms (limit "
                        f"{limit * 1e3:g} ms); commands_stale {stale:.0f}")]
    steps = {(r["fault"], r["phase"]): int(r["wall_ns"]) for r in read_fault_records(bag)}
    state = results.read_state(bag)
    stamp = np.round(state["stamp_s"][:, 0] * 1e9).astype(np.int64)
    for dur, t in STOPS:
        name = f"controller:stop:{dur:g}@{t:g}"
        stop_ns, cont_ns = steps[(name, "inject")], steps[(name, "continue")]
        # the first record sent after the SIGCONT for a sample taken after the stop began (50 ms: the step the
        # signal caught half-way may answer a sample a little younger than the stop's recorded time)
        new = np.nonzero((state.t_recv_ns > cont_ns) & (stamp > stop_ns + 50_000_000))[0]
        if new.size == 0:
            rows.append(("5", name, "no record after the stall"))
            continue
        i = int(new[0])
        velocity = float(state["velocity_estimate_rad_s"][i, 0])
        rows.append(("5", f"{name}: the controller's first record after the stall",
                     f"velocity estimate {velocity!r}, dt {state['dt_s'][i, 0] * 1e3:.3f} ms, sample "
                     f"{(stamp[i] - cont_ns) * 1e-6:+.1f} ms from the SIGCONT"))
    return rows


PUBLISHER = """
import sys, time
import rclpy
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray
from smc_msgs_py import qos
rclpy.init()
node = Node(sys.argv[3])
pub = node.create_publisher(Float64MultiArray, "/controller/commands", qos.PUBLISH)
msg = Float64MultiArray()
msg.data = [float(sys.argv[1])]
deadline = time.monotonic() + 30.0
while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
    time.sleep(0.01)
print("matched", flush=True)
t0, sent = time.monotonic(), 0
while time.monotonic() - t0 < float(sys.argv[2]):
    due = int((time.monotonic() - t0) * 1000.0)
    while sent < due:
        pub.publish(msg)
        sent += 1
    time.sleep(0.0002)
print(sent, flush=True)
node.destroy_node()
rclpy.try_shutdown()
"""


def _plant(ctx: Ctx, d: Path, *params: str) -> Any:
    from smc_control.runtime.processes import start_node

    args: list[str] = []
    for p in params:
        args += ["-p", p]
    return start_node("plant", "smc_plant_sim.nodes.plant_node", run_dir=d, domain_id=ctx.domain, extra_args=args)


class Watch:
    """A monitor node collecting the plant's joint states, diagnostics and input-fault counts."""

    def __init__(self, ctx: Ctx) -> None:
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        from smc_control.runtime.monitor import _Monitor
        from smc_msgs_py import qos, topics

        self.mon = _Monitor(ctx.domain)
        self.states: list[Any] = []
        self.diags: list[Any] = []
        self.faults: list[Any] = []
        node = self.mon.node
        node.create_subscription(JointState, topics.JOINT_STATES, self.states.append, qos.LOOP_READ)
        node.create_subscription(Float64MultiArray, topics.PLANT_DIAGNOSTICS, self.diags.append, qos.RECORD)
        node.create_subscription(Float64MultiArray, "/plant/input_faults", self.faults.append, qos.RECORD)

    def until(self, done: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not done():
            if time.monotonic() > deadline:
                return False
            self.mon.spin(0.02)
        return True

    @staticmethod
    def last(records: list[Any]) -> dict[str, float]:
        from smc_msgs_py.conversions import read_record

        if not records:
            return {}
        return {k: float(v[0]) for k, v in read_record(records[-1]).items() if len(v)}

    def close(self) -> None:
        self.mon.close()


def case_6(ctx: Ctx) -> list[Row]:
    from smc_control.runtime.processes import stop_processes
    from smc_msgs_py.conversions import read_record

    d = ctx.dir("case6")
    plant = _plant(ctx, d, "command_timeout_s:=1.0")
    watch = Watch(ctx)
    pubs: list[subprocess.Popen[str]] = []
    try:
        if not watch.until(lambda: bool(watch.states and watch.diags and watch.faults), 90.0):
            return [("6", "the plant did not come up", plant.log_tail(3))]
        env = apply_defaults(dict(os.environ))
        env["ROS_DOMAIN_ID"] = str(ctx.domain)
        for volts, name in (("3.0", "plus"), ("-3.0", "minus")):
            pubs.append(subprocess.Popen([sys.executable, "-c", PUBLISHER, volts, "12", name],
                                         stdout=subprocess.PIPE, text=True, env=env))
            watch.mon.spin(1.0)
        n0 = len(watch.states)
        watch.until(lambda: all(p.poll() is not None for p in pubs), 60.0)
        sent = [p.communicate()[0].split()[-1] for p in pubs]
        watch.mon.spin(0.5)
        recs = [read_record(m) for m in watch.diags]
        two = [r for r in recs if r["command_sources"][0] == 2.0]
        # the effort of the samples stamped while the plant saw two sources (its periodic records say when)
        lo, hi = ((float(two[0]["stamp_s"][0]), float(two[-1]["stamp_s"][0])) if two else (0.0, -1.0))
        effort = np.array([s.effort[0] for s in watch.states[n0:]
                           if lo <= s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec <= hi])
        signs = np.sign(effort[np.abs(effort) > 1e-9])
        flips = int(np.count_nonzero(np.diff(signs) != 0))
        applied = sorted({float(r["applied_input"][0]) for r in two})
        foreign = watch.last(watch.faults).get("commands:foreign_source", float("nan"))
    finally:
        watch.close()
        for p in pubs:
            if p.poll() is None:
                p.kill()
                p.wait(5)
        stop_processes([plant])
    return [("6", f"+3 V and -3 V at 1 kHz from two processes (sent {'/'.join(sent)}); {len(two)} periodic "
             f"records with 2 sources",
             f"effort sign flips {flips} over the {effort.size} samples stamped while two were seen; "
             f"commands:foreign_source {foreign:.0f}; applied input while two exist {applied} V")]


def case_7(ctx: Ctx) -> list[Row]:
    load0 = os.getloadavg()
    done = run([sys.executable, str(REPO / "bench" / "command_flood.py"), "--domain-id", str(ctx.domain),
                "--rounds", "3", "--phase-s", "4"], timeout=300)
    meds = {m.group(1).strip(): m.group(2) for m in
            re.finditer(r"median (quiet|flood valid|flood NaN)\s+(.*)", done.stdout)}
    if len(meds) < 3:
        return [("7", f"command_flood.py exit {done.returncode}", one_line(done.stdout + done.stderr))]
    sent = re.findall(r"(\d+) msg/s sent", done.stdout)
    return [("7", f"20 kHz flood (sent {', '.join(sent)} msg/s), load {load0[0]:.2f} before, "
             f"{os.getloadavg()[0]:.2f} after",
             f"quiet {meds['quiet']}; valid {meds['flood valid']}; NaN {meds['flood NaN']}")]


def case_8(ctx: Ctx) -> list[Row]:
    from std_msgs.msg import Float64MultiArray

    from smc_control.runtime import results
    from smc_control.runtime.experiment import Experiment
    from smc_control.runtime.processes import stop_processes
    from smc_control.runtime.spec import ExperimentSpec
    from smc_msgs_py import qos, topics
    from smc_msgs_py.conversions import make_command_msg, set_float_data
    from smc_msgs_py.layouts import DIAGNOSTIC_EVENTS

    d = ctx.dir("case8")
    spec = ExperimentSpec(bag=d / "bag", run_dir=d / "run", duration_s=3.0, domain_id=ctx.domain,
                          start_delay_s=0.5, params={"plant": {"command_timeout_s": "0.05"}})
    with Experiment(spec) as exp:
        exp.wait_for_origin()
        exp.wait_until(0.5)
        lo = time.time_ns()
        t0 = time.monotonic()
        (ok, reason), = exp.set_parameters("controller", {"law": "x" * 10_000_000})
        spent = time.monotonic() - t0
        hi = time.time_ns()
        law = exp.get_parameters("controller", ["law"])["law"]
        exp.wait_until(1.5)
    diag = results.diagnostics(spec.bag)
    stamp = np.round(diag["stamp_s"][:, 0] * 1e9).astype(np.int64)
    trips = stamp[diag["event"][:, 0] == DIAGNOSTIC_EVENTS["watchdog_tripped"]]
    near = int(np.count_nonzero((trips >= lo - 50_000_000) & (trips <= hi + 200_000_000)))
    rows: list[Row] = [("8", f"10 MB string for the controller's law ({'accepted' if ok else 'refused'} in "
                        f"{spent * 1e3:.0f} ms round trip; law now {law!r})",
                        f"reason of {len(reason)} characters; watchdog trips (50 ms timeout) near the call: {near}")]
    plant = _plant(ctx, d / "plant", "command_timeout_s:=1.0")
    watch = Watch(ctx)
    try:
        pub = watch.mon.node.create_publisher(Float64MultiArray, topics.CONTROLLER_COMMANDS, qos.PUBLISH)
        if not watch.until(lambda: bool(watch.states and watch.faults and pub.get_subscription_count()), 90.0):
            return [*rows, ("8", "the plant did not come up", plant.log_tail(3))]
        watch.mon.spin(0.5)
        msgs: list[tuple[str, Any]] = []
        for n in (10**4, 10**6):
            m = Float64MultiArray()
            set_float_data(m, [6.0] * n)
            msgs.append((f"{n}-element command", m))
        shifted = make_command_msg("voltage", 1)
        set_float_data(shifted, [6.0])
        shifted.layout.data_offset = 7
        strided = make_command_msg("voltage", 1)
        set_float_data(strided, [6.0])
        strided.layout.dim[0].stride = 999
        msgs += [("data_offset=7", shifted), ("stride=999", strided)]
        # an 8 MB command never arrives whole: it is the gap in the sequence numbers (commands_superseded) that the
        # next command read shows, here in the data_offset phase (the 80 kB ones first: the plant counts gaps from
        # the first command it reads)
        keys = ("commands:wrong_length", "commands:layout", "commands_superseded")
        for what, m in msgs:
            before = {**watch.last(watch.faults), **watch.last(watch.diags)}
            for _ in range(3):
                pub.publish(m)
                watch.mon.spin(0.2)
            watch.mon.spin(1.2)  # the counts come with the periodic records
            diag_now = watch.last(watch.diags)
            after = {**watch.last(watch.faults), **diag_now}
            counted = ", ".join(f"{k} +{after.get(k, 0.0) - before.get(k, 0.0):.0f}" for k in keys)
            rows.append(("8", f"{what}, sent 3 times",
                         f"{counted}; commands_accepted {diag_now.get('commands_accepted', 0):.0f}; "
                         f"valve max {max(s.position[0] for s in watch.states):.4f} rad"))
    finally:
        watch.close()
        stop_processes([plant])
    return rows


@contextmanager
def tmpfs(where: Path, options: str) -> Iterator[Path | None]:
    """A small tmpfs at ``where`` (None where mounting is not permitted)."""
    where.mkdir(parents=True, exist_ok=True)
    done = run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)])
    if done.returncode != 0:
        yield None
        return
    try:
        yield where
    finally:
        run(["umount", "-l", str(where)])


def case_9(ctx: Ctx) -> list[Row]:
    from smc_control import bags
    from smc_msgs_py import topics

    d = ctx.dir("case9")
    with tmpfs(d / "small", "size=2m") as small:
        if small is None:
            return [("9", "cannot mount a tmpfs here (not root?)",
                     "not run: use tests/test_supervision.py::test_a_full_disk_stops_recording... -s")]
        bag = small / "bag"
        done = run(smc_run_cmd(ctx, bag, 20.0, "--run-dir", str(d / "run")), timeout=240)
        out = done.stdout + done.stderr
        lines = [ln for ln in out.splitlines() if "No space left" in ln]
        trace = "traceback" if "Traceback" in out else "no traceback"
        meta = (bag / "metadata.yaml").exists()
        run(["mount", "-o", "remount,size=3m", str(small)])
        rep = run([*SMC, "bag", "repair", str(bag)])
        counts = {t: s.count for t, s in bags.list_topics(bag).items()} if rep.returncode == 0 else {}
        total = sum(counts.values())
        return [("9", f"smc run --bag on a 2 MB tmpfs: exit {done.returncode}, {len(lines)} 'No space' line(s), "
                 f"{trace}, metadata.yaml {'present' if meta else 'absent'}; the line: "
                 f"{lines[0][:220] if lines else one_line(out)}",
                 f"smc bag repair (after remount 3 MB) exit {rep.returncode}: {first_line(rep)}; "
                 f"{total} messages ({counts.get(topics.JOINT_STATES, 0)} joint_states); {_bag_state(bag)}")]


def case_10(ctx: Ctx) -> list[Row]:
    d = ctx.dir("case10")
    existing = d / "old"
    existing.mkdir()
    blocker = d / "a_file"
    blocker.write_text("not a folder")
    cases: list[tuple[str, Path]] = [("existing --bag", existing), ("--bag under a file", blocker / "bag")]
    rows: list[Row] = []
    with tmpfs(d / "ro", "ro,size=1m") as ro:
        if ro is not None:
            cases.append(("--bag on a read-only mount", ro / "bag"))
        for what, bag in cases:
            t0 = time.monotonic()
            done = run(smc_run_cmd(ctx, bag, 1.0))
            started = "nodes started" if "experiment running" in done.stdout else "no node started"
            rows.append(("10", f"{what} ({started}, {time.monotonic() - t0:.1f} s)",
                         f"exit {done.returncode}, {len(done.stderr.strip().splitlines())} line(s): "
                         f"{one_line(done.stderr)}"))
    return rows


def case_11(ctx: Ctx) -> list[Row]:
    from smc_control import bags
    from smc_msgs_py import topics

    d = ctx.dir("case11")
    src = ctx.plain_bag()
    rows: list[Row] = []
    trunc = d / "truncated"
    shutil.copytree(src, trunc)
    mcap = next(trunc.glob("*.mcap"))
    size = mcap.stat().st_size
    with mcap.open("r+b") as f:
        f.truncate(size * 6 // 10)
    rep = run([*SMC, "bag", "repair", str(trunc)])
    rows.append(("11", f"smc bag repair on a bag cut to 60 % of {size} B, metadata.yaml kept",
                 f"exit {rep.returncode}: {first_line(rep)}; then {_bag_state(trunc)}"))
    garbage = d / "garbage"
    shutil.copytree(src, garbage)
    (garbage / "metadata.yaml").write_text("rosbag2_bagfile_information: [this is not\n")
    rep = run([*SMC, "bag", "repair", str(garbage)])
    rows.append(("11", "smc bag repair with a garbage metadata.yaml",
                 f"exit {rep.returncode}: {first_line(rep)}; then {_bag_state(garbage)}"))
    wrong = d / "wrong_counts"
    shutil.copytree(src, wrong)
    meta = wrong / "metadata.yaml"
    text = meta.read_text()
    n = bags.list_topics(wrong)[topics.JOINT_STATES].count  # its count is the first one of that value
    meta.write_text(text.replace(f"message_count: {n}\n", f"message_count: {n + 7}\n", 1))
    ana = run([*SMC, "analyze", str(wrong)], timeout=180)
    rows.append(("11", "smc analyze on a bag whose metadata says 7 messages more than its storage holds",
                 f"exit {ana.returncode}: {one_line(ana.stderr, 'warning')}"))
    return rows


def case_12(ctx: Ctx) -> list[Row]:
    from smc_control.runtime.processes import start_node, stop_processes

    d = ctx.dir("case12")
    rows: list[Row] = []
    files = {"broken YAML": "/plant:\n  ros__parameters: {rate_hz: [1, 2\n", "a missing file": None,
             "a section for /plnt": "/plnt:\n  ros__parameters: {rate_hz: 500.0}\n"}
    for k, (what, text) in enumerate(files.items()):
        path = d / f"p{k}.yaml"
        if text is not None:
            path.write_text(text)
        done = run(smc_run_cmd(ctx, d / f"bag{k}", 1.0, "--params-file", str(path)))
        rows.append(("12", f"smc run --params-file with {what}",
                     f"exit {done.returncode}, {len(done.stderr.strip().splitlines())} line(s): "
                     f"{one_line(done.stderr)}"))
    rec_dir = d / "recorder"
    rec = start_node("recorder", "smc_control.nodes.recorder_node", run_dir=rec_dir, domain_id=ctx.domain,
                     extra_args=["-p", f"bag_pth:={d / 'nowhere'}"])
    deadline = time.monotonic() + 90.0
    while rec.alive() and time.monotonic() < deadline and "ignoring parameter" not in rec.log_path.read_text():
        time.sleep(0.2)
    time.sleep(1.0)
    codes = stop_processes([rec])
    log = rec.log_path.read_text(errors="replace")
    written = sorted(p.name for p in rec_dir.iterdir() if p.name != "logs")
    rows.append(("12", f"recorder -p bag_pth:=... (exit {codes['recorder']} on SIGINT)",
                 f"{one_line(log, 'bag_pth')}; written in its folder: {written or 'nothing'}"))
    return rows


def _values(a: np.ndarray) -> list[float]:
    """The distinct values of ``a`` (rounded to mV), at most four."""
    return [float(v) for v in sorted(set(np.round(a, 3)))[:4]]


def case_13(ctx: Ctx) -> list[Row]:
    from smc_control.analysis.fault_report import read_fault_records
    from smc_control.fault_plan import parse_faults
    from smc_control.runtime import results
    from smc_control.runtime.experiment import Experiment
    from smc_control.runtime.monitor import _Monitor
    from smc_control.runtime.processes import start_node, stop_processes
    from smc_control.runtime.spec import NODE_MODULES, ExperimentSpec

    d = ctx.dir("case13")
    spec = ExperimentSpec(bag=d / "bag", run_dir=d / "run", duration_s=6.0, domain_id=ctx.domain,
                          start_delay_s=0.5, faults=tuple(parse_faults(["controller:kill@3"])))
    answers: dict[str, Any] = {}
    with Experiment(spec) as exp:
        exp.wait_for_origin()
        exp.wait_until(0.5)
        answers["law constant"] = exp.set_parameters("controller", {"law": "constant"})
        answers["constant.u 12"] = exp.set_parameters("controller", {"constant.u": 12.0})
        answers["command_timeout_s 60"] = exp.set_parameters("plant", {"command_timeout_s": 60.0})
        answers["command_timeout_s 1"] = exp.set_parameters("plant", {"command_timeout_s": 1.0})
        answers["output_limit 20"] = exp.set_parameters("controller", {"output_limit": 20.0})
        exp.wait_until(6.0)
    diag = results.diagnostics(spec.bag)
    kill_s = read_fault_records(spec.bag)[0]["wall_ns"] * 1e-9
    t = diag["stamp_s"][:, 0] - kill_s
    applied = diag["applied_input"][:, 0]
    before = applied[(t > -1.0) & (t < -0.1)]
    after = applied[t > 1.2]
    ana = run([*SMC, "analyze", str(spec.bag), "--json"], timeout=180)
    try:
        kill = json.loads(ana.stdout)["faults"][0]
        trip = f"trip {kill['watchdog_trip_s'] * 1e3:.0f} ms after the kill" if kill["watchdog_trip_s"] else "no trip"
    except (ValueError, KeyError, IndexError, TypeError):
        trip = f"analyze exit {ana.returncode}"

    def said(a: list[tuple[bool, str]]) -> str:
        return "accepted" if a[0][0] else f"refused: {a[0][1][:120]}"

    rows: list[Row] = [("13", f"{k} from another node on the domain", said(v)) for k, v in answers.items()]
    rows.append(("13", "then SIGKILL of the controller at t=3 s",
                 f"applied input in the second before the kill {_values(before)} V, {trip}, from 1.2 s after it "
                 f"{_values(after)} V"))
    procs = [start_node(name, NODE_MODULES[name], run_dir=d / "locked", domain_id=ctx.domain,
                        extra_args=["-p", "lock_safety:=true"]) for name in ("plant", "controller")]
    mon = _Monitor(ctx.domain)
    try:
        tries: dict[str, tuple[str, dict[str, Any]]] = {
                 "plant command_timeout_s 0.5": ("plant", {"command_timeout_s": 0.5}),
                 "controller law constant": ("controller", {"law": "constant"}),
                 "controller output_limit 3": ("controller", {"output_limit": 3.0}),
                 "controller lambda_per_s 40": ("controller", {"lambda_per_s": 40.0})}
        for what, (node, values) in tries.items():
            rows.append(("13", f"lock_safety:=true, then {what}",
                         said(mon.set_parameters(node, values, timeout_s=60.0))))
    finally:
        mon.close()
        stop_processes(procs)
    return rows


def case_14(ctx: Ctx) -> list[Row]:
    from smc_control import bags
    from smc_control.fault_plan import EXPERIMENT_TOPIC
    from smc_control.nodes.controller_node import MAX_DT_FACTOR

    rows: list[Row] = []
    for doc in ("docs/safety.md", "docs/runtime.md"):
        text = (REPO / doc).read_text()
        said = sorted(set(re.findall(r"MAX_DT_FACTOR`? ?=? ?\(?(\d+)", text)))
        periods = sorted(set(re.findall(r"(\d+) (?:nominal )?periods", text)))
        rows.append(("14", f"{doc}: the law's period bound",
                     f"MAX_DT_FACTOR said {said or 'nowhere'}, 'N periods' said {periods}; code {MAX_DT_FACTOR:g}"))
    bag = ctx.plain_bag()
    described = [json.loads(m.data) for _, m in bags.read_messages(bag, EXPERIMENT_TOPIC)]
    traj = described[0].get("trajectory") if described else None
    ana = run([*SMC, "analyze", str(bag), "--trajectory", "egr_step"], timeout=180)
    rows.append(("14", f"the bag records trajectory {traj!r}; smc analyze --trajectory egr_step",
                 f"exit {ana.returncode}: {one_line(ana.stderr)}"))
    return rows


def case_15(ctx: Ctx) -> list[Row]:
    """The controller's output_limit, read back from the bag's /controller/commands."""
    from smc_control import bags
    from smc_msgs_py import topics

    rows: list[Row] = []
    for law, extra, what in (
            ("constant", ["--param", "controller.constant.u=12"], "constant 12 V, output_limit 3 V at start-up"),
            ("super_twisting", [], "super-twisting on the benchmark, output_limit 3 V at start-up")):
        d = ctx.dir(f"15_{law}")
        done = run([*smc_run_cmd(ctx, d / "bag", 6.0, "--law", law, "--param", "controller.output_limit=3", *extra)],
                   timeout=240)
        try:
            u = bags.read_float_arrays(d / "bag", topics.CONTROLLER_COMMANDS).data[:, 0]
        except Exception as err:  # the row says why
            rows.append(("15", what, f"exit {done.returncode}; bag unreadable: {err}"))
            continue
        above = int(np.count_nonzero(np.abs(u) > 3.0))
        rows.append(("15", what, f"exit {done.returncode}; {u.size} commands, {u.min():.3f} to {u.max():.3f} V, "
                                 f"{above} above 3 V, {np.mean(np.abs(u) == 3.0) * 100:.1f} % at the bound"))
    return rows


def _neighbour_case(ctx: Ctx, number: str, case: str, what: str) -> list[Row]:
    """A 20 s default ``smc run`` beside one of bench/neighbours.py's neighbours (same minutes as a quiet run)."""
    import neighbours

    out = ctx.dir(f"{number}_{case}")
    rows: list[Row] = []
    for kind in ("quiet", case):
        r = neighbours.one_run(kind, 20.0, None, ctx.domain, out, separate=False, clean_shm=False)
        own = ", ".join(f"{k} {v:.0f}" if isinstance(v, float) else f"{k} {v}" for k, v in r.items()
                        if k.startswith(("sets", "tools", "neighbour")))
        fig = (f"exit {r['exit']}; {r['rate_hz']:.1f} Hz, {r['trips']} watchdog trips, longest period "
               f"{r['max_period_ms']:.1f} ms, {r['stale_pct']:.2f} % without a fresh command; load {r['load']}"
               if "error" not in r else f"exit {r['exit']}; {r['error']}")
        rows.append((number, f"{what if kind != 'quiet' else 'the same run without it'}" + (f" ({own})" if own else ""),
                     fig))
    return rows


def case_16(ctx: Ctx) -> list[Row]:
    return _neighbour_case(ctx, "16", "params", "parameter sets on the controller as fast as answered")


def case_17(ctx: Ctx) -> list[Row]:
    return _neighbour_case(ctx, "17", "killed", "a tool reading /joint_states joins and is killed every second, "
                                                "4 of 5 with SIGKILL")


def case_18(ctx: Ctx) -> list[Row]:
    return _neighbour_case(ctx, "18", "busy", "200 sets a second, 20 extra readers, malformed /joint_states at "
                                              "500 Hz")


NODE_MODULES = ("smc_plant_sim.nodes.plant_node", "smc_control.nodes.controller_node",
                "smc_plant_sim.nodes.reference_node", "smc_control.nodes.recorder_node",
                "smc_control.nodes.bench_node")


def case_34(ctx: Ctx) -> list[Row]:
    """A ``--params-file`` that does not exist, given to every node's module."""
    d = ctx.dir("case34")
    rows: list[Row] = []
    for module in NODE_MODULES:
        done = run([sys.executable, "-m", module, "--ros-args", "--params-file", "/nonexistent.yaml"], cwd=d)
        err = done.stderr.strip()
        rows.append(("34", f"{module.rpartition('.')[2]} --params-file /nonexistent.yaml",
                     f"exit {done.returncode}, {len(err.splitlines())} line(s), traceback: {'Traceback' in err}: "
                     f"{one_line(err)}"))
    return rows


def case_35(ctx: Ctx) -> list[Row]:
    """Compressed, standard bags: chunks zstd, ROS_DISTRO jazzy, split by the recorder's max_bag_duration_s;
    a split bag killed in its last file repaired whole."""
    from mcap.reader import make_reader

    from smc_control.commands.bag import storage_files

    d = ctx.dir("case35")
    bag = d / "bag"
    done = run([*SMC, "run", "--duration", "3", "--bag", str(bag), "--start-delay", "0.3", "--domain-id",
                str(ctx.domain), "--param", "recorder.max_bag_duration_s=1"], timeout=240)
    comps: set[str] = set()
    distros: set[str] = set()
    for f in storage_files(bag):
        with f.open("rb") as fh:
            reader = make_reader(fh)
            comps |= {c.compression for c in reader.get_summary().chunk_indexes}  # type: ignore[union-attr]
            distros |= {m.metadata.get("ROS_DISTRO", "") for m in reader.iter_metadata()}
    size_mb = sum(p.stat().st_size for p in bag.iterdir()) / 1e6
    rows: list[Row] = [("35", "smc run 3 s, --param recorder.max_bag_duration_s=1",
                        f"exit {done.returncode}; {len(storage_files(bag))} files, chunks {sorted(comps)}, "
                        f"ROS_DISTRO {sorted(distros)}, {size_mb:.2f} MB; {_bag_state(bag)}")]
    last = storage_files(bag)[-1]
    (bag / "metadata.yaml").unlink()
    with last.open("r+b") as f:
        f.truncate(last.stat().st_size * 6 // 10)
    rep = run([*SMC, "bag", "repair", str(bag)])
    rows.append(("35", f"that bag without metadata.yaml, its last file {last.name} cut to 60 %",
                 f"exit {rep.returncode}: {first_line(rep)}; then {_bag_state(bag)}"))
    return rows


def _imported(number: int, module: str, name: str) -> Callable[[Ctx], list[Row]]:
    """A case of one of the companion modules (``case_NAME(domain, out)``), numbered in this table."""

    def case(ctx: Ctx) -> list[Row]:
        got = getattr(__import__(module), name)(ctx.domain, ctx.dir(f"{number}_{name}"))
        return [(f"{number}: {c}", w, f) for c, w, f in got]

    return case


CASES: dict[int, Callable[[Ctx], list[Row]]] = {
    1: case_1, 2: case_2, 3: case_3, 4: case_4, 5: case_5, 6: case_6, 7: case_7, 8: case_8, 9: case_9,
    10: case_10, 11: case_11, 12: case_12, 13: case_13, 14: case_14, 15: case_15, 16: case_16, 17: case_17,
    18: case_18, 34: case_34, 35: case_35}
for _n, (_module, _name) in enumerate((
        ("fault_cases_lockstep", "case_foreign_joint_states"), ("fault_cases_lockstep", "case_foreign_clock_0_1"),
        ("fault_cases_lockstep", "case_foreign_clock_4e9"), ("fault_cases_lockstep", "case_big_joint_state"),
        ("fault_cases_offline", "case_campaign_1e9"), ("fault_cases_offline", "case_grid_too_large"),
        ("fault_cases_offline", "case_objective_div0"), ("fault_cases_offline", "case_worker_killed"),
        ("fault_cases_offline", "case_scheduler_killed"), ("big_joint_state_loop", "case_big_joint_state_loop"),
        ("fault_cases_records", "case_budget_reached"), ("fault_cases_records", "case_foreign_flood"),
        ("fault_cases_records", "case_readback_memory"), ("private_apis", "case_private_apis"),
        ("fault_cases_offline", "case_param_names")), start=19):
    CASES[_n] = _imported(_n, _module, _name)
for _n, (_module, _name) in enumerate((
        ("record_names_case", "case_foreign_record"), ("plugin_faults", "case_bad_plugins")), start=36):
    CASES[_n] = _imported(_n, _module, _name)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "141")))
    p.add_argument("--only", default="", help="comma-separated case numbers (default: all)")
    p.add_argument("--out", type=Path, default=None, help="folder for the runs and table.md (default: a temp dir)")
    a = p.parse_args()
    os.environ["ROS_DOMAIN_ID"] = str(a.domain_id)
    apply_defaults()
    chosen = [int(x) for x in a.only.split(",") if x.strip()] or sorted(CASES)
    unknown = [c for c in chosen if c not in CASES]
    if unknown:
        print(f"fault_cases: no case {unknown}; cases are 1 to {max(CASES)}", file=sys.stderr)
        return 2
    out = (a.out or Path(tempfile.mkdtemp(prefix="fault_cases_"))).resolve()
    out.mkdir(parents=True, exist_ok=True)
    ctx = Ctx(a.domain_id, out)
    t0 = time.monotonic()
    load0 = os.getloadavg()
    rows: list[Row] = []
    for c in chosen:
        tc = time.monotonic()
        try:
            got = CASES[c](ctx)
        except Exception as err:  # a case that cannot run is a row too, not the end of the table
            got = [(str(c), "the case failed to run", f"{type(err).__name__}: {str(err)[:300]}")]
        rows += got
        print(f"case {c}: {time.monotonic() - tc:.0f} s", file=sys.stderr, flush=True)
    from smc_control.runtime.processes import clean_dead_dds_segments

    clean_dead_dds_segments()

    def cell(s: str) -> str:
        return s.replace("|", "\\|").replace("\n", " ")

    table = ["| case | what happened | figure |", "|---|---|---|",
             *(f"| {c} | {cell(w)} | {cell(f)} |" for c, w, f in rows)]
    text = "\n".join(table)
    (out / "table.md").write_text(text + "\n")
    print(text)
    print(f"\n{len(chosen)} cases in {time.monotonic() - t0:.0f} s wall; domain {a.domain_id}; load average before "
          f"{load0}, after {os.getloadavg()}; runs in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
