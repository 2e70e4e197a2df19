"""Compiled control kernels: a law as a composition of small pure functions, written once.

A sliding-mode law here is three parts, each a kernel on floats (numba, ``cache=True``; plain
Python under ``NUMBA_DISABLE_JIT=1``):

* a **sliding variable** (:func:`sliding`): ``s1`` s = e, s' = de; ``s2`` s = de + lambda e,
  s' = dde + lambda de (the input-output linearization of seed 001, section V);
* a **reaching law** (:func:`reach`): first-order ``sw(s)`` (sign, sat or tanh of s/phi), twisting,
  super-twisting, quasi-continuous; its id and gains come from the law object
  (``Law.reaching``/``Law.reaching_gains``, one line per law in :data:`REACHING`);
* **model compensation** (:func:`law_step`): the equivalent control of a single-joint linear
  nominal model q'' = -w_n^2 q - d dq - c + g u, and the integrator a law on du/dt needs
  (anti-windup as in :mod:`smc_control.laws.second_order`).

:func:`law_step` composes them with Levant's order-2 differentiator (:func:`levant2`), the
bumpless-transfer offset and the output clamp; ``LawState``/``LawParams`` below are the layouts
of its two vectors. The law objects call it (the nodes' path), and so do the offline simulator's
compiled closed loop :func:`egr_closed_loop` and the batch loop :func:`egr_batch` (``prange``
over scenarios, numba's threads).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit, prange

from smc_plant_sim.kernels import JIT, clip, egr_measure, egr_step, sign

__all__ = ["LP", "LS", "REACHING", "SURFACE_IDS", "egr_batch", "egr_closed_loop", "hand_over", "kernel_rows",
           "law_step", "levant", "levant2", "levant2_rows", "reach", "sliding"]

SURFACE_IDS = {"s1": 0, "s2": 1}
REACHING = {"first_order": 0, "twisting": 1, "super_twisting": 2, "quasi_continuous": 3}
"""Reaching laws by name -> kernel id (:func:`reach`). Adding one: a branch in :func:`reach`, a line here."""
SWITCHING_IDS = {"sign": 0, "sat": 1, "tanh": 2}
ANTIWINDUP_IDS = {"clamp": 0, "seed": 1, "none": 2}
_TINY = 1.0e-300


# layouts of a law's state vector (S_*) and parameter vector (P_*, built by ``Law.kernel_params``): module
# constants, which numba freezes into the kernels; LS and LP name them for Python
S_Z0, S_Z1, S_Z2, S_INIT, S_X, S_INC, S_OFFSET, S_U_PREV, S_TRANSFER, S_LOAD = range(10)
(P_SURFACE, P_LAM, P_REACH, P_G1, P_G2, P_G3, P_DG0, P_DG1, P_DG2, P_HAS_MODEL, P_WN2, P_DAMP, P_OFF, P_GAIN, P_LO,
 P_HI, P_AW, P_TAU, P_RD2) = range(19)


class LS:
    """Layout of a law's state vector."""

    Z0, Z1, Z2, INIT, X, INC, OFFSET, U_PREV, TRANSFER, LOAD = S_Z0, S_Z1, S_Z2, S_INIT, S_X, S_INC, S_OFFSET, \
        S_U_PREV, S_TRANSFER, S_LOAD
    N = 10


class LP:
    """Layout of a law's parameter vector."""

    (SURFACE, LAM, REACH, G1, G2, G3, DG0, DG1, DG2, HAS_MODEL, WN2, DAMP, OFF, GAIN, LO, HI, AW, TAU,
     RD2) = range(19)
    N = 19


@njit(**JIT)
def levant2(z0: float, z1: float, z2: float, f: float, dt: float, g0: float, g1: float,
            g2: float) -> tuple[float, float, float]:
    """Levant's order-2 differentiator, predict-then-correct (smc_control.differentiator): with
    c = cbrt(err), |err|^(2/3) sign(err) = c |c| and |err|^(1/3) sign(err) = c."""
    p0 = z0 + dt * z1 + (0.5 * dt * dt) * z2
    p1 = z1 + dt * z2
    err = p0 - f
    c = np.cbrt(err)
    return p0 - (dt * g0) * (c * abs(c)), p1 - (dt * g1) * c, z2 - (dt * g2) * sign(err)


@njit(**JIT)
def levant(st: np.ndarray, i0: int, n: int, f: float, dt: float, p: np.ndarray, j0: int) -> None:
    """Levant's order-``n`` differentiator (1 to 5) on ``st[i0:i0 + n + 1]`` (z_0..z_n) in place, the sample ``f``
    taken ``dt`` after the previous one, the gains lambda_(n-i) L^((i+1)/(n+1)) in ``p[j0:j0 + n + 1]``: the
    predict-correct step of :mod:`smc_control.differentiator` (order 2: :func:`levant2`). ``st[i0 + 6]`` > 0 once
    it has started (the first sample starts it at z_0 = f, derivatives 0)."""
    if st[i0 + 6] == 0.0:
        st[i0] = f
        for i in range(1, 6):
            st[i0 + i] = 0.0 * f
        st[i0 + 6] = 1.0
        return
    if n == 2:
        st[i0], st[i0 + 1], st[i0 + 2] = levant2(st[i0], st[i0 + 1], st[i0 + 2], f, dt, p[j0], p[j0 + 1], p[j0 + 2])
        return
    for i in range(n + 1):  # predict (upwards: z_i needs only z_(i+1).. of the previous sample)
        acc = st[i0 + i]
        h = dt
        fact = 1
        for j in range(1, n + 1 - i):
            fact = fact * j
            acc = acc + h * (1.0 / fact) * st[i0 + i + j]
            h = h * dt
        st[i0 + i] = acc
    err = st[i0] - f
    mag = abs(err)
    sgn = sign(err)
    for i in range(n + 1):
        pw = (n - i) / (n + 1)
        st[i0 + i] = st[i0 + i] + dt * (-p[j0 + i] * (mag**pw if pw > 0.0 else 1.0) * sgn)


@njit(**JIT)
def levant2_rows(z0: np.ndarray, z1: np.ndarray, z2: np.ndarray, f: np.ndarray, dt: float, g0: np.ndarray,
                 g1: np.ndarray, g2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`levant2` for every scenario of a batch ((B,) arrays)."""
    n0, n1, n2 = np.empty_like(z0), np.empty_like(z0), np.empty_like(z0)
    for b in range(z0.shape[0]):
        n0[b], n1[b], n2[b] = levant2(z0[b], z1[b], z2[b], f[b], dt, g0[b], g1[b], g2[b])
    return n0, n1, n2


@njit(**JIT)
def sliding(surface: int, lam: float, e: float, de: float, dde: float) -> tuple[float, float]:
    """(s, s') of the surface: 0 = s1 (s = e), 1 = s2 (s = de + lambda e)."""
    if surface == 1:
        return de + lam * e, dde + lam * de
    return e, de


@njit(**JIT)
def reach(law: int, g1: float, g2: float, g3: float, s: float, ds: float) -> tuple[float, float]:
    """(v, rate): the reaching law's output and, for super-twisting, its integrator's rate.

    0 first-order: v = -K sw(s/phi) (g1 = K, g2 = 1/phi, g3 = 0 sign, 1 sat, 2 tanh);
    1 twisting: v = -r1 sign s - r2 sign s';  2 super-twisting: v = -k1 |s|^(1/2) sign s, rate -k2 sign s;
    3 quasi-continuous: v = -alpha (s' + beta |s|^(1/2) sign s) / (|s'| + beta |s|^(1/2)).
    """
    if law == 0:
        if g3 == 0.0:
            return -g1 * sign(s), 0.0
        if g3 == 1.0:
            return -g1 * clip(s * g2, -1.0, 1.0), 0.0
        return -g1 * math.tanh(s * g2), 0.0
    if law == 1:
        return -g1 * sign(s) - g2 * sign(ds), 0.0
    if law == 2:
        sgn = sign(s)
        return -g1 * math.sqrt(abs(s)) * sgn, -g2 * sgn
    root = g2 * math.sqrt(abs(s))
    num = ds + root * sign(s)
    den = abs(ds) + root
    return -g1 * num / (den if den > _TINY else _TINY), 0.0


@njit(**JIT)
def hand_over(st: np.ndarray, i: int, raw: float, dt: float, lo: float, hi: float, tau: float) -> tuple[float, float]:
    """(command, unsaturated total) of the law's raw command: the bumpless-transfer offset added (``st[i]``; set at
    the first step after a warm start, ``st[i + 2]`` > 0, so that the command equals the last one, ``st[i + 1]``,
    then decaying with the time constant ``tau``) and the output clamp [lo, hi]. Every law kernel ends with it."""
    if st[i + 2] > 0.0:
        st[i] = st[i + 1] - raw
        st[i + 2] = 0.0
    off = st[i]
    total = raw + off
    if off != 0.0:  # the offset decays (it is exactly 0 until a warm start)
        st[i] = off * math.exp(-dt / tau)
    return clip(total, lo, hi), total


@njit(**JIT)
def law_step(st: np.ndarray, p: np.ndarray, q: float, r0: float, r1: float, r2: float,
             dt: float) -> tuple[float, float, float, bool]:
    """One control period of a single-joint law: ``st`` (LS layout) in place; returns (command, s, s', saturated)."""
    if st[S_INIT] == 0.0:  # the differentiator starts at the first sample
        z0, z1, z2 = q, 0.0 * q, 0.0 * q
        st[S_INIT] = 1.0
    else:
        z0, z1, z2 = levant2(st[S_Z0], st[S_Z1], st[S_Z2], q, dt, p[P_DG0], p[P_DG1], p[P_DG2])
    st[S_Z0], st[S_Z1], st[S_Z2] = z0, z1, z2
    e, de, dde = z0 - r0, z1 - r1, z2 - r2
    s2 = p[P_SURFACE] == 1.0
    lam = p[P_LAM]
    s, ds = sliding(int(p[P_SURFACE]), lam, e, de, dde)
    law = int(p[P_REACH])
    v, rate = reach(law, p[P_G1], p[P_G2], p[P_G3], s, ds)
    has_model = p[P_HAS_MODEL] > 0.0
    gain = p[P_GAIN]
    # model compensation: a_eq = -f(q, dq) + r'' (- lambda de on s2), mapped by G^-1 = 1/g
    a_eq = 0.0
    if has_model:
        f = -p[P_WN2] * z0 - p[P_DAMP] * z1 - p[P_OFF]
        a_eq = -f + r2
        if s2:
            a_eq = a_eq - lam * de
    integrator = law == 2 or (p[P_RD2] > 0.0 and s2)
    if integrator:
        if law == 2:  # super-twisting acts on u: base = G^-1 (a_eq + v), the integrator takes -k2 sign s
            base = (a_eq + v) / gain if has_model else v
            rate = rate / gain if has_model else rate
        else:  # twisting, quasi-continuous on s2 act on du/dt: x' = G^-1 v
            base = a_eq / gain if has_model else 0.0
            rate = v / gain if has_model else v
        if st[S_LOAD] > 0.0:  # warm start: x makes base + x the command handed over
            x = st[S_U_PREV] - base
            inc = 0.0 * x
            st[S_LOAD] = 0.0
        else:
            inc = dt * rate
            x = st[S_X] + inc
        st[S_X], st[S_INC] = x, inc
        raw = base + x
    elif has_model:
        raw = (v + a_eq) / gain
    else:
        raw = v
    lo, hi = p[P_LO], p[P_HI]
    cmd, total = hand_over(st, S_OFFSET, raw, dt, lo, hi, p[P_TAU])
    if integrator:  # anti-windup on the unsaturated command
        aw = p[P_AW]
        x, inc = st[S_X], st[S_INC]
        if aw == 0.0:
            if (raw > hi and inc > 0.0) or (raw < lo and inc < 0.0):
                x = x - inc
            st[S_X] = clip(x, lo, hi)
        elif aw == 1.0 and (raw > hi or raw < lo):
            st[S_X] = x - inc - dt * raw
    st[S_U_PREV] = cmd
    return cmd, s, ds, (total < lo) or (total > hi)


@njit(**JIT)
def egr_closed_loop(x: np.ndarray, c: np.ndarray, st: np.ndarray, p: np.ndarray, ref: np.ndarray, dt: float,
                    delay: int, out: np.ndarray) -> None:
    """The offline closed loop of an EGR valve and a law, period by period as :func:`smc_control.simulator.simulate`
    runs it: measure, law step on the reference sample ``ref[k]`` (r, r', r''), the command held over the period
    (``delay`` = 1: the previous period's). ``out`` (N, 4): position, velocity, command applied, s."""
    n = ref.shape[0]
    held = 0.0
    for k in range(n):
        q = egr_measure(x, c)
        w = x[1]
        cmd, s, _ds, _sat = law_step(st, p, q, ref[k, 0], ref[k, 1], ref[k, 2], dt)
        applied = held if delay else cmd
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = q, w, applied, s
        if k < n - 1:
            egr_step(x, applied, c)
        held = cmd


@njit(parallel=True, **JIT)
def egr_batch(x: np.ndarray, c: np.ndarray, st: np.ndarray, p: np.ndarray, ref: np.ndarray, dt: float,
              delay: int, out: np.ndarray) -> None:
    """:func:`egr_closed_loop` for every scenario of a batch, in parallel over numba's threads: ``x`` (B, 4),
    ``c`` (B, EGR_NC), ``st`` (B, S_N), ``p`` (B, P_N), ``ref`` (N, 3), ``out`` (B, N, 4)."""
    for b in prange(x.shape[0]):
        egr_closed_loop(x[b], c[b], st[b], p[b], ref, dt, delay, out[b])


def kernel_rows(cols: dict[int, Any], width: int, batch: int | None) -> np.ndarray:
    """A kernel's parameter or state vector (width,) from its columns, or (B, width) for a batch (a column may then
    be a (B,) array)."""
    shape = () if batch is None else (batch,)
    out = np.zeros((*shape, width))
    for i, value in cols.items():
        out[..., i] = np.broadcast_to(np.asarray(value, dtype=float), shape)
    return out


# loaded (or compiled) at import, as smc_plant_sim.kernels does
levant2(0.0, 0.0, 0.0, 0.0, 1.0e-3, 1.0, 1.0, 1.0)
law_step(np.zeros(LS.N), np.eye(1, LP.N, LP.GAIN)[0] + np.eye(1, LP.N, LP.TAU)[0], 0.0, 0.0, 0.0, 0.0, 1.0e-3)
