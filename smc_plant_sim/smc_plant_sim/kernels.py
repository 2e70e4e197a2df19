"""Compiled plant kernels: pure functions (state, input, constants) -> new state, written once.

numba compiles each kernel on first use and caches the machine code on disk (``cache=True``:
a second process pays no compile). ``NUMBA_DISABLE_JIT=1`` runs the very same functions as
plain Python, for debugging (tests/test_kernels.py checks that both give the same run).

A kernel takes its plant's state as a small float array it updates in place, the input held
over the period, and a constants vector built once per parameter set and period by the plant
class (``EgrPlant.constants``): the plant object, the offline simulator's compiled loop, the
batch loop (one row of constants per scenario) and the nodes all call the same function.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

__all__ = ["BORROW", "EGR_NC", "JIT", "clip", "egr_input", "egr_measure", "egr_step", "egr_step_rows",
           "egr_substep", "quantize", "sense",
           "sense_rows", "sign"]

JIT: dict[str, Any] = {"cache": True, "nogil": True, "error_model": "numpy"}
"""numba options of every kernel of the project: cached on disk; no fastmath (the rounding of
plain Python, so that NUMBA_DISABLE_JIT=1 gives the same numbers)."""
BORROW: dict[str, Any] = {**JIT, "_nrt": False}
"""numba options of the kernels that take arrays and create none (the EGR plant's, the law kernels, the compiled
closed loop): the arrays are borrowed for the call, so numba's runtime is off for them (``_nrt=False``). With it,
numba adds an atomic increment and decrement of a reference count for each array a function is given or binds,
which its pruning pass leaves in place across branches and calls: on the EGR closed loop's ten kernel calls a
period that was 0.75 ms of a 3.55 ms run of 12 s (docs/timing.md, issue 13 fourth round). A kernel that allocated an
array would not compile with it."""


@njit(**JIT)
def sign(x: float) -> float:
    """sign(x) with sign(0) = 0."""
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@njit(**JIT)
def clip(x: float, lo: float, hi: float) -> float:
    """min(max(x, lo), hi)."""
    m = lo if x < lo else x
    return hi if m > hi else m


# -- EGR valve (smc_plant_sim.plants.egr: the scheme is documented there) ------------------------------------
_SERIES_BELOW = 1.0e-2
_X_FLOOR = 1.0e-300
_G_FLOOR_NM = 1.0e-12

# layout of the EGR constants vector (EgrPlant.constants); E_TC is the Coulomb level of g(w) with the hysteresis
# brake's torque added (the brake is a friction acting through the same bristles: smc_plant_sim.plants.egr)
(E_N, E_H, E_J_H, E_H_J, E_KD, E_DAMP, E_SIG0_H, E_BRISTLE, E_C2, E_K, E_TC, E_DTS, E_INV_WS, E_TH_MIN, E_TH_MAX,
 E_VOLTAGE, E_LIMIT, E_DRIVE, E_OFFSET, E_RES, E_K_A, E_R) = range(22)
EGR_NC = 22


@njit(**BORROW)
def egr_step(x: np.ndarray, u: float, c: np.ndarray) -> None:
    """One period of the EGR valve with ``u`` (V or N m) held: ``x = (theta, omega, z, u_applied)`` in place
    (:func:`egr_input`, then ``c[E_N]`` substeps of :func:`egr_substep`)."""
    forcing = egr_input(x, u, c)
    for _ in range(int(c[E_N])):
        egr_substep(x, forcing, c)


@njit(**BORROW)
def egr_input(x: np.ndarray, u: float, c: np.ndarray) -> float:
    """The input the valve applies over a period (``u`` clamped to the limit, stored in ``x[3]``) and the forcing
    torque it gives (N m: the motor's torque of a voltage, less the spring's preload offset)."""
    lim = c[E_LIMIT]
    applied = clip(u, -lim, lim)
    x[3] = applied
    drive = c[E_DRIVE] * applied if c[E_VOLTAGE] > 0.0 else applied
    return drive - c[E_OFFSET]


@njit(**BORROW)
def egr_substep(x: np.ndarray, forcing: float, c: np.ndarray) -> None:
    """One substep of the EGR valve under the torque ``forcing``: ``x[:3] = (theta, omega, z)`` in place.

    With d = w1 - w0 and wb = w0 + tb d (the fitted velocity):
    ``J d/h = forcing - K (theta0 + theta1)/2 - damp wb - sigma0 (z0 + z1)/2 - sigma1 (z1 - z0)/h``,
    ``theta1 = theta0 + h wb``, ``z1 = Z0 + zd tb d``, where Z0 is the exact bristle update at
    constant w0 and zd its sensitivity to the velocity (module docstring of smc_plant_sim.plants.egr).
    """
    h, j_h, h_j, kd, damp = c[E_H], c[E_J_H], c[E_H_J], c[E_KD], c[E_DAMP]
    sig0_h, bristle, c2 = c[E_SIG0_H], c[E_BRISTLE], c[E_C2]
    K, t_c, d_ts, inv_ws = c[E_K], c[E_TC], c[E_DTS], c[E_INV_WS]
    th_min, th_max = c[E_TH_MIN], c[E_TH_MAX]
    theta, w, z = x[0], x[1], x[2]
    # bristle relaxation over the substep at the starting velocity: x = a h, a = sigma0 |w| / g(w)
    wr = w * inv_ws
    r2 = wr * wr
    stribeck = d_ts * math.exp(-r2)
    g = t_c + stribeck
    g_inv = 1.0 / (g if g > _G_FLOOR_NM else _G_FLOOR_NM)
    sg = sig0_h * g_inv
    ax = sg * abs(w)
    neg_x = -(ax if ax > _X_FLOOR else _X_FLOOR)
    em1 = math.expm1(neg_x)  # E - 1, accurate down to x = 1e-300 (no series, no 0/0)
    e = 1.0 + em1
    phi = em1 / neg_x  # (1 - E)/x
    dphi = (phi - e) / neg_x  # d phi/dx, at rounding level times dx/dw w as x -> 0
    pz = h * phi  # P = (1 - E)/a
    ez = e * z
    z_w0 = ez + w * pz  # Z0 = Z(w0): exact update for a constant velocity w0
    # dZ/dw at w0 (includes da/dw: in steady sliding friction does not act as damping)
    dxdw = sg * sign(w) * (1.0 + 2.0 * r2 * stribeck * g_inv)
    dz = pz + dxdw * (w * h * dphi - ez)
    dz = dz if dz > 0.0 else 0.0
    # exponentially fitted weight: 1/2 (midpoint) for light damping, -> 1 (backward Euler) when stiff
    q = (damp + bristle * (dz if dz > pz else pz)) * h_j
    tb = 0.5 + q / 12.0 if q < _SERIES_BELOW else -1.0 / math.expm1(-q) - 1.0 / q
    rhs = forcing - K * theta - kd * w - bristle * z_w0 - c2 * z
    base = j_h + tb * kd
    bt = bristle * tb
    d = rhs / (base + bt * dz)
    zd = dz
    if w * (w + d) < 0.0:  # a reversal inside the substep: freeze the relaxation rate instead
        d = rhs / (base + bt * pz)
        zd = pz
    th1 = theta + h * (w + tb * d)
    w1 = w + d
    # inelastic end stops: the angle is clamped, a velocity pushing further into the stop is zeroed
    m = th_min if th1 < th_min else th1
    theta = th_max if m > th_max else m
    if w1 * (th1 - theta) > 0.0:
        w1 = 0.0
    z = z_w0 + zd * tb * (w1 - w)
    w = w1
    x[0], x[1], x[2] = theta, w, z


@njit(**JIT)
def egr_step_rows(x: np.ndarray, u: np.ndarray, c: np.ndarray) -> None:
    """:func:`egr_step` for every row of a batch: ``x`` (B, 4), ``u`` (B,), ``c`` (B, EGR_NC)."""
    for b in range(x.shape[0]):
        egr_step(x[b], u[b], c[b])


# -- the position sensor (smc_plant_sim.sensor: the model is documented there) ------------------------------
@njit(**JIT)
def quantize(q: float, res: float) -> float:
    """An encoder's angle: ``q`` rounded to the nearest count of ``res`` rad (mid-tread); ``res`` = 0: ``q``."""
    if res > 0.0:
        return math.floor(q / res + 0.5) * res
    return q


@njit(**JIT)
def sense(buf: np.ndarray, k: int, q: float, res: float) -> float:
    """The sensor's reading at its sample ``k`` (0 after a reset) of the angle ``q`` (noise already added):
    quantized to ``res``, delayed by ``d = len(buf) - 1`` samples through the ring buffer ``buf`` (sample k is
    stored in slot k mod (d + 1); slot (k + 1) mod (d + 1) holds sample k - d). The first sample fills the
    buffer: until d samples have passed, the sensor reads its first one."""
    r = quantize(q, res)
    n = buf.shape[0]
    if k == 0:
        buf[:] = r
    buf[k % n] = r
    return buf[(k + 1) % n]


@njit(**JIT)
def sense_rows(buf: np.ndarray, k: int, q: np.ndarray, res: np.ndarray, out: np.ndarray) -> None:
    """:func:`sense` for every row of a batch: ``buf`` (B, d + 1), ``q``, ``res``, ``out`` (B,)."""
    for b in range(q.shape[0]):
        out[b] = sense(buf[b], k, q[b], res[b])


@njit(**JIT)
def egr_measure(x: np.ndarray, c: np.ndarray) -> float:
    """The EGR valve's encoder angle without noise or delay (what the compiled closed loop reads): the true
    angle quantized to ``c[E_RES]`` (0: exact)."""
    return quantize(x[0], c[E_RES])


# Loaded from numba's cache (or compiled) at import: a node imports the core before it joins the ROS graph,
# so it is never discovered while it still has to load its kernels (about 0.5 s for the first one, which
# initializes numba's code generator; each further one is a few ms).
egr_step(np.zeros(4), 0.0, np.zeros(EGR_NC))
sense(np.zeros(1), 0, 0.0, 0.0)
