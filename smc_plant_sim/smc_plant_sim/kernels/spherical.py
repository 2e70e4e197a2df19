"""Compiled kernel of the 3-DOF spherical motor (smc_plant_sim.plants.spherical documents the model and its scheme).

As every plant's (:mod:`smc_plant_sim.kernels`): pure functions (state, input, time, constants) -> new state,
compiled by numba (``cache=True``), plain Python under ``NUMBA_DISABLE_JIT=1``. The state is ``(alpha, beta,
gamma, alpha', beta', gamma', tau_alpha, tau_beta, tau_gamma)`` (the last three: the torques applied over the period)
updated in place; the constants vector is built by :meth:`SphericalPlant.constants` (layout ``C_*``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from smc_plant_sim.kernels.common import JIT, clip

__all__ = ["SPHERICAL_NC", "spherical_bias", "spherical_derivatives", "spherical_inertia", "spherical_solve",
           "spherical_step", "spherical_step_rows"]

(C_N, C_H, C_I_A, C_I_Z, C_C_V, C_UMAX, C_BMAX, C_COS2_FLOOR, C_DIST, C_DIST_A, C_DIST_W, C_LOAD_A, C_LOAD_B,
 C_LOAD_G) = range(14)
SPHERICAL_NC = 14
_TWO_PI = 2.0 * math.pi
_THIRD, _TWO_THIRDS = _TWO_PI * 1 / 3.0, _TWO_PI * 2 / 3.0  # the phases 2 pi j / 3, rounded as the plant's


@njit(**JIT)
def spherical_bias(beta: float, da: float, db: float, dg: float, i_a: float, i_z: float) -> tuple[float, float, float]:
    """B(q) [a'b', a'g', b'g'] + C(q) [a'^2, b'^2, g'^2]: the Coriolis and centrifugal torques (N m)."""
    s = math.sin(beta)
    co = math.cos(beta)
    sc = s * co
    izc = i_z * co
    return (2.0 * (i_z - i_a) * sc * da * db + izc * db * dg, -izc * da * dg + (i_a - i_z) * sc * da * da,
            izc * da * db)


@njit(**JIT)
def spherical_solve(beta: float, ra: float, rb: float, rg: float, i_a: float, i_z: float,
                    floor: float) -> tuple[float, float, float]:
    """H(beta)^-1 r in closed form, cos^2 beta floored at ``floor`` (> 0)."""
    s = math.sin(beta)
    co = math.cos(beta)
    c2 = co * co
    c2 = c2 if c2 > floor else floor
    acc_a = (ra - s * rg) / (i_a * c2)
    return acc_a, rb / i_a, rg / i_z - s * acc_a


@njit(**JIT)
def spherical_inertia(beta: float, i_a: float, i_z: float) -> tuple[float, float, float, float]:
    """The distinct entries (H11, H13 = H31, H22, H33) of the symmetric H(beta) (kg m^2); the others are zero."""
    s = math.sin(beta)
    c = math.cos(beta)
    return i_a * c * c + i_z * s * s, i_z * s, i_a + 0.0 * s, i_z + 0.0 * s


@njit(**JIT)
def spherical_derivatives(t: float, beta: float, da: float, db: float, dg: float, ua: float, ub: float, ug: float,
                          c: np.ndarray) -> tuple[float, float, float]:
    """(alpha'', beta'', gamma'') at (t, beta, q') with torques u (N m, not clamped here): H^-1 (u - B.. - C.. - c_v q'
    + tau_d), H solved in closed form with cos^2 beta floored."""
    i_a, i_z, c_v = c[C_I_A], c[C_I_Z], c[C_C_V]
    ba, bb, bg = spherical_bias(beta, da, db, dg, i_a, i_z)
    la, lb, lg = c[C_LOAD_A], c[C_LOAD_B], c[C_LOAD_G]
    if c[C_DIST] > 0.0:
        a, w = c[C_DIST_A], c[C_DIST_W]
        la = a * math.sin(w * t + 0.0) + la
        lb = a * math.sin(w * t + _THIRD) + lb
        lg = a * math.sin(w * t + _TWO_THIRDS) + lg
    return spherical_solve(beta, ua - ba - c_v * da + la, ub - bb - c_v * db + lb, ug - bg - c_v * dg + lg, i_a, i_z,
                           c[C_COS2_FLOOR])


@njit(**JIT)
def spherical_step(x: np.ndarray, ua: float, ub: float, ug: float, t: float, c: np.ndarray) -> None:
    """One period from time ``t`` with torques held (clamped to +-C_UMAX): RK4, C_N substeps, and after each the
    inelastic end stop on beta (clamped to +-C_BMAX, an outward beta' set to zero)."""
    umax, bmax, h = c[C_UMAX], c[C_BMAX], c[C_H]
    ua, ub, ug = clip(ua, -umax, umax), clip(ub, -umax, umax), clip(ug, -umax, umax)
    q0, q1, q2, v0, v1, v2 = x[0], x[1], x[2], x[3], x[4], x[5]
    for _ in range(int(c[C_N])):
        a10, a11, a12 = spherical_derivatives(t, q1, v0, v1, v2, ua, ub, ug, c)
        b1 = q1 + 0.5 * h * v1
        w0, w1, w2 = v0 + 0.5 * h * a10, v1 + 0.5 * h * a11, v2 + 0.5 * h * a12
        a20, a21, a22 = spherical_derivatives(t + 0.5 * h, b1, w0, w1, w2, ua, ub, ug, c)
        b2 = q1 + 0.5 * h * w1
        y0, y1, y2 = v0 + 0.5 * h * a20, v1 + 0.5 * h * a21, v2 + 0.5 * h * a22
        a30, a31, a32 = spherical_derivatives(t + 0.5 * h, b2, y0, y1, y2, ua, ub, ug, c)
        b3 = q1 + h * y1
        z0, z1, z2 = v0 + h * a30, v1 + h * a31, v2 + h * a32
        a40, a41, a42 = spherical_derivatives(t + h, b3, z0, z1, z2, ua, ub, ug, c)
        q0 = q0 + h / 6.0 * (v0 + 2.0 * w0 + 2.0 * y0 + z0)
        q1 = q1 + h / 6.0 * (v1 + 2.0 * w1 + 2.0 * y1 + z1)
        q2 = q2 + h / 6.0 * (v2 + 2.0 * w2 + 2.0 * y2 + z2)
        v0 = v0 + h / 6.0 * (a10 + 2.0 * a20 + 2.0 * a30 + a40)
        v1 = v1 + h / 6.0 * (a11 + 2.0 * a21 + 2.0 * a31 + a41)
        v2 = v2 + h / 6.0 * (a12 + 2.0 * a22 + 2.0 * a32 + a42)
        q1 = clip(q1, -bmax, bmax)
        if (q1 >= bmax and v1 > 0.0) or (q1 <= -bmax and v1 < 0.0):
            v1 = 0.0 * v1
        t += h
    x[0], x[1], x[2], x[3], x[4], x[5] = q0, q1, q2, v0, v1, v2
    x[6], x[7], x[8] = ua, ub, ug


@njit(**JIT)
def spherical_step_rows(x: np.ndarray, u: np.ndarray, t: float, c: np.ndarray) -> None:
    """:func:`spherical_step` for every row of a batch: ``x`` (B, 9), ``u`` (B, 3), ``c`` (B, SPHERICAL_NC)."""
    for b in range(x.shape[0]):
        spherical_step(x[b], u[b, 0], u[b, 1], u[b, 2], t, c[b])
