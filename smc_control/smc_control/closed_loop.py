"""The offline simulator's compiled closed loops: a plant's kernel and a law's, period by period, in one call.

:func:`egr_loops` gives, for a law family (its reaching law and differentiator order, as compile-time constants),
the closed loop of EGR valves (:mod:`smc_plant_sim.kernels.egr`) and the law kernel
(:func:`smc_control.kernels.family_step`), for one run and for a batch in a ``prange`` over scenarios (numba's
threads). :func:`smc_control.simulator.simulate` calls them when the scenario allows (an EGR valve whose sensor only
quantizes, a law with a kernel of the family); otherwise it steps the plant and law objects, which run the same
kernels one at a time.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from numba import prange

from smc_control.kernels import family_step
from smc_plant_sim.kernels.common import borrowed
from smc_plant_sim.kernels.egr import E_N, egr_input, egr_measure, egr_substep

__all__ = ["INTERLEAVE", "egr_loops"]


INTERLEAVE = 4
"""Scenarios a thread of the batch loop advances together, period by period (:func:`_egr_rows`)."""


@borrowed
def _egr_rows(law: int, order: int, x: np.ndarray, c: np.ndarray, st: np.ndarray, p: np.ndarray, ref: np.ndarray,
              dt: float, delay: int, out: np.ndarray, held: np.ndarray, b0: int, b1: int) -> None:
    """The offline closed loop of EGR valves and a law for the rows ``b0`` to ``b1 - 1``, period by period as
    :func:`smc_control.simulator.simulate` runs it: measure, law step on the reference sample ``ref[k]`` (r, r', r''),
    the command held over the period (``delay`` = 1: the previous period's). ``out`` (B, N, 4): position, velocity,
    command applied, s; ``held`` (B, 2): the last command, and the command applied then its forcing (scratch).

    The rows advance together: each period every row's law step, then the plant's substeps (``egr_step`` split
    into :func:`egr_input` and :func:`egr_substep`), one substep of every row at a time. One scenario is a serial
    chain of arithmetic (a substep needs the last one's exponentials and divisions), which leaves most of a core
    idle; the independent chains of a few scenarios side by side fill it. Each row's operations are the same as
    alone: the results do not depend on the grouping."""
    n = ref.shape[0]
    substeps = 0
    for b in range(b0, b1):
        substeps = max(substeps, int(c[b, E_N]))
    for k in range(n):
        r0, r1, r2 = ref[k, 0], ref[k, 1], ref[k, 2]
        for b in range(b0, b1):
            xb = x[b]
            q = egr_measure(xb, c[b])
            cmd, s, _ds, _sat, _ga, _gb = family_step(law, order, st[b], p[b], q, r0, r1, r2, dt)
            applied = held[b, 0] if delay else cmd
            out[b, k, 0], out[b, k, 1], out[b, k, 2], out[b, k, 3] = q, xb[1], applied, s
            held[b, 0], held[b, 1] = cmd, applied
        if k < n - 1:  # egr_step row by row, one substep of every row at a time
            for b in range(b0, b1):
                held[b, 1] = egr_input(x[b], held[b, 1], c[b])
            for i in range(substeps):
                for b in range(b0, b1):
                    if i < c[b, E_N]:
                        egr_substep(x[b], held[b, 1], c[b])


@functools.cache
def egr_loops(law: int, order: int) -> tuple[Any, Any]:
    """The compiled closed loops of EGR valves and a law of the family (reaching-law id ``law``, differentiator
    order ``order``: ``p[LP.REACH]``, ``p[LP.ORDER]``), as (one run, batch), both on rows (one row for one run):
    ``x`` (B, 4), ``c`` (B, EGR_NC), ``st`` (B, S_N), ``p`` (B, P_N), ``ref`` (N, 3), ``out`` (B, N, 4), ``held``
    (B, 2), called ``(x, c, st, p, ref, dt, delay, out, held)``:

    * ``run``: :func:`_egr_rows` on every row in turn, in one thread;
    * ``batch``: the same in parallel over numba's threads (``prange`` over groups of :data:`INTERLEAVE` rows).

    The two numbers are constants of the compiled code (closure variables, which numba freezes): each family has
    its own machine code, without the other laws' branches (faster than the general
    :func:`~smc_control.kernels.law_step`), cached on disk per family."""

    @borrowed
    def run(x: np.ndarray, c: np.ndarray, st: np.ndarray, p: np.ndarray, ref: np.ndarray, dt: float, delay: int,
            out: np.ndarray, held: np.ndarray) -> None:
        for b in range(x.shape[0]):
            _egr_rows(law, order, x, c, st, p, ref, dt, delay, out, held, b, b + 1)

    @borrowed(parallel=True)
    def batch(x: np.ndarray, c: np.ndarray, st: np.ndarray, p: np.ndarray, ref: np.ndarray, dt: float, delay: int,
              out: np.ndarray, held: np.ndarray) -> None:
        rows = x.shape[0]
        for g in prange((rows + INTERLEAVE - 1) // INTERLEAVE):
            _egr_rows(law, order, x, c, st, p, ref, dt, delay, out, held, g * INTERLEAVE,
                      min(rows, (g + 1) * INTERLEAVE))

    return run, batch
