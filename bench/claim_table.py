"""The claim table of one or two ``smc report`` runs, side by side: verdict and clause of every claim.

    .venv/bin/python bench/claim_table.py DIR_A/report.json [DIR_B/report.json]

A benchmark helper, not a test: it runs nothing and asserts nothing. It prints the markdown table
``| # | claim | paper | A: ours | A: verdict (clause) | B: ... |`` and each run's counts, matching claims by
experiment and text (a claim only one run has gets "-" in the other's columns). It reads the report's JSON as
``smc report`` writes it now (``verdict``, ``clause``) and as it wrote it before the rule (``agrees``,
``determinable``: no clause).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any


def _verdict(c: dict[str, Any]) -> str:
    if "clause" in c:
        return f"{c['verdict']} ({c['clause']})"
    if c["agrees"] is None:
        return "not computed" if c.get("determinable", True) else "not determinable"
    return "agrees" if c["agrees"] else "differs"


def _claims(path: Path) -> dict[tuple[str, str], dict[str, Any]]:
    data = json.loads(path.read_text())
    return {(key, c["text"]): c for key, exp in data["experiments"].items() for c in exp["claims"]}


def main(argv: list[str]) -> int:
    if not 1 <= len(argv) <= 2:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    runs = [_claims(Path(a)) for a in argv]
    keys = list(dict.fromkeys(k for r in runs for k in r))
    names = "AB"[: len(runs)]
    print("| # | claim | paper | " + " | ".join(f"{n}: ours | {n}: verdict" for n in names) + " |")
    print("|---|---|---|" + "---|---|" * len(runs))
    for i, key in enumerate(keys, 1):
        paper = next(r[key]["paper"] for r in runs if key in r)
        cells = [f"{r[key]['ours']} | {_verdict(r[key])}" if key in r else "- | -" for r in runs]
        print(f"| {i} | {key[1]} | {paper} | " + " | ".join(cells) + " |")
    for n, r in zip(names, runs, strict=True):
        counts: dict[str, int] = {}
        for c in r.values():
            word = _verdict(c).split(" (")[0]
            counts[word] = counts.get(word, 0) + 1
        print(f"\n{n}: " + ", ".join(f"{v} {k}" for k, v in sorted(counts.items())))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
