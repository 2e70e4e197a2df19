"""``smc analyze BAG... [--json] [--csv DIR] [--plot FILE.png] [--trajectory NAME] [--duration S]``.

Reads each bag (:func:`smc_control.analysis.align.load_run`), computes the metrics of
``smc sim`` (same names, same code) per joint and per trajectory segment, and the loop's
timing; prints a table with one column per bag (a comparison when several are given), or
JSON: one object for one bag, a list for several. ``--csv DIR`` writes ``DIR/<bag>.csv``
per run (time first, strictly increasing); ``--plot`` overlays the runs in one figure.

A bag whose ``metadata.yaml`` disagrees with its storage (message counts, storage that does not
read to its end) is analysed from what its storage holds, with a warning per disagreement.

A run of ``smc run --fault`` also gets one line per fault (``faults`` in the JSON;
:mod:`smc_control.analysis.fault_report`): its time, the watchdog's trip latency, the time
until the plant was safe, and until the loop closed again.

Exit codes: 0 done, 1 a bag could not be read or lacks what the analysis needs (the
message names the bag and what is missing), 2 the command line was refused, or
contradicts a bag (``--trajectory`` other than the one it records).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from smc_control.analysis.align import BagRun, load_run
from smc_control.analysis.experiment_choice import MixedBagError
from smc_control.analysis.fault_report import fault_lines, fault_report
from smc_control.analysis.recorded_scenario import ScenarioMismatchError
from smc_control.analysis.timing import TimingError
from smc_control.bags import BagError, check_bag
from smc_control.commands.util import ArgumentParser, UsageError, format_cell
from smc_control.json_safe import json_safe
from smc_control.metrics import METRIC_KEYS
from smc_msgs_py.schema import ParameterError

__all__ = ["TABLE_KEYS", "TIMING_KEYS", "build_parser", "comparison_table", "main", "run_summary", "write_columns"]

TABLE_KEYS = (*METRIC_KEYS, "sim_s")
TIMING_KEYS = ("plant_rate_hz", "period_p50_ms", "period_p99_ms", "period_max_ms", "latency_p50_ms",
               "latency_p99_ms", "stale_command_fraction")


def build_parser(prog: str = "smc analyze") -> argparse.ArgumentParser:
    p = ArgumentParser(prog=prog, description="Metrics and loop timing of recorded runs (rosbag2, MCAP or sqlite3).")
    p.add_argument("bags", nargs="+", metavar="BAG", help="bag folder(s)")
    p.add_argument("--json", action="store_true", help="print JSON (one object per bag)")
    p.add_argument("--csv", metavar="DIR", help="write DIR/<bag>.csv per run: time-aligned columns, time first")
    p.add_argument("--plot", metavar="FILE.png", help="write a figure: position, error, command, sliding variable")
    p.add_argument("--trajectory", metavar="NAME", help="the trajectory, when the bag does not say (segments)")
    p.add_argument("--trajectory-param", action="append", default=[], metavar="NAME=VALUE",
                   help="a parameter of --trajectory (repeatable)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="analyse 0 <= t_s <= S only (as smc sim --duration S)")
    p.add_argument("--namespace", default=None, metavar="NS",
                   help="the bench to read when the bag holds several (topics /NS/joint_states, ...)")
    p.add_argument("--law", default=None, metavar="LAW",
                   help="when two controllers drove one plant: take the records of the one running LAW")
    p.add_argument("--origin", type=int, default=None, metavar="ORIGIN_NS",
                   help="when the bag holds experiments run one after another: take the one of this origin "
                        "(ns, as the refusal lists them)")
    p.add_argument("--keep-preroll", action="store_true", help="keep the samples before the origin (t_s < 0)")
    p.add_argument("--no-segments", action="store_true", help="leave per-segment metrics out of the JSON")
    return p


def run_summary(run: BagRun, *, segments: bool = True) -> dict[str, Any]:
    """Everything ``--json`` prints for one bag: metrics, timing, scenario names, notes."""
    m = run.metrics()
    if not segments:
        m.pop("segments", None)
    sc = run.scenario
    m.update({"bag": str(run.path), "plant": sc.get("plant"), "law": sc.get("law"),
              "trajectory": sc.get("trajectory"), "surface": sc.get("surface"),
              "command_unit": run.result.command_unit, "notes": list(run.notes),
              "faults": fault_report(run.path, sc, run.namespace, run.span_ns)})
    return json_safe(m)  # type: ignore[no-any-return]


def comparison_table(summaries: Sequence[Mapping[str, Any]], labels: Sequence[str]) -> str:
    """Metric names down, one column per run."""
    keys = [*TABLE_KEYS, *TIMING_KEYS]
    width = max(12, *(len(lab) for lab in labels))
    lines = [f"{'':<28}" + "".join(f" {lab:>{width}}" for lab in labels)]
    for key in keys:
        lines.append(f"{key:<28}" + "".join(f" {format_cell(s.get(key), 4):>{width}}" for s in summaries))
    topics = sorted({t for s in summaries for t in (s.get("messages") or {})})
    for topic in topics:
        counts = [(s.get("messages") or {}).get(topic) for s in summaries]
        lines.append(f"{'msgs ' + topic:<28}" + "".join(f" {format_cell(n, 4):>{width}}" for n in counts))
    return "\n".join(lines)


def _csv_value(v: float) -> str:
    return "" if not math.isfinite(v) else repr(float(v))


def write_columns(path: str | Path, columns: Mapping[str, Any]) -> None:
    """A CSV of equal-length columns; the first must be strictly increasing (PlotJuggler's time axis).

    Values are written in full precision (shortest round-trip form); NaN as an empty field.
    """
    names = list(columns)
    arrays = [np.asarray(columns[n], dtype=float) for n in names]
    if not arrays or np.any(np.diff(arrays[0]) <= 0.0):
        raise ValueError(f"CSV {path}: the first column ({names[0] if names else '-'}) must be strictly increasing")
    lines = [",".join(names)]
    lines.extend(",".join(_csv_value(v) for v in row) for row in zip(*(a.tolist() for a in arrays), strict=True))
    Path(path).write_text("\n".join(lines) + "\n")


def _csv_name(path: Path, used: set[str]) -> str:
    base = path.name or "run"
    name, k = base, 1
    while name in used:
        k += 1
        name = f"{base}_{k}"
    used.add(name)
    return name + ".csv"


def _storage_problems(bag: str) -> list[str]:
    """Where the bag's metadata and its storage disagree (counts, unreadable storage); nothing for a bag that does
    not open at all (loading it then says why)."""
    report = check_bag(bag)
    return list(report.problems) if report.topics else []


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        ns = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
        traj_params: dict[str, str] = {}
        for item in ns.trajectory_param:
            name, sep, value = item.partition("=")
            if not sep or not name:
                raise UsageError(f"--trajectory-param {item!r}: expected NAME=VALUE")
            traj_params[name] = value
        if ns.trajectory_param and not ns.trajectory:
            raise UsageError("--trajectory-param needs --trajectory")
        if ns.duration is not None and not ns.duration > 0.0:
            raise UsageError(f"--duration {ns.duration:g}: must be positive")
        if ns.plot and not str(ns.plot).lower().endswith(".png"):
            raise UsageError(f"--plot {ns.plot}: the figure is written as PNG; give a .png file name")
    except UsageError as err:
        print(f"smc analyze: {err}", file=sys.stderr)
        return 2
    runs: list[BagRun] = []
    progress = None
    if len(ns.bags) > 1:  # imported where used: one bag's analysis loads neither the simulator's kernels nor pyplot
        from smc_control.executor import Progress

        progress = Progress(len(ns.bags), "analyze")
    for bag in ns.bags:
        for problem in _storage_problems(bag):
            print(f"smc analyze: warning: {problem} (`smc bag repair {bag}` rebuilds the metadata from the storage)",
                  file=sys.stderr)
        try:
            runs.append(load_run(bag, trajectory=ns.trajectory, trajectory_params=traj_params,
                                 keep_preroll=ns.keep_preroll, t_max_s=ns.duration, namespace=ns.namespace,
                                 law=ns.law, origin=ns.origin))
        except (MixedBagError, ScenarioMismatchError) as err:
            print(f"smc analyze: {err}", file=sys.stderr)
            return 2
        except (BagError, TimingError, ParameterError) as err:
            print(f"smc analyze: {err}", file=sys.stderr)
            return 1
        if progress is not None:
            progress.advance(note=Path(bag).name)
    if progress is not None:
        progress.stop()
    summaries = [run_summary(r, segments=not ns.no_segments) for r in runs]
    for run in runs:
        for note in run.notes:
            print(f"smc analyze: {run.path.name}: {note}", file=sys.stderr)
    if ns.csv:
        out = Path(ns.csv)
        out.mkdir(parents=True, exist_ok=True)
        used: set[str] = set()
        for run in runs:
            write_columns(out / _csv_name(run.path, used), run.columns())
    if ns.plot:
        from smc_control.analysis.plots import Trace, plot_runs

        traces = [Trace(r.label, r.result, r.scenario.get("surface")) for r in runs]
        plot_runs(traces, ns.plot, title="recorded runs")
    if ns.json:
        print(json.dumps(summaries[0] if len(summaries) == 1 else summaries, indent=2, sort_keys=True))
    else:
        print(comparison_table(summaries, [r.label for r in runs]))
        for run, summary in zip(runs, summaries, strict=True):
            for line in fault_lines(summary["faults"]):
                print(f"{run.label}: {line}" if len(runs) > 1 else line)
    return 0
