"""Compiled kernel of the EGR valve (smc_plant_sim.plants.egr documents the model and its scheme).

A pure function (state, input, constants) -> new state (:mod:`smc_plant_sim.kernels`): the state is
``(theta, omega, z, u_applied)`` updated in place; the constants vector is built once per parameter set and period
by :meth:`EgrPlant.constants` (layout ``E_*``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from smc_plant_sim.kernels.common import JIT, borrowed, clip, sign
from smc_plant_sim.kernels.sensor import quantize

__all__ = ["EGR_NC", "egr_input", "egr_measure", "egr_step", "egr_step_rows", "egr_substep"]

_SERIES_BELOW = 1.0e-2
_X_FLOOR = 1.0e-300
_G_FLOOR_NM = 1.0e-12

# layout of the EGR constants vector (EgrPlant.constants); E_TC is the Coulomb level of g(w) with the hysteresis
# brake's torque added (the brake is a friction acting through the same bristles: smc_plant_sim.plants.egr)
(E_N, E_H, E_J_H, E_H_J, E_KD, E_DAMP, E_SIG0_H, E_BRISTLE, E_C2, E_K, E_TC, E_DTS, E_INV_WS, E_TH_MIN, E_TH_MAX,
 E_VOLTAGE, E_LIMIT, E_DRIVE, E_OFFSET, E_RES, E_K_A, E_R) = range(22)
EGR_NC = 22


@borrowed
def egr_step(x: np.ndarray, u: float, c: np.ndarray) -> None:
    """One period of the EGR valve with ``u`` (V or N m) held: ``x = (theta, omega, z, u_applied)`` in place
    (:func:`egr_input`, then ``c[E_N]`` substeps of :func:`egr_substep`)."""
    forcing = egr_input(x, u, c)
    for _ in range(int(c[E_N])):
        egr_substep(x, forcing, c)


@borrowed
def egr_input(x: np.ndarray, u: float, c: np.ndarray) -> float:
    """The input the valve applies over a period (``u`` clamped to the limit, stored in ``x[3]``) and the forcing
    torque it gives (N m: the motor's torque of a voltage, less the spring's preload offset)."""
    lim = c[E_LIMIT]
    applied = clip(u, -lim, lim)
    x[3] = applied
    drive = c[E_DRIVE] * applied if c[E_VOLTAGE] > 0.0 else applied
    return drive - c[E_OFFSET]


@borrowed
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


@njit(**JIT)
def egr_measure(x: np.ndarray, c: np.ndarray) -> float:
    """The EGR valve's encoder angle without noise or delay (what the compiled closed loop reads): the true
    angle quantized to ``c[E_RES]`` (0: exact)."""
    return quantize(x[0], c[E_RES])


# Loaded from numba's cache (or compiled) at import: a node imports the core before it joins the ROS graph,
# so it is never discovered while it still has to load its kernels (the first one also starts numba's code
# generator).
egr_step(np.zeros(4), 0.0, np.zeros(EGR_NC))
