"""Fault cases of the records: the bag's budget, a foreign flood of huge messages, the read-back's memory.

    python bench/fault_cases_records.py [--domain N] [--out DIR] [--long-bag BAG --long-duration S]
    python bench/fault_cases_records.py readback BAG DURATION_S     # smc run's read-back alone, peak RSS printed

Each ``case_NAME(domain, out)`` runs the real ``smc`` commands as a user would (``python -m smc_control.cli``) in
ROS domain ``domain``, writing under ``out``, and returns rows (case, what happened, figure) for the fault table;
``main()`` prints them as a markdown table. Peak memory is the ``ru_maxrss`` of the child processes
(``resource.getrusage(RUSAGE_CHILDREN)``), each measured by a process of its own.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

SMC = [sys.executable, "-m", "smc_control.cli"]
Row = tuple[str, str, str]

FLOODER = r'''
import sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

seconds, width, rate_hz = float(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
rclpy.init()
node = rclpy.create_node("foreign_flooder")
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
pub = node.create_publisher(JointState, "/joint_states", qos)
msg = JointState(name=[f"j{i}" for i in range(width)], position=[0.5] * width, velocity=[0.0] * width,
                 effort=[0.0] * width)
t_end = time.monotonic() + seconds
sent, period = 0, 1.0 / rate_hz
next_t = time.monotonic()
while time.monotonic() < t_end:
    pub.publish(msg)
    sent += 1
    next_t += period
    delay = next_t - time.monotonic()
    if delay > 0:
        time.sleep(delay)
print(sent, flush=True)
node.destroy_node()
rclpy.try_shutdown()
'''

MEASURE = r'''
import resource, subprocess, sys
done = subprocess.run(sys.argv[1:], capture_output=True, text=True)
sys.stderr.write(done.stdout[-4000:] + done.stderr[-4000:])
print(done.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
'''


def _env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    return env


def _bag_bytes(bag: Path) -> int:
    return sum(f.stat().st_size for f in bag.iterdir()) if bag.is_dir() else 0


def _peak(args: list[str], env: dict[str, str] | None = None) -> tuple[int, int, str]:
    """(exit code, peak RSS in kB, output tail) of ``args`` run by a process of its own."""
    done = subprocess.run([sys.executable, "-c", MEASURE, *args], capture_output=True, text=True, env=env)
    code, kb = (int(x) for x in done.stdout.split()[-2:])
    return code, kb, done.stderr


def case_budget_reached(domain: int, out: Path) -> list[Row]:
    """`smc run` of 10 s with a 2 MB budget: where it stops, what it says, the bag it leaves."""
    from smc_control.bags import check_bag, read_recorder_faults

    budget = 2_000_000
    bag = out / "budget_bag"
    done = subprocess.run([*SMC, "run", "--duration", "10", "--bag", str(bag), "--domain-id", str(domain),
                           "--param", f"recorder.max_bag_bytes={budget}"], env=_env(domain), capture_output=True,
                          text=True, timeout=300)
    text = done.stdout + done.stderr
    named = [line for line in text.splitlines() if "max_bag_bytes" in line]
    report = check_bag(bag)
    repair = subprocess.run([*SMC, "bag", "repair", str(bag)], capture_output=True, text=True, timeout=120)
    stops = [r for r in read_recorder_faults(bag) if r.get("fault") == "bag_budget_reached"] if report.ok else []
    record = json.dumps(stops[0], sort_keys=True)[:200] if stops else "none"
    size = _bag_bytes(bag)
    return [
        ("budget reached (`--param recorder.max_bag_bytes=2000000`, 10 s run)",
         f"exit {done.returncode}; {len(named)} line names the budget: `{named[0] if named else ''}`",
         f"exit {done.returncode}"),
        ("budget reached: the bag", f"check_bag {'whole' if report.ok else 'NOT whole'} "
         f"({report.message_count} messages over {report.duration_s:.2f} s); `smc bag repair`: "
         f"{repair.stdout.strip().splitlines()[-1] if repair.stdout.strip() else repair.stderr.strip()}",
         f"files {size} B = {100.0 * size / budget:.2f} % of the budget"),
        ("budget reached: the record", f"/recorder/faults: {record}",
         f"bag_bytes {stops[0]['bag_bytes'] if stops else '-'}"),
    ]


def case_foreign_flood(domain: int, out: Path) -> list[Row]:
    """A default 10 s `smc run` with a foreign 10^5-joint JointState publisher on /joint_states at up to 2 kHz
    for 6 s of it: the bytes the recorder wrote, the refusals it counted."""
    from smc_control.bags import check_bag, read_recorder_faults

    bag = out / "flood_bag"
    script = out / "flooder.py"
    script.write_text(FLOODER)
    env = _env(domain)
    run = subprocess.Popen([*SMC, "run", "--duration", "10", "--bag", str(bag), "--domain-id", str(domain)],
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 120
    while not bag.exists() and time.monotonic() < deadline and run.poll() is None:
        time.sleep(0.2)
    time.sleep(3.0)
    flood = subprocess.run([sys.executable, str(script), "6", "100000", "2000"], env=env, capture_output=True,
                           text=True, timeout=120)
    sent = int(flood.stdout.split()[-1]) if flood.returncode == 0 and flood.stdout.split() else -1
    log, _ = run.communicate(timeout=300)
    report = check_bag(bag)
    refused = [r for r in read_recorder_faults(bag) if r.get("fault") == "message_oversized"] if report.ok else []
    size = _bag_bytes(bag)
    counted = sum(int(r.get("refused", 0)) for r in refused)
    lines = [line for line in log.splitlines() if "oversized" in line or "run failed" in line]
    return [
        ("foreign flood: 10^5-joint JointState (3.4 MB) on /joint_states, 6 s at up to 2 kHz",
         f"{sent} published; smc run exit {run.returncode}; bag {'whole' if report.ok else 'NOT whole'}; "
         f"{'; '.join(lines)[:300]}", f"bag {size / 1e6:.1f} MB for a 10 s run"),
        ("foreign flood: refusals", f"/recorder/faults: {json.dumps(refused, sort_keys=True)[:300]}",
         f"{counted} refused of {sent} sent"),
    ]


def readback(bag: Path, duration_s: float) -> None:
    """What `smc run` reads once the nodes are stopped (run_cmd._finish): the bag held open, checked, the plant's
    timing, the metrics. Prints the metrics as JSON."""
    from smc_control import bags
    from smc_control.analysis.align import load_run
    from smc_control.json_safe import json_safe
    from smc_control.runtime import results
    from smc_msgs_py.memory import return_freed_memory

    return_freed_memory()  # as the smc command's process does (smc_control.cli.main)

    with bags.held_open(bag):
        report = bags.check_bag(bag, ["/joint_states", "/controller/state"])
        origin = None
        timing = results.plant_timing(bag, (0.0, duration_s), origin)
        metrics = load_run(bag, t_max_s=duration_s).metrics()
        metrics.pop("segments", None)
    print(json.dumps(json_safe({"ok": report.ok, "timing": timing.__dict__, "metrics": metrics}), sort_keys=True))


def case_readback_memory(domain: int, out: Path, bag: Path | None = None, duration_s: float = 60.0) -> list[Row]:
    """Peak RSS of `smc analyze --json` and of smc run's read-back on a long bag (``bag``; else a 60 s run made
    here)."""
    if bag is None:
        bag = out / "long_bag"
        subprocess.run([*SMC, "run", "--duration", str(duration_s), "--bag", str(bag), "--domain-id", str(domain)],
                       env=_env(domain), capture_output=True, text=True, timeout=duration_s + 300)
    size = _bag_bytes(bag)
    code_a, kb_a, _ = _peak([*SMC, "analyze", str(bag), "--json"])
    code_r, kb_r, _ = _peak([sys.executable, __file__, "readback", str(bag), str(duration_s)])
    return [
        (f"read-back of a {duration_s:g} s bag ({size / 1e6:.0f} MB): `smc analyze --json`", f"exit {code_a}",
         f"peak RSS {kb_a / 1024:.0f} MiB"),
        (f"read-back of a {duration_s:g} s bag ({size / 1e6:.0f} MB): smc run's check, timing and metrics",
         f"exit {code_r}", f"peak RSS {kb_r / 1024:.0f} MiB"),
    ]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["readback"]:
        readback(Path(argv[1]), float(argv[2]))
        return 0
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0") or 0))
    p.add_argument("--out", type=Path, default=Path("runs") / f"fault_cases_records_{time.strftime('%H%M%S')}")
    p.add_argument("--long-bag", type=Path, default=None, help="a long bag to read back (default: a 60 s run)")
    p.add_argument("--long-duration", type=float, default=60.0, help="its duration (s)")
    p.add_argument("--only", default="", help="comma-separated case names (budget, flood, readback)")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    only = set(filter(None, args.only.split(",")))
    rows: list[Row] = []
    if not only or "budget" in only:
        rows += case_budget_reached(args.domain, args.out)
    if not only or "flood" in only:
        rows += case_foreign_flood(args.domain, args.out)
    if not only or "readback" in only:
        rows += case_readback_memory(args.domain, args.out, args.long_bag, args.long_duration)
    print("| case | what happened | figure |")
    print("|---|---|---|")
    for row in rows:
        print("| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
