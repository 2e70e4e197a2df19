"""The configuration's ``output_limit`` bounds every law's command from its first step (the core, no ROS).

Each law copies its output limits into its kernel's parameters when it is built, so the bound must be in the
law's context before construction (:func:`smc_control.simulator.make_law`); ``smc sim --param output_limit=V``
and the controller node's parameter of the same name go through it.
"""

from __future__ import annotations

import numpy as np
import pytest

from smc_control.simulator import Scenario, make_law, make_plant, run
from smc_msgs_py.schema import ParameterError

CASES = [("egr", law) for law in ("smc", "twisting", "super_twisting", "quasi_continuous", "adaptive_smc",
                                  "adaptive_super_twisting", "pid", "constant")]
CASES += [("sea", law) for law in ("pbsmc", "backstepping", "pid", "constant")]
CASES += [("spherical", law) for law in ("smc", "super_twisting", "pid", "constant")]


@pytest.mark.parametrize(("plant_name", "law_name"), CASES)
def test_every_command_stays_within_the_bound_and_reaches_it(plant_name: str, law_name: str) -> None:
    plant = make_plant(plant_name)
    free = make_law(law_name, plant=plant, overrides={"u": 1.0e3} if law_name == "constant" else None)
    bound = 0.2 * max(abs(free.context.u_min), abs(free.context.u_max))
    law = make_law(law_name, plant=plant, config={"output_limit": bound},
                   overrides={"u": 1.0e3} if law_name == "constant" else None)
    n = law.context.n_joints
    ref = ((1.0, 0.0, 0.0, 0.0),) * n
    position = (0.0,) * len(plant.joint_names)
    peak = max(max(abs(float(c)) for c in law.step(1.0e-3 * i, position, ref, 1.0e-3).command) for i in range(50))
    assert peak == pytest.approx(bound, rel=1e-12)


def test_a_bound_beyond_the_supply_is_refused_naming_it() -> None:
    with pytest.raises(ParameterError, match=r"output_limit = 13: above the plant's own limit 12 .*accepted 0 to 12"):
        make_law("super_twisting", plant=make_plant("egr"), config={"output_limit": 13.0})


def test_the_offline_run_is_bounded_by_the_same_parameter() -> None:
    free = run(Scenario(law="super_twisting", duration_s=2.0))
    bounded = run(Scenario(law="super_twisting", duration_s=2.0, config={"output_limit": 3.0}))
    assert np.max(np.abs(free.command)) == pytest.approx(12.0)
    assert np.max(np.abs(bounded.command)) == pytest.approx(3.0)
