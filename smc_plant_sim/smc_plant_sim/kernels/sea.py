"""Compiled kernel of the series elastic actuator (smc_plant_sim.plants.sea documents the model and its scheme).

As every plant's (:mod:`smc_plant_sim.kernels`): pure functions (state, input, time, constants) -> new state,
compiled by numba (``cache=True``), plain Python under ``NUMBA_DISABLE_JIT=1``. The state is
``(theta_l, dtheta_l, theta_m, dtheta_m, u_applied)`` updated in place; the constants vector is built by
:meth:`SeaPlant.constants` (layout ``C_*``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from smc_plant_sim.kernels.common import JIT, clip

__all__ = ["SEA_NC", "sea_derivatives", "sea_load_disturbance", "sea_step", "sea_step_rows"]

(C_N, C_H, C_INV_JL, C_INV_JM, C_KS, C_BL, C_BM, C_GL, C_UMAX, C_DIST, C_AL, C_AM, C_WL, C_WM, C_DE, C_DE_A, C_DE_W,
 C_LOAD) = range(18)
SEA_NC = 18


@njit(**JIT)
def sea_load_disturbance(t: float, c: np.ndarray) -> float:
    """d_l(t) + dE(t): what is added to the load acceleration (rad/s^2)."""
    d = c[C_LOAD] * c[C_INV_JL]
    if c[C_DIST] > 0.0:
        d = d + c[C_AL] * math.sin(c[C_WL] * t)
    if c[C_DE] > 0.0:
        d = d + c[C_DE_A] * math.sin(c[C_DE_W] * t)
    return d


@njit(**JIT)
def sea_derivatives(t: float, x1: float, x2: float, x3: float, x4: float, u: float,
                    c: np.ndarray) -> tuple[float, float, float, float]:
    """dx/dt at (t, x) with motor torque u (N m, not clamped here)."""
    spring = c[C_KS] * (x1 - x3)
    dx2 = (-spring - c[C_BL] * x2 - c[C_GL] * math.sin(x1)) * c[C_INV_JL] + sea_load_disturbance(t, c)
    dm = c[C_AM] * math.cos(c[C_WM] * t) if c[C_DIST] > 0.0 else 0.0
    dx4 = (spring - c[C_BM] * x4 + u) * c[C_INV_JM] + dm
    return x2, dx2, x4, dx4


@njit(**JIT)
def sea_step(x: np.ndarray, u: float, t: float, c: np.ndarray) -> None:
    """One period from time ``t`` with torque ``u`` held (clamped to +-C_UMAX): classical RK4, C_N substeps."""
    umax = c[C_UMAX]
    torque = clip(u, -umax, umax)
    h = c[C_H]
    a1, a2, a3, a4 = x[0], x[1], x[2], x[3]
    for _ in range(int(c[C_N])):
        k11, k12, k13, k14 = sea_derivatives(t, a1, a2, a3, a4, torque, c)
        k21, k22, k23, k24 = sea_derivatives(t + 0.5 * h, a1 + 0.5 * h * k11, a2 + 0.5 * h * k12,
                                             a3 + 0.5 * h * k13, a4 + 0.5 * h * k14, torque, c)
        k31, k32, k33, k34 = sea_derivatives(t + 0.5 * h, a1 + 0.5 * h * k21, a2 + 0.5 * h * k22,
                                             a3 + 0.5 * h * k23, a4 + 0.5 * h * k24, torque, c)
        k41, k42, k43, k44 = sea_derivatives(t + h, a1 + h * k31, a2 + h * k32, a3 + h * k33, a4 + h * k34, torque, c)
        a1 = a1 + h / 6.0 * (k11 + 2.0 * k21 + 2.0 * k31 + k41)
        a2 = a2 + h / 6.0 * (k12 + 2.0 * k22 + 2.0 * k32 + k42)
        a3 = a3 + h / 6.0 * (k13 + 2.0 * k23 + 2.0 * k33 + k43)
        a4 = a4 + h / 6.0 * (k14 + 2.0 * k24 + 2.0 * k34 + k44)
        t += h
    x[0], x[1], x[2], x[3], x[4] = a1, a2, a3, a4, torque


@njit(**JIT)
def sea_step_rows(x: np.ndarray, u: np.ndarray, t: float, c: np.ndarray) -> None:
    """:func:`sea_step` for every row of a batch: ``x`` (B, 5), ``u`` (B,), ``c`` (B, SEA_NC)."""
    for b in range(x.shape[0]):
        sea_step(x[b], u[b], t, c[b])
