"""The figures of a campaign and of a tuning run (matplotlib, Agg: written to files, no display)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from smc_control.study.campaign import METRICS

if TYPE_CHECKING:
    from smc_control.study.tuning import TrialRecord

__all__ = ["plot_campaign", "plot_history"]


def plot_campaign(out: Path, values: dict[str, np.ndarray], table: dict[str, np.ndarray],
                  passed: np.ndarray | None, influence: dict[str, float], done: np.ndarray) -> list[Path]:
    """The figures; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    idx = np.flatnonzero(done)
    colors = None if passed is None else np.where(passed[idx], "tab:green", "tab:red")
    written = []
    cols = 3
    rows = math.ceil(len(METRICS) / cols)
    for name, v in values.items():
        fig, axes = plt.subplots(rows, cols, figsize=(12, 3 * rows), squeeze=False)
        for ax, k in zip(axes.flat, METRICS, strict=False):
            ax.scatter(v[idx], table[k][idx], s=6, c=colors if colors is not None else "tab:blue", alpha=0.6,
                       linewidths=0)
            ax.set_xlabel(name)
            ax.set_ylabel(k)
        for ax in list(axes.flat)[len(METRICS):]:
            ax.set_visible(False)
        title = f"{idx.size} scenarios" + ("" if passed is None else " (green: every spec holds, red: one fails)")
        fig.suptitle(title)
        fig.tight_layout()
        path = out / f"metric_vs_{name}.png"
        fig.savefig(path, dpi=80)
        plt.close(fig)
        written.append(path)
    if passed is not None:
        top = list(influence)[:2]
        fig, ax = plt.subplots(figsize=(7, 5.5))
        x = values[top[0]][idx]
        y = values[top[1]][idx] if len(top) > 1 else np.zeros_like(x)
        ok = passed[idx]
        ax.scatter(x[ok], y[ok], s=8, c="tab:green", label=f"pass ({int(ok.sum())})", linewidths=0)
        ax.scatter(x[~ok], y[~ok], s=8, c="tab:red", label=f"fail ({int((~ok).sum())})", linewidths=0)
        ax.set_xlabel(f"{top[0]} (influence {influence[top[0]]:.2f})")
        if len(top) > 1:
            ax.set_ylabel(f"{top[1]} (influence {influence[top[1]]:.2f})")
        ax.legend()
        ax.set_title("pass/fail over the two most influential parameters (|Spearman rho|)")
        fig.tight_layout()
        path = out / "pass_fail.png"
        fig.savefig(path, dpi=80)
        plt.close(fig)
        written.append(path)
    return written


def plot_history(path: Path, records: Sequence[TrialRecord], label: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    ok = [r for r in records if r.feasible]
    other = [r for r in records if r.simulated and not r.feasible]
    ax.scatter([r.number for r in ok], [r.value for r in ok], s=14, c="tab:blue", label="feasible")
    if other:
        ax.scatter([r.number for r in other], [r.value for r in other], s=14, c="tab:orange", marker="x",
                   label="fails a spec")
    best, xs, ys = math.inf, [], []
    for r in records:
        if r.feasible:
            best = min(best, r.value)
        if math.isfinite(best):
            xs.append(r.number)
            ys.append(best)
    ax.step(xs, ys, where="post", c="k", lw=1, label="best so far")
    skipped = sum(not r.simulated for r in records)
    ax.set_xlabel(f"trial ({skipped} violating a gain condition, not simulated, not shown)")
    ax.set_ylabel(label)
    ax.set_yscale("log" if ok and min(r.value for r in ok) > 0 else "linear")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
