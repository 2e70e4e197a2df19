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
from smc_control.analysis.rule import RULE
from smc_control.json_safe import json_safe
from smc_control.simulator import Scenario, SimResult

__all__ = ["SEED_TITLES", "ExperimentOutcome", "RunOutcome", "claim_counts", "claims_table", "write_report"]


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
    values: list[dict[str, Any]] = field(default_factory=list)
    """Every value the claims depend on, with the runs that show whether the paper's value runs (clause 3)."""
    layer: dict[str, Any] | None = None
    """PBSMC's layer rule: its grid's runs and its pick (seed 002, Case 1's outcome)."""

    @property
    def failed(self) -> list[str]:
        return [lab for lab, r in self.runs.items() if r.error]



def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    def cell(text: str) -> str:
        return text.replace("|", "\\|")

    lines = ["| " + " | ".join(cell(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(c) for c in row) + " |" for row in rows]
    return lines


VERDICT_KEYS = {"agrees": "agree", "differs": "differ", "not determinable": "not_determinable",
                "not computed": "not_computed"}


def _mark(claim: Mapping[str, Any]) -> str:
    word = str(claim["verdict"])
    return {"differs": "**differs**", "not determinable": "*not determinable*"}.get(word, word)


def _word(ok: bool | None) -> str:
    return "not computed" if ok is None else "agrees" if ok else "differs"


def _why(claim: Mapping[str, Any]) -> str:
    """What may explain a claim's verdict, as a sentence after its line ("" when the claim says nothing)."""
    return f" {claim['why'][0].upper()}{claim['why'][1:]}." if claim["why"] else ""


def claims_table(outcomes: Sequence[ExperimentOutcome]) -> list[str]:
    """One table of every claim: the paper's words, its figure, ours, the verdict, the clause, the command."""
    ros = any("offline" in c for o in outcomes for c in o.claims)
    header = ["#", "the paper says", "paper", *(["offline", "offline verdict", "ROS", "ROS verdict"] if ros else
                                                ["this project", "verdict"]), "clause", "command"]
    rows = []
    n = 0
    for o in outcomes:
        for c in o.claims:
            n += 1
            off = ([c["offline"]["ours"], f"{_mark(c['offline'])} ({c['offline']['clause']})"] if ros else [])
            rows.append([str(n), c["text"], c["paper"], *off, c["ours"], _mark(c), c["clause"], f"`{c['command']}`"])
    return _md_table(header, rows)


def _claim_lines(c: Mapping[str, Any]) -> list[str]:
    """Under a claim: what it was found, the sweeps of its values, the runs of the paper's values, its cause run."""
    lines = [f"- **{c['text']}** ({c['clause']}): the paper {c['paper']}, here {c['ours']}: {_mark(c)} "
             f"({c['found']}).{_why(c)}"]
    if c.get("undetermined_by"):
        lines.append(f"  Not determinable: the paper gives no {', '.join(c['undetermined_by'])}, and "
                     f"{'its sweep shows' if len(c['undetermined_by']) == 1 else 'their sweeps show'} both verdicts.")
    for sw in c.get("sweeps", ()):
        role = "deciding (3.3)" if sw["origin"] == "3.3" else "the substitute's, shown (3.2)"
        cells = "; ".join(f"{p['point']}: {p['ours']} ({_word(p['agrees'])})" for p in sw["points"])
        lines.append(f"  Sweep of the {sw['what']}, {role}: {cells}.")
    for pr in c.get("paper_runs", ()):
        lines.append(f"  At the paper's value ({pr['value']}: {pr['what']}, on {pr['run']}): {pr['ours']} "
                     f"({_word(pr['agrees'])}); `{pr['command']}`.")
    if c.get("cause"):
        cause = c["cause"]
        lines.append(f"  The run that shows the cause, {cause['what']}: {cause['ours']} ({_word(cause['agrees'])}); "
                     f"`{cause['command']}`.")
    return lines


def _values_md(o: ExperimentOutcome) -> list[str]:
    if not o.values:
        return []
    rows = []
    for v in o.values:
        shown = "; ".join(f"{ch['what']} on {ch['run']}: {'runs' if ch['runs'] else 'does not run'}"
                          + (f" ({ch['why_not']})" if not ch["runs"] and ch["why_not"] else "") for ch in v["checks"])
        rows.append([v["name"], v["paper"] or "not given", v["origin"], v["used"], shown or "-"])
    lines = ["The values the runs use (rule clause 3):", ""]
    lines += _md_table(["value", "the paper", "clause", "the runs use", "the runs that show it"], rows)
    cmds = [ch["command"] for v in o.values for ch in v["checks"] if ch.get("command")]
    if cmds:
        lines += ["", "The runs of the paper's values:", "", "```", *dict.fromkeys(cmds), "```"]
    return [*lines, ""]


def _layer_md(layer: Mapping[str, Any] | None) -> list[str]:
    if not layer:
        return []
    head = [f"{c['case']}{' + 1 period delay' if c['delay'] else ''}" for c in layer["rows"][0]["cells"]]
    rows = [[f"{r['phi_l_rad']:g}", f"{r['phi_l_dot_rad_s']:g}",
             *(f"{format_metric('max_abs_error_rad', c['error_after_1s_rad'])}{'' if c['ok'] else ' (lost)'}"
               for c in r["cells"]), "yes" if r["keeps"] else "no"] for r in layer["rows"]]
    pick = layer["pick"]
    lines = ["PBSMC's layer by the rule: max |e| after 1 s of every point of the grid (lost: above clause 3.2's 10 % "
             "of the reference's amplitude); the pick is the narrowest phi_l that keeps the reference in all four: "
             + (f"phi_l = {pick[0]:g} rad, phi_l_dot = {pick[1]:g} rad/s." if pick else "none does."), ""]
    lines += _md_table(["phi_l (rad)", "phi_l_dot (rad/s)", *head, "keeps it"], rows)
    return [*lines, ""]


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
    lines += ["", *_values_md(o), *_layer_md(o.layer), "The claims, by the rule:", ""]
    for c in o.claims:
        lines += _claim_lines(c)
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
    counts = dict.fromkeys(VERDICT_KEYS.values(), 0)
    for o in outcomes:
        for claim in o.claims:
            counts[VERDICT_KEYS[(claim["offline"] if offline else claim)["verdict"]]] += 1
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
        f"determinable from the paper, {counts['not_computed']} could not be computed. Every claim is judged by "
        "the rule below and names its clause; under each experiment, every claim's sweeps, the runs of the "
        "paper's values and the run that shows a cause.",
        "",
        "## The rule",
        "",
        *(f"- **{cid}** {text}" for cid, text in RULE),
        "",
        "## The claims",
        "",
        *claims_table(outcomes),
        "",
    ]
    if ros:
        off = claim_counts(outcomes, offline=True)
        lines += [f"The same scenarios offline (smc sim, beside the ROS figures in every table): {off['agree']} agree, "
                  f"{off['differ']} differ, {off['not_determinable']} not determinable, {off['not_computed']} not "
                  "computed (the sweeps, the paper's values and the cause runs are offline runs, shared by both).", ""]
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
            "claims": o.claims, "values": o.values, "layer": o.layer, "figures": [f[0] for f in o.figures],
            "notes": o.notes,
        } for o in outcomes},
    }
    (out_dir / "report.json").write_text(json.dumps(json_safe(data), indent=2, sort_keys=True))
    return report
