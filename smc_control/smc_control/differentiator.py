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

from typing import Any

import numpy as np

from smc_control.kernels import levant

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
    """Order-``order`` differentiator of one signal: a float wrapper on the compiled step
    :func:`smc_control.kernels.levant`, the one the laws' kernels run.

    lipschitz: L, the bound of |f^(order+1)| (unit of f per s^(order+1)).
    """

    def __init__(self, order: int = 2, lipschitz: float = 1.0, lambdas: tuple[float, ...] | None = None) -> None:
        if order not in LAMBDAS and lambdas is None:
            raise ValueError(f"differentiator order = {order}: accepted 1 to 5 (or give lambdas)")
        lam = lambdas if lambdas is not None else LAMBDAS[order]
        if len(lam) != order + 1:
            raise ValueError(f"differentiator order {order} needs {order + 1} lambdas, got {len(lam)}")
        self.order = order
        self.lambdas = tuple(lam)
        self._st = np.zeros(7)  # z_0..z_5 and the started flag (the kernel's layout)
        self._gains = np.zeros(6)
        self.lipschitz = lipschitz

    @property
    def lipschitz(self) -> float:
        return self._lipschitz

    @lipschitz.setter
    def lipschitz(self, value: float) -> None:
        self._lipschitz = value
        self._gains[: self.order + 1] = differentiator_gains(self.order, value, self.lambdas)

    @property
    def initialized(self) -> bool:
        return bool(self._st[6] > 0.0)

    @initialized.setter
    def initialized(self, value: bool) -> None:
        self._st[6] = float(value)

    @property
    def z(self) -> list[float]:
        return self._st[: self.order + 1].tolist()

    def reset(self, value: float, derivatives: tuple[float, ...] = ()) -> None:
        """Start at ``value`` with the given derivatives (zero where not given)."""
        z = [value, *list(derivatives)[: self.order]]
        self._st[:6] = 0.0
        self._st[: len(z)] = z
        self._st[6] = 1.0

    def state(self) -> tuple[float, ...]:
        return tuple(self.z)

    def load_state(self, z: tuple[float, ...]) -> None:
        if len(z) < 1:
            return
        self.reset(z[0], tuple(z[1:]))

    def update(self, f: float, dt_s: float) -> tuple[float, ...]:
        """Feed one sample of f taken ``dt_s`` after the previous one; return (z_0..z_n),
        the estimates of f and its derivatives at this sample's time."""
        levant(self._st, 0, self.order, float(f), float(dt_s), self._gains, 0)
        return tuple(self.z)
