"""Levant's differentiator: accuracy orders with sampling and with noise, batch = scalar.

Expectations come from the theory (``shared/notes/models.md`` section 4): for a signal with
|f^(n+1)| <= L sampled every tau, after convergence |z_i - f^(i)| <= mu_i L tau^(n+1-i);
with measurement noise of amplitude eps, |z_i - f^(i)| <= mu_i L^(i/(n+1)) eps^((n+1-i)/(n+1)).
The constants mu_i are not published for this discretization: the bounds below are the
measured constants with a margin of about 3 (they grow with the order, as Levant's do).
The order itself is checked without any constant: halving tau must divide the error
of z_i by about 2^(n+1-i).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from smc_control.differentiator import LAMBDAS, LevantDifferentiator, differentiator_gains

# measured max over i of mu_i (dt = 1 ms, f = sin) times about 3
MU_BOUND = {1: 7.0, 2: 12.0, 3: 60.0, 4: 1200.0, 5: 4.0e4}


def _worst_errors(order: int, dt: float, omega: float, *, t_end: float, t_from: float, eps: float = 0.0,
                  seed: int = 0) -> tuple[np.ndarray, float]:
    """Max |z_i - f^(i)| over [t_from, t_end] for f = sin(omega t) (+ uniform noise in [-eps, eps])."""
    lip = omega ** (order + 1)
    diff = LevantDifferentiator(order=order, lipschitz=lip)
    rng = np.random.default_rng(seed)
    n_steps = round(t_end / dt)
    noise = rng.uniform(-eps, eps, n_steps) if eps > 0.0 else np.zeros(n_steps)
    worst = np.zeros(order + 1)
    k_from = round(t_from / dt)
    for k in range(n_steps):
        t = k * dt
        z = diff.update(math.sin(omega * t) + noise[k], dt)
        if k >= k_from:
            exact = [omega**i * math.sin(omega * t + i * math.pi / 2.0) for i in range(order + 1)]
            worst = np.maximum(worst, np.abs(np.asarray(z) - exact))
    return worst, lip


@pytest.mark.parametrize("order", [1, 2, 3, 4, 5])
def test_accuracy_is_of_order_l_tau_power(order: int) -> None:
    omega = 5.0  # L = omega^(n+1): errors stay far above float rounding up to order 5
    dt = 1.0e-3
    worst, lip = _worst_errors(order, dt, omega, t_end=6.0, t_from=4.0)
    for i in range(order + 1):
        scale = lip * dt ** (order + 1 - i)
        assert worst[i] <= MU_BOUND[order] * scale, f"z_{i}: {worst[i]:.3e} > {MU_BOUND[order]} L tau^{order + 1 - i}"


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_halving_the_period_divides_the_error_by_two_to_the_order(order: int) -> None:
    omega = 5.0
    coarse, _ = _worst_errors(order, 1.0e-3, omega, t_end=6.0, t_from=4.0)
    fine, _ = _worst_errors(order, 0.5e-3, omega, t_end=6.0, t_from=4.0)
    for i in range(order + 1):
        expected = 2.0 ** (order + 1 - i)
        ratio = coarse[i] / fine[i]
        assert 0.75 * expected <= ratio <= 1.33 * expected, f"z_{i}: error ratio {ratio:.2f}, theory {expected:g}"


def test_estimates_refer_to_the_sample_time_not_the_next_one() -> None:
    # A one-period shift would leave an error tau |f'| = 1e-3 on z_0; the theory allows L tau^2.
    worst, _ = _worst_errors(1, 1.0e-3, 1.0, t_end=8.0, t_from=4.0)
    assert worst[0] < 1.0e-5


@pytest.mark.parametrize("order", [1, 2, 3])
@pytest.mark.parametrize("eps", [1.0e-5, 1.0e-3])
def test_noise_error_is_of_order_l_eps_power(order: int, eps: float) -> None:
    # L = 1 and tau = 1 ms: L tau^(n+1) <= 1e-6 is below the noise term for these eps
    worst, lip = _worst_errors(order, 1.0e-3, 1.0, t_end=16.0, t_from=10.0, eps=eps, seed=order)
    for i in range(order + 1):
        scale = lip ** (i / (order + 1)) * eps ** ((order + 1 - i) / (order + 1))
        assert worst[i] <= 10.0 * scale, f"z_{i}: {worst[i]:.3e} > 10 L^(i/(n+1)) eps^((n+1-i)/(n+1))"


def test_noise_error_grows_with_the_theory_exponent() -> None:
    small, _ = _worst_errors(2, 1.0e-3, 1.0, t_end=16.0, t_from=10.0, eps=1.0e-5, seed=3)
    large, _ = _worst_errors(2, 1.0e-3, 1.0, t_end=16.0, t_from=10.0, eps=64.0e-5, seed=3)
    # theory: error of z_i scales as eps^((3 - i)/3): 64, 16, 4 for i = 0, 1, 2
    for i, expected in enumerate((64.0, 16.0, 4.0)):
        ratio = large[i] / small[i]
        assert expected / 2.5 <= ratio <= expected * 2.5, f"z_{i}: ratio {ratio:.1f}, theory {expected:g}"


def test_converges_in_finite_time_from_a_wrong_start() -> None:
    diff = LevantDifferentiator(order=2, lipschitz=8.0)
    dt = 1.0e-3
    errors = []
    for k in range(6000):
        t = k * dt
        z = diff.update(math.sin(2.0 * t), dt)  # starts with z1 = z2 = 0, true 2 and 0
        errors.append(abs(z[1] - 2.0 * math.cos(2.0 * t)))
    assert errors[1] > 1.0  # wrong at first
    assert max(errors[3000:]) < 8.0 * 20.0 * dt**2  # then within the sampling accuracy


def _general_step(z: list[float], f: float, dt: float, gains: list[float]) -> list[float]:
    """The module docstring's predict-correct step for any order, written out here in plain Python."""
    n = len(z) - 1
    pred = [sum(dt**j / math.factorial(j) * z[i + j] for j in range(n + 1 - i)) for i in range(n + 1)]
    err = pred[0] - f
    sgn = (err > 0.0) - (err < 0.0)
    return [pred[i] - dt * gains[i] * abs(err) ** ((n - i) / (n + 1)) * sgn for i in range(n + 1)]


@pytest.mark.parametrize("order", [2, 3])
def test_the_compiled_step_is_the_general_form(order: int) -> None:
    """The kernel's step (order 2: the written-out form with one cube root; other orders: its loop) against the
    general form, on a signal with noise and jumps (every branch of sign and magnitude), one step at a time."""
    diff = LevantDifferentiator(order=order, lipschitz=2.0e4)
    gains = differentiator_gains(order, 2.0e4)
    rng = np.random.default_rng(3)
    dt = 1.0e-3
    for k in range(3000):
        t = k * dt
        f = math.sin(7.0 * t) + (0.3 if (k // 500) % 2 else 0.0) + 1e-4 * rng.standard_normal()
        before = list(diff.state())
        z = diff.update(f, dt)
        if k == 0:
            continue
        ref = _general_step(before, f, dt, gains)
        for i in range(order + 1):
            assert z[i] == pytest.approx(ref[i], rel=1e-12, abs=1e-9 * 10.0**i), (k, i)


def test_state_round_trip_and_reset() -> None:
    a = LevantDifferentiator(order=2, lipschitz=10.0)
    for k in range(100):
        a.update(math.sin(k * 1.0e-3), 1.0e-3)
    b = LevantDifferentiator(order=2, lipschitz=10.0)
    b.load_state(a.state())
    assert b.update(math.sin(0.1), 1.0e-3) == a.update(math.sin(0.1), 1.0e-3)
    b.reset(2.0, (3.0,))
    assert b.state() == (2.0, 3.0, 0.0)
    # a shorter law's state loads into a longer differentiator, padded with zeros
    c = LevantDifferentiator(order=3, lipschitz=1.0)
    c.load_state((1.0, 2.0))
    assert c.state() == (1.0, 2.0, 0.0, 0.0)


def test_lambda_table_and_validation() -> None:
    assert all(len(v) == n + 1 for n, v in LAMBDAS.items())
    assert all(v[0] == 1.1 for v in LAMBDAS.values())
    with pytest.raises(ValueError, match="order"):
        LevantDifferentiator(order=6)
    with pytest.raises(ValueError, match="lambdas"):
        LevantDifferentiator(order=2, lambdas=(1.1, 1.5))
