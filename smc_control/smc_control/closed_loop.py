"""The offline simulator's compiled closed loops: a plant's kernel and a law's, period by period, in one call.

:func:`egr_loops` gives, for a law family (its reaching law and differentiator order, as compile-time constants),
the closed loop of EGR valves (:mod:`smc_plant_sim.kernels.egr`) and the law kernel
(:func:`smc_control.kernels.family_step`), for one run and for a batch in a ``prange`` over scenarios (numba's
threads). :func:`smc_control.simulator.simulate` calls them when the scenario allows (an EGR valve whose sensor only
quantizes, a law with a kernel of the family); otherwise it steps the plant and law objects, which run the same
kernels one at a time.

:func:`kernel_loops` is the same loop for any plant and law given as kernels: a plugin's (a
:class:`~smc_plant_sim.kernel_plant.KernelPlant`, a :class:`~smc_control.laws.kernel_law.KernelLaw`), a built-in law
of the family on a plugin plant, a plugin law on the EGR valve. Their kernels are compiled into it
(:func:`~smc_plant_sim.kernels.common.compose`), once per pair, and cached on disk as the built-ins' loops are.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from numba import prange

from smc_control.kernels import family_step
from smc_plant_sim.kernels.common import borrowed, compose, source_hash
from smc_plant_sim.kernels.egr import E_N, egr_input, egr_measure, egr_step, egr_substep

__all__ = ["INTERLEAVE", "egr_loops", "kernel_loops", "loops_for"]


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


# -- any plant and law given as kernels ----------------------------------------------------------------------------
# templates: compose() compiles them with the names in capitals bound to the pair's kernels and constants


def _family(st: np.ndarray, p: np.ndarray, q: float, r0: float, r1: float, r2: float,
            dt: float) -> tuple[float, float, float, bool, float, float]:
    """A built-in law of the family as one kernel (``LAW``, ``ORDER``: its reaching law and differentiator order)."""
    return family_step(LAW, ORDER, st, p, q, r0, r1, r2, dt)  # type: ignore[name-defined]  # noqa: F821


def _rows(x: np.ndarray, c: np.ndarray, st: np.ndarray, p: np.ndarray, ref: np.ndarray, dt: float, delay: int,
          out: np.ndarray, held: np.ndarray, b0: int, b1: int) -> None:
    """The closed loop of a plant's kernels (``MEASURE``, ``STEP``; its velocity at ``x[VELOCITY]``) and a law's
    (``LAW_STEP``) for the rows ``b0`` to ``b1 - 1``, advancing together period by period as in :func:`_egr_rows`
    (each row's operations the same as alone)."""
    n = ref.shape[0]
    for k in range(n):
        r0, r1, r2 = ref[k, 0], ref[k, 1], ref[k, 2]
        for b in range(b0, b1):
            xb = x[b]
            q = MEASURE(xb, c[b])  # type: ignore[name-defined]  # noqa: F821
            cmd, s, _ds, _sat, _ga, _gb = LAW_STEP(st[b], p[b], q, r0, r1, r2, dt)  # type: ignore  # noqa: F821
            applied = held[b, 0] if delay else cmd
            out[b, k, 0], out[b, k, 1], out[b, k, 2], out[b, k, 3] = q, xb[VELOCITY], applied, s  # type: ignore  # noqa: F821
            held[b, 0] = cmd
            if k < n - 1:
                STEP(xb, applied, c[b])  # type: ignore[name-defined]  # noqa: F821


def _run(x: np.ndarray, c: np.ndarray, st: np.ndarray, p: np.ndarray, ref: np.ndarray, dt: float, delay: int,
         out: np.ndarray, held: np.ndarray) -> None:
    ROWS(x, c, st, p, ref, dt, delay, out, held, 0, x.shape[0])  # type: ignore[name-defined]  # noqa: F821


def _batch(x: np.ndarray, c: np.ndarray, st: np.ndarray, p: np.ndarray, ref: np.ndarray, dt: float, delay: int,
           out: np.ndarray, held: np.ndarray) -> None:
    rows = x.shape[0]
    for g in prange((rows + INTERLEAVE - 1) // INTERLEAVE):
        ROWS(x, c, st, p, ref, dt, delay, out, held, g * INTERLEAVE,  # type: ignore[name-defined]  # noqa: F821
             min(rows, (g + 1) * INTERLEAVE))


@functools.cache
def family_kernel(law: int, order: int) -> Any:
    """The built-in law of reaching law ``law`` and differentiator order ``order`` as one kernel of the
    plugin laws' signature."""
    return compose(_family, {"LAW": law, "ORDER": order}, f"r{law}o{order}")


@functools.cache
def kernel_loops(plant_step: Any, plant_measure: Any, velocity: int, law_step: Any) -> tuple[Any, Any]:
    """The compiled closed loops (one run, batch) of a plant's ``step(x, u, c)`` and ``measure(x, c)`` and a law's
    ``step(st, p, q, r0, r1, r2, dt)``, called as :func:`egr_loops`' are; compiled once per pair, cached on disk
    under a name naming the pair and the hash of their sources."""
    stamp = f"{source_hash(plant_step, plant_measure, law_step)}"
    names = {"STEP": plant_step, "MEASURE": plant_measure, "VELOCITY": velocity, "LAW_STEP": law_step}
    rows = compose(_rows, names, stamp)
    return compose(_run, {"ROWS": rows}, stamp), compose(_batch, {"ROWS": rows, "prange": prange}, stamp,
                                                         parallel=True)


def loops_for(plant: Any, law: Any, params: np.ndarray) -> tuple[Any, Any]:
    """The compiled closed loops of a plant and law that have them (:func:`smc_control.simulator.simulate` asks):
    :func:`egr_loops` for the EGR valve and a built-in law of the family, :func:`kernel_loops` otherwise."""
    from smc_control.kernels import LP

    plant_step = getattr(type(plant), "kernel_step", None)
    law_step = getattr(type(law), "kernel", None)
    if law_step is None:
        law_id, order = int(params[..., LP.REACH].flat[0]), int(params[..., LP.ORDER].flat[0])
        if plant_step is None:
            return egr_loops(law_id, order)
        law_step = family_kernel(law_id, order)
    if plant_step is None:
        return kernel_loops(egr_step, egr_measure, 1, law_step)
    return kernel_loops(plant_step, type(plant).kernel_measure, int(plant.velocity_index), law_step)
