"""Regenerate ``core_metrics.json``: every metric of every run the report makes offline.

What it holds: for each experiment of :data:`smc_control.analysis.experiments.EXPERIMENTS`
(the scenarios ``smc report`` runs, at scale 1, offline), for each run label, the metrics
``SimResult.metrics()`` gives (the report's own table source), with the per-segment list and the
wall-clock time left out. Nested per-joint metrics are kept as they are.

``scalar_runs`` holds, for every run the report makes as a member of a batch (the EGR robustness
and SEA groups), the same run made on its own: before the rework the array batch path did not
reproduce its own single runs for quasi-continuous on S2 (a rounding difference that the law's
switching grows into a 37 % different chattering), while the compiled batch does, number for
number; tests/test_golden.py accepts a batch member that matches either.

How it was made: the core of commit 01d5ffc (the core before the numba rework of issue 13) run
by this script, ``git archive 01d5ffc | tar -x -C /tmp/core_old`` then
``PYTHONPATH=/tmp/core_old/smc_control:/tmp/core_old/smc_plant_sim:/tmp/core_old/smc_msgs_py
.venv/bin/python tests/golden/make_core_metrics.py 01d5ffc``. The golden values are the physics the
rework must keep: tests/test_golden.py compares the current core against them within 1 % relative
or 1e-6 absolute.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
OUT = HERE / "core_metrics.json"
DROP = ("segments", "wall_s")


def clean(value: Any) -> Any:
    """JSON-safe: floats as they are (non-finite as None), dicts and lists recursively."""
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items() if k not in DROP}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    x = float(value)
    return x if math.isfinite(x) else None


def current_metrics(experiments: Any = None) -> dict[str, dict[str, Any]]:
    """{experiment key: {run label: metrics}} of the current core (of ``experiments``, by default the report's)."""
    from smc_control.analysis.experiments import EXPERIMENTS
    from smc_control.commands.report import run_experiment

    out: dict[str, dict[str, Any]] = {}
    for exp in EXPERIMENTS if experiments is None else experiments:
        outcome = run_experiment(exp, scale=1.0, judge=False)
        runs = {}
        for label, run in outcome.runs.items():
            if run.error:
                raise RuntimeError(f"{exp.key}/{label}: {run.error}")
            runs[label] = clean(run.metrics)
        out[exp.key] = runs
    return out


def scalar_metrics() -> dict[str, dict[str, Any]]:
    """{experiment key: {run label: metrics}} of every member of a batch group, run on its own (``run``)."""
    from dataclasses import replace

    from smc_control.analysis.experiments import EXPERIMENTS
    from smc_control.commands.report import _duration, _member
    from smc_control.simulator import run

    out: dict[str, dict[str, Any]] = {}
    for exp in EXPERIMENTS:
        for group in exp.groups:
            if not group.values:
                continue
            for b, label in enumerate(group.labels):
                sc = replace(_member(group.base, group.values, b), duration_s=_duration(group.base, 1.0))
                m = run(sc).metrics()
                out.setdefault(exp.key, {})[label] = clean(m)
    return out


def main() -> int:
    """``make_core_metrics.py [COMMIT]``: COMMIT names the core the metrics come from when the script runs
    another checkout's core (PYTHONPATH pointing at it); by default this checkout's HEAD."""
    commit = sys.argv[1] if len(sys.argv) > 1 else subprocess.run(
        ["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=HERE, check=True).stdout.strip()
    doc = {"what": "metrics of every run smc report makes offline (scale 1), per experiment and run label; "
                   "scalar_runs: each member of a batch group run on its own",
           "how": "tests/golden/make_core_metrics.py", "commit": commit, "tolerance": {"rel": 0.01, "abs": 1e-6},
           "experiments": current_metrics(), "scalar_runs": scalar_metrics()}
    OUT.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    print(f"wrote {OUT}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
