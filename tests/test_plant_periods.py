"""A plant stepped by uneven periods (as the nodes step it: to each command's arrival, then to the tick) equals the
same plant whose constants are built afresh for every period: the per-period update changes nothing but cost."""

from __future__ import annotations

import numpy as np
import pytest

from smc_plant_sim.plants.egr import EgrPlant
from smc_plant_sim.plants.sea import SeaPlant
from smc_plant_sim.plants.spherical import SphericalPlant


@pytest.mark.parametrize(("make", "u"), [(EgrPlant, (2.5,)), (SeaPlant, (0.8,)), (SphericalPlant, (0.02, -0.01, 0.03))])
def test_uneven_periods_equal_constants_built_each_period(make: type, u: tuple[float, ...]) -> None:
    periods = np.random.default_rng(3).uniform(0.05e-3, 1.9e-3, 400)
    a, b = make(), make()
    for dt in periods:
        a.step(u, float(dt))
        b._dt_cached = -1.0   # b builds every constant for this period, as before the per-period update
        b.step(u, float(dt))
    assert a.t_s == pytest.approx(b.t_s)
    np.testing.assert_array_equal(np.asarray(a.state, dtype=float), np.asarray(b.state, dtype=float))
    assert np.any(np.abs(np.asarray(a.state, dtype=float)) > 1e-6)   # the plant moved
