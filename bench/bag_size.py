"""Bag size per simulated minute at 1 kHz with every topic, zstd-compressed (the recorder's default) against
uncompressed chunks in the same invocation, with the recorder's CPU and the loop's rate and stale share in each.

    .venv/bin/python bench/bag_size.py [--duration 20] [--rounds 1] [--composed] [--domain-id N] [--out DIR]
                                       [--vary compression|records] [--reverse]

``--vary records`` compares instead, both zstd, the records and the command written as published
(``recorder.record_types=wire``) against the named ``smc_msgs`` types (``named``, the default).

A benchmark, not a test: it prints figures and the machine's load average; nothing is asserted. Each round runs
the EGR benchmark (super-twisting on S2) through ``smc run``'s experiment for ``--duration`` s of experiment time
twice, ``recorder.chunk_compression=none`` then ``zstd``, the recorder recording every topic of the experiment:

* bag size: every file of the bag folder (storage files and ``metadata.yaml``), in MB (1e6 bytes) per minute of
  experiment time (the bag also holds the start-up and the pre-roll, so this slightly overstates it);
* the recorder's CPU: utime + stime of its process (``/proc/<pid>/stat``) between the origin and the end,
  divided by the wall time between them (1.0 = one core); with ``--composed`` (every node in one process) the
  whole process's, since the recorder has no process of its own there;
* the loop: the plant's rate from the ``/joint_states`` header stamps and the stale-command share (the plant's
  own count, as ``smc analyze`` gives it) over the experiment;
* every message kept: ``/joint_states`` recorded against the plant's published count (its ``steps`` counter
  between the first and last periodic diagnostics records).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from proc_stats import cpu_seconds

from smc_control import bags
from smc_control.analysis.align import load_run
from smc_control.commands.analyze import run_summary
from smc_control.runtime import results
from smc_control.runtime.experiment import COMPOSED_PROCESS, Experiment
from smc_control.runtime.spec import ExperimentSpec
from smc_msgs_py import topics
from smc_msgs_py.environment import apply_defaults

VARIANTS = {
    "compression": {"none": {"chunk_compression": "none"}, "zstd": {"chunk_compression": "zstd"}},
    "records": {"wire": {"record_types": "wire"}, "named": {"record_types": "named"}},
}
"""--vary -> the runs of a round: label -> recorder parameters."""


def one_run(label: str, recorder: dict[str, str], duration_s: float, out: Path, domain_id: int | None,
            composed: bool) -> dict[str, Any]:
    bag = out / f"bag_{label}_{time.monotonic_ns()}"
    spec = ExperimentSpec(duration_s=duration_s, bag=bag, domain_id=domain_id, composed=composed,
                          params={"recorder": recorder})
    with Experiment(spec) as exp:
        origin = exp.wait_for_origin()
        pid = exp.procs[COMPOSED_PROCESS if composed else topics.RECORDER_NODE].pid
        cpu0, wall0 = cpu_seconds(pid), time.monotonic()
        exp.wait_until(duration_s)
        cpu = (cpu_seconds(pid) - cpu0) / (time.monotonic() - wall0)
        exp.wait_until(duration_s + 0.05)
        exp.finish()
    size = sum(p.stat().st_size for p in bag.iterdir())
    js = bags.read_joint_states(bag, topics.JOINT_STATES)
    t_s = (js.t_stamp_ns - origin) * 1e-9
    stamps = js.t_stamp_ns[(t_s >= 0.0) & (t_s <= duration_s)]
    diag = results.diagnostics(bag)
    d_ns = np.round(diag["stamp_s"][:, 0] * 1e9).astype(np.int64)
    rows = np.nonzero((diag["event"][:, 0] == 0) & (d_ns >= origin))[0]
    a, b = rows[0], rows[-1]
    published = int(diag["steps"][b, 0] - diag["steps"][a, 0])
    recorded = int(np.count_nonzero((js.t_stamp_ns > d_ns[a]) & (js.t_stamp_ns <= d_ns[b])))
    summary = run_summary(load_run(bag), segments=False)
    return {"label": label, "mb_per_min": size / 1e6 / duration_s * 60.0, "bytes": size,
            "files": len(list(bag.glob("*.mcap"))), "cpu_cores": cpu,
            "rate_hz": (stamps.size - 1) / ((stamps[-1] - stamps[0]) * 1e-9),
            "stale": summary.get("stale_command_fraction"), "published": published, "recorded": recorded,
            "messages": sum(s.count for s in bags.list_topics(bag).values())}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=20.0, help="experiment time of each run (s)")
    p.add_argument("--rounds", type=int, default=1, help="rounds of (none, zstd)")
    p.add_argument("--composed", action="store_true", help="every node in one process (smc run's default form)")
    p.add_argument("--domain-id", type=int, default=None)
    p.add_argument("--out", type=Path, default=None, help="folder for the bags (default: a temporary one)")
    p.add_argument("--vary", choices=tuple(VARIANTS), default="compression",
                   help="compare chunk compressions (none, zstd) or record types (wire, named; zstd)")
    p.add_argument("--reverse", action="store_true", help="each round's runs in the other order")
    args = p.parse_args()
    apply_defaults()
    load_before = os.getloadavg()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        for _ in range(args.rounds):
            runs = list(VARIANTS[args.vary].items())
            for label, recorder in reversed(runs) if args.reverse else runs:
                rows.append(one_run(label, recorder, args.duration, out, args.domain_id, args.composed))
    form = "composed (whole process CPU)" if args.composed else "separate (recorder process CPU)"
    print(f"EGR benchmark, {args.duration:g} s of experiment time a run, {form}; "
          f"loadavg before {load_before[0]:.2f}, after {os.getloadavg()[0]:.2f}")
    print(f"{args.vary:<12}{'MB/min':>9}{'files':>6}{'CPU cores':>11}{'rate Hz':>10}{'stale %':>9}"
          f"{'js published':>14}{'recorded':>10}{'messages':>10}")
    for r in rows:
        stale = "-" if r["stale"] is None else f"{100.0 * r['stale']:.2f}"
        print(f"{r['label']:<12}{r['mb_per_min']:>9.2f}{r['files']:>6}{r['cpu_cores']:>11.3f}"
              f"{r['rate_hz']:>10.1f}{stale:>9}{r['published']:>14}{r['recorded']:>10}{r['messages']:>10}")
    first, second = VARIANTS[args.vary]
    by = {c: [r for r in rows if r["label"] == c] for c in (first, second)}
    ratio = np.mean([r["mb_per_min"] for r in by[first]]) / np.mean([r["mb_per_min"] for r in by[second]])
    print(f"{second} bag {ratio:.2f} x smaller than {first}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
