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
    Cause,
    Claim,
    Experiment,
    Group,
    Sweep,
    Value,
    cause_scenario,
    judge_claim,
    scenario_command,
    sweep_scenario,
)
from smc_control.analysis.experiments import EXPERIMENTS, LAYER_GRID, PBSMC_LAYER, SEA_X0_RAD
from smc_control.analysis.plots import Trace, batch_member, plot_runs
from smc_control.analysis.report_writer import ExperimentOutcome, RunOutcome, claim_counts, write_report
from smc_control.analysis.rule import classify, runs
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
    """A run's metrics without its per-segment list, with ``large_steps``: (large steps, of them settled in their
    hold), what clause 3.2 of the rule reads (:func:`smc_control.analysis.rule.runs`)."""
    m = result.metrics()
    large = [seg for seg in m.pop("segments", None) or () if seg.get("large")]
    m["large_steps"] = (len(large), sum(1 for seg in large if seg.get("settled")))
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
                   progress: Progress | None = None, judge: bool = True) -> ExperimentOutcome:
    """Run every group of ``exp``, draw its figures into ``out_dir`` and (``judge``) check its claims by the rule,
    with their sweeps and the runs of the papers' values."""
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
    if not judge:
        return outcome
    cache: dict[tuple[str, ...], dict[str, Any] | None] = {}
    outcome.values = _values(exp, outcome, cache)
    for claim in exp.claims:
        entry = _judge(claim, outcome, {lab: r.metrics for lab, r in outcome.runs.items()}, cache)
        if ros:
            entry["offline"] = _judge(claim, outcome, {lab: r.offline or {} for lab, r in outcome.runs.items()}, cache)
        outcome.claims.append(entry)
    if exp.key == "sea_case1":
        outcome.layer = layer_rule(scale, cache)
        if outcome.layer["pick"] != list(PBSMC_LAYER):
            outcome.notes.append(f"the layer rule picks {outcome.layer['pick']} on this run, the report's runs use "
                                 f"{list(PBSMC_LAYER)} (experiments.PBSMC_LAYER)")
    return outcome


def _rerun(key: tuple[str, ...], sc: Scenario, cache: dict[tuple[str, ...], dict[str, Any] | None],
           notes: list[str]) -> dict[str, Any] | None:
    """The metrics of ``sc`` (run once per ``key``; None when the run fails, with a note)."""
    if key not in cache:
        try:
            cache[key] = _metrics(run(sc))
        except Exception as err:
            notes.append(f"{' / '.join(key)}: {type(err).__name__}: {err}")
            cache[key] = None
    return cache[key]


def _swept(outcome: ExperimentOutcome, claim: Claim, sweep: Sweep, point: int,
           cache: dict[tuple[str, ...], dict[str, Any] | None]) -> dict[str, dict[str, Any]]:
    """The metrics of the claim's runs that ``sweep`` changes, at ``point`` (a failed run: no metrics)."""
    out: dict[str, dict[str, Any]] = {}
    for label in claim.runs:
        r = outcome.runs[label]
        if sweep.law is not None and r.scenario.law != sweep.law:
            continue
        sc = sweep_scenario(replace(r.scenario, duration_s=r.duration_s), sweep, point)
        out[label] = _rerun((outcome.experiment.key, label, sweep.what, sweep.labels[point]), sc, cache,
                            outcome.notes) or {}
    return out


def _shown(outcome: ExperimentOutcome, cause: Cause,
           cache: dict[tuple[str, ...], dict[str, Any] | None]) -> tuple[dict[str, Any] | None, Scenario]:
    r = outcome.runs[cause.run]
    sc = cause_scenario(replace(r.scenario, duration_s=r.duration_s), cause)
    return _rerun((outcome.experiment.key, cause.run, cause.what, repr(cause.changes)), sc, cache, outcome.notes), sc


def _values(exp: Experiment, outcome: ExperimentOutcome,
            cache: dict[tuple[str, ...], dict[str, Any] | None]) -> list[dict[str, Any]]:
    """Every value the experiment's claims depend on (clause 3), with the runs that show whether the paper's value
    runs: its own runs (3.1, the runs of its law) or the runs of the paper's value (3.2)."""
    seen: dict[str, Value] = {}
    for claim in exp.claims:
        for v in claim.values:
            seen.setdefault(v.name, v)
    out = []
    for v in seen.values():
        checks = []
        if v.origin == "3.1" and v.law is not None:
            for label, r in outcome.runs.items():
                if (label in v.checked_on if v.checked_on else r.scenario.law == v.law) and r.metrics:
                    ok, why = runs(r.metrics, r.scenario.plant, r.scenario.plant_params.get("param_set"))
                    checks.append({"run": label, "runs": ok, "why_not": why, "what": "the paper's value"})
        for cause in v.shown_by:
            if cause.run not in outcome.runs:  # shown in another experiment of the same paper
                continue
            m, sc = _shown(outcome, cause, cache)
            ok, why = runs(m or {}, sc.plant, sc.plant_params.get("param_set")) if m else (False, "the run failed")
            checks.append({"run": cause.run, "runs": ok, "why_not": why, "what": cause.what,
                           "command": scenario_command(sc, sc.duration_s), "metrics": m or {}})
        if v.origin == "3.2" and not checks:
            continue
        out.append({"name": v.name, "origin": v.origin, "paper": v.paper, "used": v.used, "checks": checks})
    return out


def check_values(outcomes: Sequence[ExperimentOutcome]) -> None:
    """Clause 3 on the runs of every experiment: a paper's value taken (3.1) must run in every run that takes it, a
    substituted one (3.2) must fail in at least one; a note on the first experiment that lists a value where not."""
    checks: dict[str, tuple[str, list[bool], ExperimentOutcome]] = {}
    for o in outcomes:
        for v in o.values:
            entry = checks.setdefault(v["name"], (v["origin"], [], o))
            entry[1].extend(c["runs"] for c in v["checks"])
    for name, (origin, ran, o) in checks.items():
        if ran and (not all(ran) if origin == "3.1" else all(ran)):
            o.notes.append(f"{name}: the runs do not bear out clause {origin} of the rule (its values table)")


def _judge(claim: Claim, outcome: ExperimentOutcome, metrics: Mapping[str, Mapping[str, Any]],
           cache: dict[tuple[str, ...], dict[str, Any] | None]) -> dict[str, Any]:
    """A claim by the rule: judged at the runs the rule fixes, along the sweeps of its values, at the runs of the
    paper's values that do not run, and its verdict with the clause (:func:`smc_control.analysis.rule.classify`)."""
    judged = judge_claim(claim, metrics)
    entry: dict[str, Any] = {"text": claim.text, "paper": claim.paper, "why": claim.why, "kind": claim.kind,
                             "term": claim.term, "metrics": list(claim.metrics), "runs": list(claim.runs), **judged}
    first = outcome.runs[claim.runs[0]]
    entry["command"] = scenario_command(first.scenario, first.duration_s if np.isfinite(first.duration_s) else None)
    sweeps: dict[str, list[bool | None]] = {}
    entry["sweeps"] = []
    for v in claim.values:
        if v.sweep is None:
            continue
        rows = []
        for k, label in enumerate(v.sweep.labels):
            changed = {} if v.sweep.is_base(k) else _swept(outcome, claim, v.sweep, k, cache)
            j = judge_claim(claim, {**metrics, **changed})
            rows.append({"point": label, "ours": j["ours"], "agrees": j["agrees"]})
        sweeps[v.name] = [r["agrees"] for r in rows]
        entry["sweeps"].append({"value": v.name, "origin": v.origin, "what": v.sweep.what, "points": rows})
    entry["paper_runs"] = []
    for v in claim.values:
        for cause in v.shown_by:
            if cause.run not in claim.runs:
                continue
            m, sc = _shown(outcome, cause, cache)
            j = judge_claim(claim, {**metrics, cause.run: m or {}})
            entry["paper_runs"].append({"value": v.name, "what": cause.what, "run": cause.run, "ours": j["ours"],
                                        "agrees": j["agrees"], "command": scenario_command(sc, sc.duration_s)})
    if claim.cause is not None:
        m, sc = _shown(outcome, claim.cause, cache)
        j = judge_claim(claim, {**metrics, claim.cause.run: m or {}})
        entry["cause"] = {"what": claim.cause.what, "run": claim.cause.run, "ours": j["ours"], "agrees": j["agrees"],
                          "command": scenario_command(sc, sc.duration_s)}
    verdict = classify(claim.kind, judged["agrees"], {v.name: v.origin for v in claim.values}, sweeps)
    entry.update(verdict=verdict.word, clause=verdict.clause, undetermined_by=list(verdict.swept))
    return entry


def layer_rule(scale: float, cache: dict[tuple[str, ...], dict[str, Any] | None]) -> dict[str, Any]:
    """PBSMC's layer by the rule (experiments.PBSMC_LAYER): every point of the grid on Case 1 and Case 2, without
    and with one period of delay; the pick is the narrowest phi_l whose four runs keep the reference (clause 3.2),
    the first such point in the grid's order."""
    notes: list[str] = []
    rows: list[dict[str, Any]] = []
    for phi, dot in LAYER_GRID:
        cells = []
        for case in ("case1", "case2"):
            base = Scenario(plant="sea", law="pbsmc", trajectory=f"sea_{case}",
                            law_params={"phi_l_rad": phi, "phi_l_dot_rad_s": dot},
                            plant_params={"param_set": case, "theta_l0_rad": SEA_X0_RAD})
            base = replace(base, duration_s=_duration(base, scale))
            for delay in (0, 1):
                m = _rerun(("layer", case, f"{phi:g}", f"{dot:g}", str(delay)), replace(base, delay_periods=delay),
                           cache, notes)
                ok, _ = runs(m or {}, "sea", case) if m else (False, "")
                cells.append({"case": case, "delay": delay, "ok": ok and m is not None,
                              "error_after_1s_rad": (m or {}).get("max_abs_error_after_1s_rad")})
        rows.append({"phi_l_rad": phi, "phi_l_dot_rad_s": dot, "cells": cells, "keeps": all(c["ok"] for c in cells)})
    keep = [r for r in rows if r["keeps"]]
    pick = min(keep, key=lambda r: float(r["phi_l_rad"])) if keep else None
    return {"rows": rows, "pick": [pick["phi_l_rad"], pick["phi_l_dot_rad_s"]] if pick else None, "notes": notes}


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
    check_values(outcomes)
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
