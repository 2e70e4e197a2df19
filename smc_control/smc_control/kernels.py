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
compiled closed loops (:mod:`smc_control.closed_loop`), compiled once per law family with the reaching law and the
differentiator's order as constants (:func:`family_step`). The kernels that take arrays and create none run
without numba's runtime (:func:`~smc_plant_sim.kernels.common.borrowed`).

Ids (the reaching law, the surface, the switching function, the anti-windup scheme, the nominal model) are named
module constants (``REACH_*``, ``SURFACE_*``, ``SWITCH_*``, ``AW_*``, ``MODEL_*``), which numba freezes into the
compiled code; the name -> id tables the law objects read (:data:`REACHING`, ...) are built from them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from smc_plant_sim.kernels.common import JIT, borrowed, clip, sign
from smc_plant_sim.kernels.spherical import spherical_bias, spherical_inertia, spherical_solve

__all__ = [
    "LP",
    "LS",
    "REACHING",
    "SURFACE_IDS",
    "batch_inputs",
    "family_step",
    "hand_over",
    "kernel_rows",
    "law_step",
    "law_steps",
    "law_steps_rows",
    "levant",
    "levant2",
    "model_drift",
    "model_input",
    "reach",
    "sliding",
]

# the ids the kernels compare (module constants: numba compiles them in as constants)
SURFACE_S1, SURFACE_S2 = 0, 1
"""The sliding variables (:func:`sliding`)."""
(REACH_FIRST_ORDER, REACH_TWISTING, REACH_SUPER_TWISTING, REACH_QUASI_CONTINUOUS, REACH_ADAPTIVE_SUPER_TWISTING,
 REACH_ADAPTIVE_SMC, REACH_CONSTANT) = range(7)
"""The reaching laws (:func:`reach`)."""
SWITCH_SIGN, SWITCH_SAT, SWITCH_TANH = 0, 1, 2
"""The first-order reaching law's switching functions (its g3)."""
AW_CLAMP, AW_SEED, AW_NONE = 0, 1, 2
"""The anti-windup schemes of a law's integrator (:func:`_tail`)."""
MODEL_NONE, MODEL_LINEAR, MODEL_SPHERICAL = 0, 1, 2
"""The nominal models a law kernel compensates (:func:`model_drift`, :func:`model_input`)."""

SURFACE_IDS = {"s1": SURFACE_S1, "s2": SURFACE_S2}
REACHING = {"first_order": REACH_FIRST_ORDER, "twisting": REACH_TWISTING, "super_twisting": REACH_SUPER_TWISTING,
            "quasi_continuous": REACH_QUASI_CONTINUOUS, "adaptive_super_twisting": REACH_ADAPTIVE_SUPER_TWISTING,
            "adaptive_smc": REACH_ADAPTIVE_SMC, "constant": REACH_CONSTANT}
"""Reaching laws by name -> kernel id. Adding one: its ``REACH_*`` constant, its branch in :func:`reach`, its line
here."""
INTEGRATING = (REACH_SUPER_TWISTING, REACH_ADAPTIVE_SUPER_TWISTING)
"""The reaching laws with an integrator on u (super-twisting's w)."""
ADAPTIVE = (REACH_ADAPTIVE_SUPER_TWISTING, REACH_ADAPTIVE_SMC)
"""The reaching laws that adapt their gains (:func:`adapt`)."""
SWITCHING_IDS = {"sign": SWITCH_SIGN, "sat": SWITCH_SAT, "tanh": SWITCH_TANH}
ANTIWINDUP_IDS = {"clamp": AW_CLAMP, "seed": AW_SEED, "none": AW_NONE}
_TINY = 1.0e-300
MAX_SETS = 15
"""Most membership functions of the adaptive SMC (its ``n_sets``)."""


# layouts of a law's state vector, one row per joint (S_*), and of its parameter vector (P_*, built by
# ``Law.kernel_params``): module constants, which numba freezes into the kernels; LS and LP name them for Python.
# State: the differentiator z_0..z_5 and its started flag (levant), the integrator x and its last increment, the
# transfer offset, the last command, a transfer pending (hand_over), an integrator load pending (warm start), the
# adapted gain alpha (adaptive super-twisting), the adapted weights theta (adaptive SMC), then the period's scratch
S_Z0, S_Z1, S_Z2, S_INIT, S_X, S_INC, S_OFFSET, S_U_PREV, S_TRANSFER, S_LOAD, S_ALPHA, S_THETA = (
    0, 1, 2, 6, 7, 8, 9, 10, 11, 12, 13, 14)
S_V, S_RATE, S_E, S_DE, S_R2, S_S, S_DS, S_GA, S_GB = range(S_THETA + MAX_SETS, S_THETA + MAX_SETS + 9)
S_N = S_GB + 1
(P_SURFACE, P_LAM, P_REACH, P_G1, P_G2, P_G3, P_ORDER, P_DG, P_MODEL, P_WN2, P_DAMP, P_OFF, P_GAIN, P_I_A, P_I_Z,
 P_C_V, P_COS2, P_LO, P_HI, P_AW, P_TAU, P_RD2, P_A) = (0, 1, 2, 3, 4, 5, 6, 7, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22,
                                                        23, 24, 25, 26, 27)
P_N = P_A + 10


class LS:
    """Layout of a law's state vector (one row per joint)."""

    Z0, Z1, Z2, INIT, X, INC, OFFSET, U_PREV, TRANSFER, LOAD, ALPHA, THETA = (
        S_Z0, S_Z1, S_Z2, S_INIT, S_X, S_INC, S_OFFSET, S_U_PREV, S_TRANSFER, S_LOAD, S_ALPHA, S_THETA)
    N = S_N


class LP:
    """Layout of a law's parameter vector (``DG``: the differentiator's gains, six; ``A``: the adaptive laws' ten
    constants, see :func:`reach` and :func:`adapt`)."""

    (SURFACE, LAM, REACH, G1, G2, G3, ORDER, DG, MODEL, WN2, DAMP, OFF, GAIN, I_A, I_Z, C_V, COS2, LO, HI, AW, TAU, RD2,
     A) = (P_SURFACE, P_LAM, P_REACH, P_G1, P_G2, P_G3, P_ORDER, P_DG, P_MODEL, P_WN2, P_DAMP, P_OFF, P_GAIN, P_I_A,
           P_I_Z, P_C_V, P_COS2, P_LO, P_HI, P_AW, P_TAU, P_RD2, P_A)
    N = P_N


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


@borrowed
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
    else:
        _levant_any(st, i0, n, f, dt, p, j0)


@borrowed
def _levant_any(st: np.ndarray, i0: int, n: int, f: float, dt: float, p: np.ndarray, j0: int) -> None:
    """:func:`levant`'s step for any order (the general form of smc_control.differentiator)."""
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
def sliding(surface: int, lam: float, e: float, de: float, dde: float) -> tuple[float, float]:
    """(s, s') of the surface: s1 (s = e), s2 (s = de + lambda e)."""
    if surface == SURFACE_S2:
        return de + lam * e, dde + lam * de
    return e, de


@borrowed
def _memberships(p: np.ndarray, s: float) -> tuple[float, float]:
    """(s clipped to [-s_range, s_range], 1 / sum of the memberships) of the adaptive SMC's Gaussian sets."""
    a = p[P_A:]
    sc = clip(s, -a[2], a[2])
    total = 0.0
    for i in range(int(a[1])):
        mu = math.exp(-((sc - (-a[2] + i * a[9])) * a[3]) ** 2)
        total = mu if i == 0 else total + mu
    return sc, 1.0 / total


@borrowed
def _fuzzy_reach(st: np.ndarray, p: np.ndarray, s: float) -> float:
    """The adaptive SMC's v (:func:`reach`)."""
    a = p[P_A:]
    sc, inv = _memberships(p, s)
    k = 0.0
    for i in range(int(a[1])):
        z = math.exp(-((sc - (-a[2] + i * a[9])) * a[3]) ** 2) * inv
        k = z * st[S_THETA + i] if i == 0 else k + z * st[S_THETA + i]
    sat = clip(s / a[7], -1.0, 1.0)
    corr = k * sat if a[6] > 0.0 else k
    st[S_GA] = k
    return -a[0] * s - corr - a[8] * sat


@borrowed
def reach(law: int, st: np.ndarray, p: np.ndarray, s: float, ds: float) -> tuple[float, float]:
    """(v, rate): the reaching law's output and, for super-twisting, its integrator's rate; the gains it reports go
    to ``st[S_GA]``, ``st[S_GB]``. Gains g1, g2, g3 = ``p[P_G1:P_G3 + 1]``, the adaptive laws' constants ``p[P_A:]``.

    first-order: v = -K sw(s/phi) (g1 = K, g2 = 1/phi, g3 = ``SWITCH_*``: sign, sat or tanh);
    twisting: v = -r1 sign s - r2 sign s';  super-twisting: v = -k1 |s|^(1/2) sign s, rate -k2 sign s;
    quasi-continuous: v = -alpha (s' + beta |s|^(1/2) sign s) / (|s'| + beta |s|^(1/2));
    adaptive super-twisting: super-twisting with k1 = alpha (state), k2 = 2 eps alpha + offset (A1, A2);
    adaptive SMC: v = -k_s s - K - k_sw sat(s/phi), K = theta . zeta(s) (K sat(s/phi) in the magnitude reading);
    constant: v = g1 (open loop).
    """
    g1, g2, g3 = p[P_G1], p[P_G2], p[P_G3]
    if law == REACH_FIRST_ORDER:
        if g3 == SWITCH_SIGN:
            return -g1 * sign(s), 0.0
        if g3 == SWITCH_SAT:
            return -g1 * clip(s * g2, -1.0, 1.0), 0.0
        return -g1 * math.tanh(s * g2), 0.0
    if law == REACH_TWISTING:
        return -g1 * sign(s) - g2 * sign(ds), 0.0
    if law in INTEGRATING:
        if law == REACH_ADAPTIVE_SUPER_TWISTING:
            g1 = st[S_ALPHA]
            g2 = p[P_A + 1] * g1 + p[P_A + 2]
            st[S_GA], st[S_GB] = g1, g2
        sgn = sign(s)
        return -g1 * math.sqrt(abs(s)) * sgn, -g2 * sgn
    if law == REACH_ADAPTIVE_SMC:
        return _fuzzy_reach(st, p, s), 0.0
    if law == REACH_CONSTANT:
        return g1, 0.0
    # REACH_QUASI_CONTINUOUS
    root = g2 * math.sqrt(abs(s))
    num = ds + root * sign(s)
    den = abs(ds) + root
    return -g1 * num / (den if den > _TINY else _TINY), 0.0


@borrowed
def adapt(law: int, st: np.ndarray, p: np.ndarray, s: float, raw: float, dt: float) -> None:
    """The adaptive laws' gains after the period's command (``raw``: before the clamp), explicit Euler.

    adaptive super-twisting: alpha' = rate sign(|s| - mu) above alpha_m, eta at it (A0 rate, A3 alpha_m,
    A4 alpha_max, A5 mu, A6 eta), frozen (no increase) while the command saturates when A7 > 0, alpha kept in
    [alpha_m, alpha_max]; adaptive SMC: theta_i' = gamma s zeta_i(s) (|s| in the magnitude reading, A6 > 0), frozen
    while the command saturates, projected on [-theta_max, theta_max] ([0, theta_max]) (A4 gamma, A5 theta_max)."""
    if law not in ADAPTIVE:
        return
    a = p[P_A:]
    lo, hi = p[P_LO], p[P_HI]
    if law == REACH_ADAPTIVE_SUPER_TWISTING:
        alpha = st[S_ALPHA]
        rate = a[0] * sign(abs(s) - a[5]) if alpha > a[3] else a[6]
        if a[7] > 0.0 and (raw > hi or raw < lo) and rate > 0.0:
            rate = 0.0
        st[S_ALPHA] = clip(alpha + dt * rate, a[3], a[4])
    else:
        magnitude = a[6] > 0.0
        drive = (abs(s) if magnitude else s) if lo <= raw <= hi else 0.0 * s
        th_lo = 0.0 if magnitude else -a[5]
        sc, inv = _memberships(p, s)
        for i in range(int(a[1])):
            z = math.exp(-((sc - (-a[2] + i * a[9])) * a[3]) ** 2) * inv
            st[S_THETA + i] = clip(st[S_THETA + i] + dt * a[4] * drive * z, th_lo, a[5])


@borrowed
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


@borrowed
def _head(order: int, st: np.ndarray, p: np.ndarray, q: float, r0: float, r1: float, r2: float,
          dt: float) -> tuple[float, float, float, float, float, float]:
    """The differentiator on one joint's measured position and the sliding variable: (z0, z1, e, de, s, s')."""
    levant(st, S_Z0, order, q, dt, p, P_DG)
    z0, z1 = st[S_Z0], st[S_Z1]
    e, de = z0 - r0, z1 - r1
    s, ds = sliding(int(p[P_SURFACE]), p[P_LAM], e, de, st[S_Z2] - r2)
    return z0, z1, e, de, s, ds


@borrowed
def _integrates(law: int, p: np.ndarray) -> bool:
    """Whether the law has an integrator: super-twisting's w, or x of a law on du/dt on s2."""
    return law in INTEGRATING or (p[P_RD2] > 0.0 and p[P_SURFACE] == SURFACE_S2)


@borrowed
def _to_map(law: int, p: np.ndarray, a_eq: float, v: float, rate: float) -> tuple[float, float]:
    """The accelerations the model's G^-1 maps to (command base, integrator rate): with an integrator on u
    (super-twisting) a_eq + v and its rate; on du/dt (twisting, quasi-continuous on s2) a_eq and v; without one
    v + a_eq (a_eq = 0 without a model)."""
    if law in INTEGRATING:
        return a_eq + v, rate
    if _integrates(law, p):
        return a_eq, v
    return v + a_eq, 0.0


@borrowed
def _tail(law: int, st: np.ndarray, p: np.ndarray, s: float, base: float, rate: float,
          dt: float) -> tuple[float, float]:
    """The integrator (or its load at a warm start: base + x is then the command handed over), the transfer offset,
    the clamp, the anti-windup and the adaptation of one joint: (command, unsaturated total)."""
    integrator = _integrates(law, p)
    raw = base
    if integrator:
        if st[S_LOAD] > 0.0:
            x = st[S_U_PREV] - base
            inc = 0.0 * x
            st[S_LOAD] = 0.0
        else:
            inc = dt * rate
            x = st[S_X] + inc
        st[S_X], st[S_INC] = x, inc
        raw = base + x
    lo, hi = p[P_LO], p[P_HI]
    cmd, total = hand_over(st, S_OFFSET, raw, dt, lo, hi, p[P_TAU])
    if integrator:  # anti-windup on the unsaturated command
        aw = p[P_AW]
        x, inc = st[S_X], st[S_INC]
        if aw == AW_CLAMP:
            if (raw > hi and inc > 0.0) or (raw < lo and inc < 0.0):
                x = x - inc
            st[S_X] = clip(x, lo, hi)
        elif aw == AW_SEED and (raw > hi or raw < lo):
            st[S_X] = x - inc - dt * raw
    adapt(law, st, p, s, raw, dt)
    st[S_U_PREV] = cmd
    return cmd, total


@borrowed
def law_step(st: np.ndarray, p: np.ndarray, q: float, r0: float, r1: float, r2: float,
             dt: float) -> tuple[float, float, float, bool, float, float]:
    """One control period of a single-joint law with a linear (or no) nominal model: ``st`` (LS layout) in place;
    returns (command, s, s', saturated, and the two gains the law reports)."""
    return family_step(int(p[P_REACH]), int(p[P_ORDER]), st, p, q, r0, r1, r2, dt)


@borrowed
def family_step(law: int, order: int, st: np.ndarray, p: np.ndarray, q: float, r0: float, r1: float, r2: float,
                dt: float) -> tuple[float, float, float, bool, float, float]:
    """:func:`law_step` with the reaching law's id ``p[P_REACH]`` and the differentiator's order ``p[P_ORDER]`` as
    arguments. Given as compile-time constants (:func:`smc_control.closed_loop.egr_loops`), numba compiles it for
    them: the helpers see them as constants too, and the other laws' branches fold away."""
    z0, z1, _e, de, s, ds = _head(order, st, p, q, r0, r1, r2, dt)
    v, rate = reach(law, st, p, s, ds)
    has_model = p[P_MODEL] != MODEL_NONE
    a_eq = 0.0
    if has_model:  # model compensation: a_eq = -f(q, dq) + r'' (- lambda de on s2), mapped by G^-1 = 1/g
        f = -p[P_WN2] * z0 - p[P_DAMP] * z1 - p[P_OFF]
        a_eq = -f + r2
        if p[P_SURFACE] == SURFACE_S2:
            a_eq = a_eq - p[P_LAM] * de
    base, rate = _to_map(law, p, a_eq, v, rate)
    if has_model:
        base, rate = base / p[P_GAIN], rate / p[P_GAIN]
    cmd, total = _tail(law, st, p, s, base, rate, dt)
    return cmd, s, ds, (total < p[P_LO]) or (total > p[P_HI]), st[S_GA], st[S_GB]


@njit(**JIT)
def model_drift(p: np.ndarray, st: np.ndarray) -> tuple[float, float, float]:
    """f(q, dq) of the nominal model q'' = f + G u at the joints' estimates (``st`` rows: z0, z1): linear per joint
    (f_j = -w_n^2 q_j - d dq_j - c) or the spherical motor's -H^-1 (B.. + C.. + c_v dq); three components (the
    unused ones 0)."""
    n = st.shape[0]
    if p[P_MODEL] == MODEL_SPHERICAL:
        beta, da, db, dg = st[1, S_Z0], st[0, S_Z1], st[1, S_Z1], st[2, S_Z1]
        i_a, i_z, c_v = p[P_I_A], p[P_I_Z], p[P_C_V]
        ba, bb, bg = spherical_bias(beta, da, db, dg, i_a, i_z)
        return spherical_solve(beta, -ba - c_v * da, -bb - c_v * db, -bg - c_v * dg, i_a, i_z, p[P_COS2])
    f0 = f1 = f2 = 0.0
    for j in range(n):
        f = -p[P_WN2] * st[j, S_Z0] - p[P_DAMP] * st[j, S_Z1] - p[P_OFF]
        if j == 0:
            f0 = f
        elif j == 1:
            f1 = f
        else:
            f2 = f
    return f0, f1, f2


@njit(**JIT)
def model_input(p: np.ndarray, st: np.ndarray, a0: float, a1: float, a2: float) -> tuple[float, float, float]:
    """G^-1 a: the input giving the accelerations a (1/g per joint; the spherical motor's H(q) a)."""
    if p[P_MODEL] == MODEL_SPHERICAL:
        h11, h13, h22, h33 = spherical_inertia(st[1, S_Z0], p[P_I_A], p[P_I_Z])
        return h11 * a0 + h13 * a2, h22 * a1, h13 * a0 + h33 * a2
    g = p[P_GAIN]
    return a0 / g, a1 / g, a2 / g


@njit(**JIT)
def law_steps(st: np.ndarray, p: np.ndarray, q: np.ndarray, ref: np.ndarray, dt: float, out: np.ndarray) -> None:
    """One control period of a law on n joints (1 to 3) coupled through the nominal model: ``st`` (n, LS.N) in
    place, ``q`` (n,) the controlled joints' measured positions, ``ref`` (n, 3) their r, r', r''; ``out`` (n, 6) per
    joint as :func:`law_step` returns."""
    n = st.shape[0]
    law, order = int(p[P_REACH]), int(p[P_ORDER])
    for j in range(n):
        row = st[j]
        _z0, _z1, e, de, s, ds = _head(order, row, p, q[j], ref[j, 0], ref[j, 1], ref[j, 2], dt)
        v, rate = reach(law, row, p, s, ds)
        row[S_V], row[S_RATE], row[S_E], row[S_DE], row[S_S], row[S_DS] = v, rate, e, de, s, ds
    has_model = p[P_MODEL] != MODEL_NONE
    f = model_drift(p, st) if has_model else (0.0, 0.0, 0.0)
    mb = [0.0, 0.0, 0.0]
    mr = [0.0, 0.0, 0.0]
    for j in range(n):
        row = st[j]
        a_eq = 0.0
        if has_model:
            a_eq = -f[j] + ref[j, 2]
            if p[P_SURFACE] == SURFACE_S2:
                a_eq = a_eq - p[P_LAM] * row[S_DE]
        mb[j], mr[j] = _to_map(law, p, a_eq, row[S_V], row[S_RATE])
    if has_model:
        b0, b1, b2 = model_input(p, st, mb[0], mb[1], mb[2])
        mb[0], mb[1], mb[2] = b0, b1, b2
        if _integrates(law, p):
            c0, c1, c2 = model_input(p, st, mr[0], mr[1], mr[2])
            mr[0], mr[1], mr[2] = c0, c1, c2
    for j in range(n):
        row = st[j]
        cmd, total = _tail(law, row, p, row[S_S], mb[j], mr[j], dt)
        out[j, 0], out[j, 1], out[j, 2] = cmd, row[S_S], row[S_DS]
        out[j, 3] = 1.0 if (total < p[P_LO]) or (total > p[P_HI]) else 0.0
        out[j, 4], out[j, 5] = row[S_GA], row[S_GB]


@njit(**JIT)
def law_steps_rows(st: np.ndarray, p: np.ndarray, q: np.ndarray, ref: np.ndarray, dt: float, out: np.ndarray) -> None:
    """:func:`law_steps` for every scenario of a batch: ``st`` (B, n, LS.N), ``p`` (B, LP.N), ``q`` (B, n), ``ref``
    (B, n, 3), ``out`` (B, n, 6)."""
    for b in range(st.shape[0]):
        law_steps(st[b], p[b], q[b], ref[b], dt, out[b])


def batch_inputs(batch: int, position: Any, joints: Any, reference: Any, derivatives: int) -> tuple[Any, Any]:
    """A batch law's inputs as the rows kernels take them: (B, n) positions of the controlled ``joints`` and the
    (B, n, ``derivatives``) references (zero where the trajectory gives fewer), from floats or (B,) arrays."""
    q = np.empty((batch, len(joints)))
    for i, j in enumerate(joints):
        q[:, i] = position[j]
    ref = np.zeros((batch, len(reference), derivatives))
    for j, r in enumerate(reference):
        for i in range(min(len(r), derivatives)):
            ref[:, j, i] = r[i]
    return q, ref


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
_P0 = np.zeros(LP.N)
_P0[LP.GAIN] = _P0[LP.TAU] = 1.0
_P0[LP.ORDER] = 2.0
law_step(np.zeros(LS.N), _P0, 0.0, 0.0, 0.0, 0.0, 1.0e-3)
