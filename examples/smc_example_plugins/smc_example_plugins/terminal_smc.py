"""A nonsingular terminal sliding-mode law: the law ``terminal_smc``.

Y. Feng, X. Yu and Z. Man, "Non-singular terminal sliding mode control of rigid manipulators", Automatica 38(12),
2159-2167, 2002. For the tracking error e = q - r of a joint q'' = f + g u + d (|d| <= D), the sliding variable

    s = e + (1/beta) |e'|^(p/q) sign(e'),      beta > 0,  p > q > 0 odd,  1 < p/q < 2,

and the law (their eq. 11, written for tracking with the plant's nominal model f, g)

    u = g^-1 ( -f + r'' - beta (q/p) |e'|^(2 - p/q) sign(e') - k sw(s) )

give s s' = -(1/beta)(p/q) |e'|^(p/q - 1) (k |s| + d s): while e' != 0 the state reaches s = 0 in finite time for
k > D (e' = 0 off the surface is not an attractor, their Lemma 1), and on s = 0 the error obeys
e' = -(beta |e|)^(q/p) sign(e), so it vanishes in the finite time

    t_s = p / ((p - q) beta^(q/p)) |e(t_r)|^(1 - q/p)

after reaching the surface at t_r. The exponent 2 - p/q lies in (0, 1): no negative power of e' appears
(the singularity of the plain terminal law, s = e' + beta |e|^(q/p) sign e, is avoided). ``sw`` is sign(s), or
sat(s/phi) with a boundary layer phi > 0 (0: sign). e, e' and e'' come from the project's Levant differentiator
on the measured position.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numba import njit

from smc_control.laws.kernel_law import OWN_PARAMS, KernelLaw, estimate, finish, model
from smc_msgs_py.schema import ParameterError, ParamSet, param

__all__ = ["TerminalSmc", "TerminalSmcParams", "terminal_smc_step"]


@dataclass(frozen=True)
class TerminalSmcParams(ParamSet):
    """Gains of the nonsingular terminal SMC (defaults for the example ``dc_motor``)."""

    beta: float = param(20.0, lo=1.0e-6, hi=1.0e6, unit="",
                        doc="beta of s = e + |e'|^(p/q) sign(e') / beta, in (rad/s)^(p/q)/rad")
    p: int = param(5, lo=1, hi=99, unit="1", doc="numerator p of the exponent p/q (odd, q < p < 2 q)")
    q: int = param(3, lo=1, hi=99, unit="1", doc="denominator q of the exponent p/q (odd)")
    gain: float = param(300.0, lo=0.0, hi=1.0e9, unit="rad/s^2",
                        doc="switching gain k, an acceleration (above the disturbance bound D)")
    boundary_layer: float = param(0.02, lo=0.0, hi=1.0e3, unit="rad",
                                  doc="boundary layer phi of sat(s/phi), in units of s (0: sign(s))")

    def check(self) -> None:
        p, q = np.asarray(self.p), np.asarray(self.q)
        if np.any(p % 2 == 0) or np.any(q % 2 == 0) or np.any(p <= q) or np.any(p >= 2 * q):
            raise ParameterError(f"TerminalSmcParams: p = {self.p}, q = {self.q}: both odd with 1 < p/q < 2")


@njit(cache=True, nogil=True, error_model="numpy")
def terminal_smc_step(st: np.ndarray, p: np.ndarray, q: float, r0: float, r1: float, r2: float,
                      dt: float) -> tuple[float, float, float, bool, float, float]:
    """One period of the law on one joint (``p[OWN_PARAMS:]``: beta, p/q, k, phi)."""
    e, de, dde, z0, z1 = estimate(st, p, q, r0, r1, r2, dt)
    beta, ratio, k, phi = p[OWN_PARAMS], p[OWN_PARAMS + 1], p[OWN_PARAMS + 2], p[OWN_PARAMS + 3]
    mag = abs(de)
    sgn = 1.0 if de > 0.0 else (-1.0 if de < 0.0 else 0.0)
    s = e + mag**ratio * sgn / beta
    ds = de + ratio / beta * mag ** (ratio - 1.0) * dde if mag > 0.0 else de
    sign_s = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
    sw = min(1.0, max(-1.0, s / phi)) if phi > 0.0 else sign_s
    f, g = model(p, z0, z1)
    raw = (-f + r2 - beta / ratio * mag ** (2.0 - ratio) * sgn - k * sw) / g
    cmd, sat = finish(st, p, raw, dt)
    return cmd, s, ds, sat, k, beta


class TerminalSmc(KernelLaw):
    """The law ``terminal_smc`` (module docstring): a sliding variable of its own, so any ``surface`` setting."""

    name = "terminal_smc"
    params_type = TerminalSmcParams
    needs_model = True
    reported: ClassVar[tuple[str, ...]] = ("gain", "beta")
    kernel = staticmethod(terminal_smc_step)
    params: TerminalSmcParams

    def gains(self) -> tuple[Any, ...]:
        pr = self.params
        return pr.beta, np.asarray(pr.p, dtype=float) / pr.q, pr.gain, pr.boundary_layer
