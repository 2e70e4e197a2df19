"""The reproduction report's outcomes and how they are written: ``report.md`` and ``report.json``.

``smc report`` (:mod:`smc_control.commands.report`) runs the seed experiments into :class:`ExperimentOutcome` s;
:func:`write_report` writes them: per seed paper, each experiment's metrics table, the paper's figures beside
this project's with a verdict, a line on every difference and on every claim that is not determinable, the
figures, and the ``smc sim`` command lines that reproduce the runs.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from smc_control.analysis.claims import Experiment, format_metric, scenario_command
from smc_control.json_safe import json_safe
from smc_control.simulator import Scenario, SimResult

__all__ = ["SEED_TITLES", "ExperimentOutcome", "RunOutcome", "claim_counts", "write_report"]


SEED_TITLES = {
    "001": "Seed 001: second-order sliding modes on an EGR / swirl actuator",
    "002": "Seed 002: passivity-based twisting for series elastic actuators",
    "000": "Seed 000: adaptive sliding mode for a 3-DOF spherical motor",
}


@dataclass
class RunOutcome:
    label: str
    result: SimResult | None
    metrics: dict[str, Any]
    surface: str | None
    scenario: Scenario
    duration_s: float
    error: str | None = None
    offline: dict[str, Any] | None = None
    """With ``--ros``: the same scenario's metrics from the offline simulator, beside the nodes'."""


@dataclass
class ExperimentOutcome:
    experiment: Experiment
    runs: dict[str, RunOutcome] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    figures: list[tuple[str, str, str]] = field(default_factory=list)
    """(file, title, paper figure) of every figure written."""
    claims: list[dict[str, Any]] = field(default_factory=list)

    @property
    def failed(self) -> list[str]:
        return [lab for lab, r in self.runs.items() if r.error]



def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    def cell(text: str) -> str:
        return text.replace("|", "\\|")

    lines = ["| " + " | ".join(cell(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(c) for c in row) + " |" for row in rows]
    return lines


def _mark(claim: Mapping[str, Any]) -> str:
    if claim["agrees"] is None:
        return "not computed" if claim.get("determinable", True) else "*not determinable*"
    return "agrees" if claim["agrees"] else "**differs**"


def _sweep_line(c: Mapping[str, Any]) -> str:
    def word(row: Mapping[str, Any]) -> str:
        if row["agrees"] is None:
            return "not computed" if row.get("determinable", True) else "the readings disagree"
        return "agrees" if row["agrees"] else "differs"

    cells = "; ".join(f"x{r['scale']:g}: {r['ours']} ({word(r)})" for r in c["sweep"])
    return f"{c['sweep_what']} on {c['sweep_run']}: {cells}"


def _why(claim: Mapping[str, Any]) -> str:
    """What may explain a claim's difference, as a sentence after its line ("" when the claim says nothing)."""
    return f" {claim['why'][0].upper()}{claim['why'][1:]}." if claim["why"] else ""


def _experiment_md(o: ExperimentOutcome) -> list[str]:
    exp = o.experiment
    lines = [f"### {exp.title}", "", exp.description, ""]
    rows = []
    for label in exp.labels:
        r = o.runs[label]
        name = label
        if r.offline is not None:  # --ros: the offline run first, the nodes' beside it
            rows.append([f"{label} (offline)", *(format_metric(m, r.offline.get(m)) for m in exp.metrics), ""])
            name = f"{label} (ROS)"
        if r.error:
            rows.append([name, *(["-"] * len(exp.metrics)), f"failed: {r.error}"])
        else:
            rows.append([name, *(format_metric(m, r.metrics.get(m)) for m in exp.metrics), ""])
    side = (", each run offline (smc sim) and through the nodes (ROS, lockstep); the verdicts are the ROS runs'"
            if any(r.offline is not None for r in o.runs.values()) else "")
    lines += [f"Metrics of this project's runs (definitions: docs/metrics.md; run length "
              f"{_durations(o)}{side}):", ""]
    lines += _md_table(["run", *exp.metrics, "note"], rows)
    lines += ["", "The paper's figures beside this project's:", ""]
    if any("offline" in c for c in o.claims):
        lines += _md_table(["the paper says", "paper", "offline", "ROS", "verdict (ROS)"],
                           [[c["text"], c["paper"], f"{c['offline']['ours']} ({_mark(c['offline'])})", c["ours"],
                             f"{_mark(c)}: {c['verdict']}"] for c in o.claims])
    else:
        lines += _md_table(["the paper says", "paper", "this project", "verdict"],
                           [[c["text"], c["paper"], c["ours"], f"{_mark(c)}: {c['verdict']}"]
                            for c in o.claims])
    differs = [c for c in o.claims if c["agrees"] is False]
    if differs:
        lines += ["", "Differences:", ""]
        for c in differs:
            lines.append(f"- {c['text']}: the paper {c['paper']}, here {c['ours']}.{_why(c)}")
            if c.get("sweep"):
                lines.append(f"  The same at every scale of the sweep: {_sweep_line(c)}.")
            if c.get("cause"):
                cause = c["cause"]
                word = {True: "agrees", False: "still differs", None: "not computed"}[cause["agrees"]]
                lines.append(f"  The run that shows the cause, {cause['what']}: {cause['ours']} ({word}); "
                             f"`{cause['command']}`.")
    undetermined = [c for c in o.claims if c["agrees"] is None and not c.get("determinable", True)]
    if undetermined:
        lines += ["", "Not determinable from the paper:", ""]
        for c in undetermined:
            lines.append(f"- {c['text']}: {c['verdict']}.{_why(c)}")
            if c.get("sweep"):
                lines.append(f"  {_sweep_line(c)}.")
    if o.figures:
        lines.append("")
        for file, title, paper_fig in o.figures:
            lines += [f"![{title}]({file})", "", f"*{title}: this project's counterpart of the paper's {paper_fig}.*",
                      ""]
    lines += ["", "To reproduce one run offline:", "", "```"]
    seen = set()
    for label in exp.labels:
        r = o.runs[label]
        cmd = scenario_command(r.scenario, r.duration_s if np.isfinite(r.duration_s) else None)
        if cmd not in seen:
            seen.add(cmd)
            lines.append(cmd)
    lines += ["```", ""]
    if o.notes:
        lines += ["Notes:", ""] + [f"- {n}" for n in o.notes] + [""]
    return lines


def _durations(o: ExperimentOutcome) -> str:
    ds = sorted({f"{r.duration_s:g} s" for r in o.runs.values() if np.isfinite(r.duration_s)})
    return ", ".join(ds) or "-"


def claim_counts(outcomes: Sequence[ExperimentOutcome], *, offline: bool = False) -> dict[str, int]:
    """The verdicts' counts: of the report's runs, or (``offline``, with ``--ros``) of the offline runs beside them."""
    counts = {"agree": 0, "differ": 0, "not_determinable": 0, "not_computed": 0}
    for o in outcomes:
        for claim in o.claims:
            c = claim["offline"] if offline else claim
            if c["agrees"] is None:
                key = "not_computed" if c.get("determinable", True) else "not_determinable"
            else:
                key = "agree" if c["agrees"] else "differ"
            counts[key] += 1
    return counts


def write_report(outcomes: Sequence[ExperimentOutcome], out_dir: Path, *, scale: float, ros: bool,
                 wall_s: float) -> Path:
    """Write ``report.md`` and ``report.json`` into ``out_dir``; returns the report's path."""
    counts = claim_counts(outcomes)
    mode = "through the ROS 2 nodes (smc run, bags analysed with smc analyze)" if ros else "offline (smc sim)"
    lines = [
        "# Reproduction report: the seed papers",
        "",
        f"Generated by `smc report` on {time.strftime('%Y-%m-%d %H:%M')}, {mode}; runs {scale:g} x their "
        f"trajectory's length; {wall_s:.1f} s of wall time.",
        "",
        f"Claims checked: {counts['agree']} agree, {counts['differ']} differ, {counts['not_determinable']} are not "
        f"determinable from the paper, {counts['not_computed']} could not be computed. Every difference has a "
        "line under its table, every claim that is not determinable the sweep that shows it. The papers' numbers "
        "come from their text (see the checked reading of the seeds, shared/notes/models.md, summarized in docs/); "
        "where a paper gives no number the project's choices are documented in docs/.",
        "",
    ]
    if ros:
        off = claim_counts(outcomes, offline=True)
        lines += [f"The same scenarios offline (smc sim, beside the ROS figures in every table): {off['agree']} agree, "
                  f"{off['differ']} differ, {off['not_determinable']} not determinable, {off['not_computed']} not "
                  "computed (the ROS column has no gain sweeps and no cause runs: those are the offline report's).", ""]
    if scale < 1.0:
        lines += [f"**Shortened set-up** (x{scale:g}): step metrics only cover the steps inside the run; "
                  "the numbers are not the full benchmark's.", ""]
    for seed in ("001", "002", "000"):
        group = [o for o in outcomes if o.experiment.seed == seed]
        if not group:
            continue
        lines += [f"## {SEED_TITLES[seed]}", ""]
        for o in group:
            lines += _experiment_md(o)
    out_dir.mkdir(parents=True, exist_ok=True)
    report = out_dir / "report.md"
    report.write_text("\n".join(lines))
    data = {
        "scale": scale, "ros": ros, "wall_s": wall_s, "claims": counts,
        **({"claims_offline": claim_counts(outcomes, offline=True)} if ros else {}),
        "experiments": {o.experiment.key: {
            "seed": o.experiment.seed, "title": o.experiment.title,
            "runs": {lab: {"metrics": json_safe(r.metrics), "error": r.error, "duration_s": r.duration_s,
                           **({"offline_metrics": json_safe(r.offline)} if r.offline is not None else {})}
                     for lab, r in o.runs.items()},
            "claims": o.claims, "figures": [f[0] for f in o.figures], "notes": o.notes,
        } for o in outcomes},
    }
    (out_dir / "report.json").write_text(json.dumps(json_safe(data), indent=2, sort_keys=True))
    return report
