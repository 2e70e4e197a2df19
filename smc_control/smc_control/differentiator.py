"""Levant's robust exact differentiator of arbitrary order (non-recursive form).

For a signal f with |f^(n+1)| <= L, the order-n differentiator

    z_i' = -lambda_(n-i) L^((i+1)/(n+1)) |z_0 - f|^((n-i)/(n+1)) sign(z_0 - f) + z_(i+1)
    z_n' = -lambda_0 L sign(z_0 - f)

converges in finite time to z_i = f^(i). ``LAMBDAS[n]`` lists (lambda_0, ..., lambda_n),
from the sign term up (Levant 2003; the values of ``shared/notes/models.md`` section 4).

Discretization (a modelling choice, documented here): the homogeneous discrete form of
Livne and Levant with Taylor terms, written as predict-then-correct so that the estimate
returned for a sample refers to that sample's time t_k and already uses it:

    predict  z^-_i(k) = sum_(j=0..n-i) dt^j / j! z_(i+j)(k-1)          (Taylor, dt = t_k - t_(k-1))
    correct  z_i(k)   = z^-_i(k) - dt lambda_(n-i) L^((i+1)/(n+1)) |z^-_0(k) - f_k|^((n-i)/(n+1)) sign(z^-_0(k) - f_k)

It keeps the differentiator's accuracy order (|z_i(k) - f^(i)(t_k)| of order
L dt^(n+1-i) without noise, L^(i/(n+1)) eps^((n+1-i)/(n+1)) with noise of amplitude eps)
and removes the lag a plain Euler step adds. (The first version stepped
z(k+1) = z(k) + dt (correction(z_0(k) - f_k) + ...) and returned z(k+1): an estimate of
t_(k+1) handed out as one of t_k, i.e. a one-period error dt |f^(i+1)| on every z_i, and
a next interval assumed equal to the current one.)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from smc_control.kernels import levant2, levant2_rows
from smc_plant_sim.backend import SCALAR, Ops

__all__ = ["LAMBDAS", "LevantDifferentiator", "differentiator_gains"]

LAMBDAS: dict[int, tuple[float, ...]] = {
    1: (1.1, 1.5),
    2: (1.1, 2.12, 2.0),
    3: (1.1, 3.06, 4.16, 3.0),
    4: (1.1, 4.57, 9.30, 10.03, 5.0),
    5: (1.1, 6.75, 20.26, 32.24, 23.72, 7.0),
}


def differentiator_gains(order: int, lipschitz: Any, lambdas: tuple[float, ...] | None = None) -> list[Any]:
    """The correction gains lambda_(n-i) L^((i+1)/(n+1)), i = 0..n, of the order-n differentiator."""
    lam = lambdas if lambdas is not None else LAMBDAS[order]
    return [lam[order - i] * lipschitz ** ((i + 1) / (order + 1)) for i in range(order + 1)]


class LevantDifferentiator:
    """Order-``order`` differentiator of one signal (a float or a (B,) array).

    lipschitz: L, the bound of |f^(order+1)| (unit of f per s^(order+1)).
    """

    def __init__(self, order: int = 2, lipschitz: Any = 1.0, ops: Ops = SCALAR,
                 lambdas: tuple[float, ...] | None = None) -> None:
        if order not in LAMBDAS and lambdas is None:
            raise ValueError(f"differentiator order = {order}: accepted 1 to 5 (or give lambdas)")
        lam = lambdas if lambdas is not None else LAMBDAS[order]
        if len(lam) != order + 1:
            raise ValueError(f"differentiator order {order} needs {order + 1} lambdas, got {len(lam)}")
        self.order = order
        self.ops = ops
        self.lambdas = tuple(lam)
        self.lipschitz = lipschitz
        self.z: list[Any] = [0.0] * (order + 1)
        self.initialized = False
        self._factorials = [1.0 / math.factorial(j) for j in range(order + 2)]
        if order == 2:
            self.update = self._update2  # type: ignore[method-assign]  # the same step, one call less


    @property
    def lipschitz(self) -> Any:
        return self._lipschitz

    @lipschitz.setter
    def lipschitz(self, value: Any) -> None:
        n = self.order
        self._lipschitz = value
        # gain of each correction term: lambda_(n-i) L^((i+1)/(n+1)), and its exponent
        self._gains = differentiator_gains(n, value, self.lambdas)
        self._powers = [(n - i) / (n + 1) for i in range(n + 1)]

    def reset(self, value: Any, derivatives: tuple[Any, ...] = ()) -> None:
        """Start at ``value`` with the given derivatives (zero where not given)."""
        z = [value, *list(derivatives)[: self.order]]
        z += [0.0 * value] * (self.order + 1 - len(z))
        self.z = z
        self.initialized = True

    def state(self) -> tuple[Any, ...]:
        return tuple(self.z)

    def load_state(self, z: tuple[Any, ...]) -> None:
        if len(z) < 1:
            return
        self.reset(z[0], tuple(z[1:]))

    def update(self, f: Any, dt_s: float) -> tuple[Any, ...]:
        """Feed one sample of f taken ``dt_s`` after the previous one; return (z_0..z_n),
        the estimates of f and its derivatives at this sample's time."""
        if not self.initialized:
            self.reset(f)
            return tuple(self.z)
        return self._update_any(f, dt_s)  # order 2 objects step through _update2 instead (bound at init)

    def _update_any(self, f: Any, dt_s: float) -> tuple[Any, ...]:
        """The predict-correct step of the module docstring, for any order."""
        ops = self.ops
        z = self.z
        n = self.order
        fact = self._factorials
        # predict: Taylor step of the chain of integrators over dt_s
        pred = []
        for i in range(n + 1):
            acc = z[i]
            h = dt_s
            for j in range(1, n + 1 - i):
                acc = acc + h * fact[j] * z[i + j]
                h = h * dt_s
            pred.append(acc)
        # correct with the new sample
        err = pred[0] - f
        mag = abs(err)
        sgn = ops.sign(err)
        new = []
        for i in range(n + 1):
            p = self._powers[i]
            corr = -self._gains[i] * (mag**p if p > 0.0 else 1.0) * sgn
            new.append(pred[i] + dt_s * corr)
        self.z = new
        return tuple(new)

    def _update2(self, f: Any, dt_s: float) -> tuple[Any, ...]:
        """:meth:`_update_any` for order 2 (what every law runs), as the compiled kernel
        :func:`smc_control.kernels.levant2` (with c = cbrt(err), |err|^(2/3) sign(err) = c |c| and
        |err|^(1/3) sign(err) = c: one cube root instead of two powers). Equal to the general form to
        rounding (tests/test_differentiator.py)."""
        if not self.initialized:
            self.reset(f)
            return tuple(self.z)
        z0, z1, z2 = self.z
        g0, g1, g2 = self._gains
        if self.ops.is_batch:
            shape = np.shape(f) or np.shape(z0)
            rows = [np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=float), shape))
                    for v in (z0, z1, z2, f, g0, g1, g2)]
            new: tuple[Any, ...] = levant2_rows(*rows[:4], float(dt_s), *rows[4:])
        else:
            new = levant2(z0, z1, z2, float(f), float(dt_s), g0, g1, g2)
        self.z = list(new)
        return new
