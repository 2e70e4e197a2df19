"""``smc report --out DIR [--quick | --duration-scale X] [--ros] [--only KEY...]``.

Runs the seed experiments (:data:`smc_control.analysis.experiments.EXPERIMENTS`) and writes
``DIR/report.md`` (tables, the paper's figure beside this project's, one line on every
difference), the figures (PNG) and ``DIR/report.json`` (every run's metrics and every
claim's verdict).

Offline by default: the simulator, and the batch simulator for runs that differ only in
values. ``--ros`` runs every scenario through the nodes with ``smc run`` (one bag per run,
under ``DIR/bags``) and analyses the bags (:func:`smc_control.analysis.align.load_run`), so
the same tables come from the recorded loop. ``--quick`` shortens every run to a quarter of
its trajectory (the test suite's set-up); ``--duration-scale`` sets that fraction.

A progress bar goes to stderr, a summary line to stdout at the end. Exit codes: 0 every run
done, 1 some run failed (the report says which, the rest is written), 2 command line refused.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from smc_control.analysis.claims import (
    Experiment,
    Group,
    Sweep,
    cause_scenario,
    judge_claim,
    scenario_command,
    sweep_scenario,
)
from smc_control.analysis.experiments import EXPERIMENTS
from smc_control.analysis.plots import Trace, batch_member, plot_runs
from smc_control.analysis.report_writer import ExperimentOutcome, RunOutcome, claim_counts, write_report
from smc_control.commands.util import ArgumentParser, UsageError
from smc_control.executor import Progress
from smc_control.simulator import Scenario, SimResult, run

__all__ = ["QUICK_SCALE", "build_parser", "main", "run_experiment"]

QUICK_SCALE = 0.25
ROS_TIMEOUT_PAD_S = 60.0


def build_parser(prog: str = "smc report") -> argparse.ArgumentParser:
    p = ArgumentParser(prog=prog, description="Run the seed papers' experiments and write a reproduction report.")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for report.md, report.json and figures")
    p.add_argument("--quick", action="store_true", help=f"shortened runs ({QUICK_SCALE:g} of each trajectory)")
    p.add_argument("--duration-scale", type=float, default=None, metavar="X",
                   help="run X times each trajectory's length (0 < X <= 1)")
    p.add_argument("--ros", action="store_true", help="run through the ROS 2 nodes (smc run) and analyse the bags")
    p.add_argument("--only", nargs="+", metavar="KEY", default=None,
                   help=f"experiments to run: {', '.join(e.key for e in EXPERIMENTS)}")
    return p


# -- running -----------------------------------------------------------------------------------------------


def _duration(sc: Scenario, scale: float) -> float:
    from smc_control.simulator import make_trajectory
    from smc_plant_sim.registry import plant_class

    n_joints = len(plant_class(sc.plant).controlled_joints)
    traj = make_trajectory(sc.trajectory, sc.trajectory_params, n_joints=n_joints)
    return float(traj.duration_s) * scale


def _member(base: Scenario, values: Mapping[str, tuple[float, ...]], b: int) -> Scenario:
    """Scenario ``b`` of a group as a scenario of its own (its ``NODE.NAME`` values set one by one)."""
    from smc_control.parameters import with_values

    return with_values(base, {name: vals[b] for name, vals in values.items()})


def _metrics(result: SimResult) -> dict[str, Any]:
    m = result.metrics()
    m.pop("segments", None)
    return m


def _run_offline(group: Group, duration_s: float, notes: list[str]) -> list[tuple[SimResult | None, str | None]]:
    base = replace(group.base, duration_s=duration_s)
    if not group.values:
        return [(run(base), None)]
    from smc_control.batch import run_batch

    try:
        result, _ = run_batch(base, {k: np.asarray(v, dtype=float) for k, v in group.values.items()})
        return [(batch_member(result, b), None) for b in range(len(group.labels))]
    except Exception as err:  # a law or plant that does not take arrays: one by one, and say so
        notes.append(f"{', '.join(group.labels)}: the batch was refused ({err}); run one by one")
    out: list[tuple[SimResult | None, str | None]] = []
    for b in range(len(group.labels)):
        try:
            out.append((run(_member(base, group.values, b)), None))
        except Exception as err:
            out.append((None, f"{type(err).__name__}: {err}"))
    return out


def ros_command(sc: Scenario, bag: Path) -> list[str]:
    """The ``smc run`` command line of a scenario, recording to ``bag``, in lockstep (the plant advances one period
    per answered sample, so the figures do not depend on the machine's load: docs/timing.md) and without the
    nodes' pre-roll (``--start-delay 0``: the law starts at the origin from the plant's initial state, as offline;
    a pre-roll is ``smc sim --pre-roll``'s loop, and it changes a run: docs/results.md)."""
    cmd = [sys.executable, "-m", "smc_control.cli", "run", "--plant", sc.plant, "--law", sc.law,
           "--trajectory", sc.trajectory, "--bag", str(bag), "--lockstep", "--start-delay", "0"]
    if sc.duration_s is not None:
        cmd += ["--duration", f"{sc.duration_s:g}"]
    surface = sc.config.get("surface")
    if surface:
        cmd += ["--surface", str(surface)]
    from smc_control.parameters import scenario_values

    for key, value in scenario_values(sc).items():
        if key != "controller.surface":
            cmd += ["--param", f"{key}={value}"]
    return cmd


def _run_ros(group: Group, duration_s: float, bag_dir: Path, notes: list[str]) -> list[tuple[SimResult | None,
                                                                                               str | None]]:
    from smc_control.analysis.align import load_run

    out: list[tuple[SimResult | None, str | None]] = []
    base = replace(group.base, duration_s=duration_s)
    for b, label in enumerate(group.labels):
        sc = _member(base, group.values, b) if group.values else base
        bag = bag_dir / "".join(c if c.isalnum() else "_" for c in label)
        k = 1
        while bag.exists():
            k += 1
            bag = bag.with_name(f"{bag.name}_{k}")
        try:
            proc = subprocess.run(ros_command(sc, bag), capture_output=True, text=True,
                                  timeout=duration_s + ROS_TIMEOUT_PAD_S, check=False)
            if proc.returncode != 0:
                tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
                out.append((None, f"smc run exited with {proc.returncode}: {tail[0]}"))
                continue
            loaded = load_run(bag, t_max_s=duration_s)
            out.extend([(loaded.result, None)])
            notes.extend(f"{label}: {n}" for n in loaded.notes)
        except Exception as err:
            out.append((None, f"{type(err).__name__}: {err}"))
    return out


def run_experiment(exp: Experiment, *, scale: float = 1.0, ros: bool = False, out_dir: Path | None = None,
                   progress: Progress | None = None) -> ExperimentOutcome:
    """Run every group of ``exp``, draw its figures into ``out_dir`` and check its claims."""
    outcome = ExperimentOutcome(exp)
    for group in exp.groups:
        try:
            duration = _duration(group.base, scale)
            offline = _run_offline(group, duration, outcome.notes)
            if ros:
                bag_dir = (out_dir or Path(".")) / "bags" / exp.key
                bag_dir.mkdir(parents=True, exist_ok=True)
                results = _run_ros(group, duration, bag_dir, outcome.notes)
            else:
                results = offline
        except Exception as err:  # a name the registry refuses, a law not built yet, ...
            duration = float("nan")
            results = offline = [(None, f"{type(err).__name__}: {err}")] * len(group.labels)
        for b, (label, (res, error)) in enumerate(zip(group.labels, results, strict=True)):
            sc = _member(group.base, group.values, b) if group.values else group.base
            metrics = _metrics(res) if res is not None else {}
            off = offline[b][0]
            outcome.runs[label] = RunOutcome(label, res, metrics, group.surface or sc.config.get("surface"), sc,
                                             duration, error,
                                             offline=(_metrics(off) if off is not None else {}) if ros else None)
        if progress is not None:
            progress.advance(len(group.labels), f"{exp.key}: {', '.join(group.labels)}")
    if out_dir is not None:
        for fig in exp.figures:
            traces = [Trace(lab, r.result, r.surface) for lab in fig.runs
                      if (r := outcome.runs.get(lab)) is not None and r.result is not None]
            if not traces:
                outcome.notes.append(f"{fig.file}: no run to draw")
                continue
            plot_runs(traces, out_dir / fig.file, title=f"{fig.title} (this project; paper: {fig.paper_figure})")
            outcome.figures.append((fig.file, fig.title, fig.paper_figure))
    metrics = {lab: r.metrics for lab, r in outcome.runs.items()}
    swept: dict[Sweep, list[dict[str, Any] | None]] = {}
    for claim in exp.claims:
        judged = judge_claim(claim, metrics)
        entry = {"text": claim.text, "paper": claim.paper, "why": claim.why, "metric": claim.metric,
                 "runs": list(claim.runs), **judged}
        if ros:
            entry["offline"] = judge_claim(claim, {lab: r.offline or {} for lab, r in outcome.runs.items()})
        if claim.sweep is not None and not ros:  # also when the readings disagree: the sweep shows where they meet
            if claim.sweep not in swept:
                swept[claim.sweep] = _run_sweep(outcome.runs[claim.sweep.run], claim.sweep, outcome.notes)
            entry.update(_judge_sweep(claim, metrics, swept[claim.sweep]))
        if claim.cause is not None and not ros:
            entry["cause"] = _run_cause(claim, outcome.runs[claim.cause.run], metrics, outcome.notes)
        outcome.claims.append(entry)
    return outcome


def _run_sweep(base: RunOutcome, sweep: Sweep, notes: list[str]) -> list[dict[str, Any] | None]:
    """The metrics of ``base``'s run at every scale of ``sweep`` (None where a run failed)."""
    out: list[dict[str, Any] | None] = []
    for scale in sweep.scales:
        try:
            sc = sweep_scenario(replace(base.scenario, duration_s=base.duration_s), sweep, scale)
            out.append(_metrics(run(sc)))
        except Exception as err:
            notes.append(f"{sweep.what} x{scale:g} on {sweep.run}: {type(err).__name__}: {err}")
            out.append(None)
    return out


def _run_cause(claim: Any, base: RunOutcome, metrics: Mapping[str, Mapping[str, Any]],
               notes: list[str]) -> dict[str, Any]:
    """The claim judged on its cause's run (``base`` with the cause's changes)."""
    cause = claim.cause
    sc = cause_scenario(replace(base.scenario, duration_s=base.duration_s), cause)
    out: dict[str, Any] = {"what": cause.what, "run": cause.run, "command": scenario_command(sc, base.duration_s)}
    try:
        judged = judge_claim(claim, {**metrics, cause.run: _metrics(run(sc))})
    except Exception as err:
        notes.append(f"{cause.what} on {cause.run}: {type(err).__name__}: {err}")
        return {**out, "ours": "-", "agrees": None}
    return {**out, "ours": judged["ours"], "agrees": judged["agrees"]}


def _judge_sweep(claim: Any, metrics: Mapping[str, Mapping[str, Any]],
                 swept: Sequence[Mapping[str, Any] | None]) -> dict[str, Any]:
    """The claim judged at every scale of its sweep; not determinable when the verdict changes along it."""
    sweep = claim.sweep
    rows = []
    for scale, m in zip(sweep.scales, swept, strict=True):
        if m is None:
            rows.append({"scale": scale, "ours": "-", "agrees": None})
            continue
        judged = judge_claim(claim, {**metrics, sweep.run: m})
        rows.append({"scale": scale, "ours": judged["ours"], "agrees": judged["agrees"],
                     "determinable": judged["determinable"]})
    verdicts = {r["agrees"] for r in rows if r["agrees"] is not None}
    if len(verdicts) > 1:
        return {"agrees": None, "determinable": False, "sweep": rows, "sweep_what": sweep.what, "sweep_run": sweep.run,
                "verdict": f"the verdict changes with the {sweep.what} (gains the paper does not give), see the "
                           "sweep below"}
    return {"sweep": rows, "sweep_what": sweep.what, "sweep_run": sweep.run}



def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        ns = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
        scale = ns.duration_scale if ns.duration_scale is not None else (QUICK_SCALE if ns.quick else 1.0)
        if not 0.0 < scale <= 1.0:
            raise UsageError(f"--duration-scale {scale:g}: accepted 0 < X <= 1")
        if ns.quick and ns.duration_scale is not None:
            raise UsageError("--quick and --duration-scale: give one of them")
        known = {e.key: e for e in EXPERIMENTS}
        if ns.only:
            unknown = [k for k in ns.only if k not in known]
            if unknown:
                raise UsageError(f"--only {', '.join(unknown)}: accepted {', '.join(known)}")
        chosen = [e for e in EXPERIMENTS if not ns.only or e.key in ns.only]
    except UsageError as err:
        print(f"smc report: {err}", file=sys.stderr)
        return 2
    out_dir = Path(ns.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    progress = Progress(sum(len(e.labels) for e in chosen), "report")
    outcomes = [run_experiment(e, scale=scale, ros=ns.ros, out_dir=out_dir, progress=progress) for e in chosen]
    wall = progress.elapsed_s
    report = write_report(outcomes, out_dir, scale=scale, ros=ns.ros, wall_s=wall)
    counts = claim_counts(outcomes)
    failed = [f"{o.experiment.key}/{lab}" for o in outcomes for lab in o.failed]
    summary = (f"{len(outcomes)} experiments, {sum(len(o.runs) for o in outcomes)} runs "
               f"({len(failed)} failed), claims: {counts['agree']} agree, {counts['differ']} differ, "
               f"{counts['not_determinable']} not determinable, {counts['not_computed']} not computed; {wall:.1f} s")
    progress.stop(summary)
    for name in failed:
        print(f"smc report: run {name} failed", file=sys.stderr)
    print(f"wrote {report}: {summary}")
    return 1 if failed else 0
