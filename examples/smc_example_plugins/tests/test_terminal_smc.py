"""The law ``terminal_smc`` against the theory of Feng, Yu and Man (2002): on the surface
s = e + |e'|^(p/q) sign(e') / beta the error vanishes in t_s = p / ((p - q) beta^(q/p)) |e_r|^(1 - q/p)."""

from __future__ import annotations

import numpy as np
import pytest

from smc_control.simulator import Scenario, run
from smc_msgs_py.schema import ParameterError


def _run(**law: float) -> object:
    # the plant is its own nominal model (no Coulomb friction, no inductance): the law's compensation is exact
    return run(Scenario(plant="dc_motor", law="terminal_smc", trajectory="step", duration_s=1.0,
                        plant_params={"coulomb_nm": 0.0, "inductance_h": 0.0},
                        model_params={"coulomb_nm": 0.0, "inductance_h": 0.0},
                        law_params={"boundary_layer": 0.0, **law},
                        trajectory_params={"t_step_s": 0.0, "initial_rad": 0.0, "final_rad": 0.5}))


def test_on_the_surface_the_error_vanishes_in_the_terminal_time() -> None:
    beta, p, q = 20.0, 5, 3
    res = _run(beta=beta, p=p, q=q)
    t = res.t_s  # type: ignore[attr-defined]
    s = res.sliding[:, 0]  # type: ignore[attr-defined]
    e = res.position[:, 0] - res.reference[:, 0]  # type: ignore[attr-defined]
    # the reaching phase ends where s enters the band of the sampled sign(s) for good
    reached = int(np.nonzero(np.abs(s) >= 0.05)[0][-1]) + 1
    assert 0 < reached < 100
    e_r = abs(e[reached])
    t_s = p / ((p - q) * beta ** (q / p)) * e_r ** (1.0 - q / p)
    # on the surface |e|^(1 - q/p) falls linearly at (1 - q/p) beta^(q/p)
    during = slice(reached, reached + int(0.8 * t_s / 1e-3))
    theory = np.maximum(e_r ** (1 - q / p) - (1 - q / p) * beta ** (q / p) * (t[during] - t[reached]), 0.0) ** (
        p / (p - q))
    np.testing.assert_allclose(np.abs(e[during]), theory, rtol=0.0, atol=0.01 * e_r)
    # it reaches 1 % of e_r when |e|^(1 - q/p) has fallen to 0.01^(1 - q/p) of its start
    arrived = reached + int(np.argmax(np.abs(e[reached:]) < 0.01 * e_r))
    assert t[arrived] - t[reached] == pytest.approx((1.0 - 0.01 ** (1.0 - q / p)) * t_s, rel=0.03)


def test_the_exponents_must_be_odd_with_a_ratio_between_1_and_2() -> None:
    with pytest.raises(ParameterError, match="odd with 1 < p/q < 2"):
        _run(p=7, q=3)
