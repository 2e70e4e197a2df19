"""A law's model is the nominal plant: never the simulated plant's temperature, load or mismatch.

``model.NAME`` changes the model explicitly, on top of the nominal set.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from smc_control.simulator import Scenario, build, make_law, make_plant, nominal_params, run

R20_OHM = 3.35  # seed 001, Table 1
ALPHA_PER_K = 0.00393  # copper


def _model(law: Any) -> Any:
    """The law's nominal model (EgrNominalModel: r_ohm; SeaNominalModel: a_m2, a_m3)."""
    return law.context.model


def _params(plant: Any) -> Any:
    return plant.params


def _nominal(plant: Any) -> Any:
    return nominal_params(plant)


def test_law_model_at_100_degc_is_the_20_degc_resistance() -> None:
    plant = make_plant("egr", {"temperature_c": 100.0, "load_torque_nm": 0.025})
    law = make_law("super_twisting", plant=plant)
    assert _params(plant).resistance_ohm() == pytest.approx(R20_OHM * (1.0 + ALPHA_PER_K * 80.0))
    assert _model(law).r_ohm == pytest.approx(R20_OHM)
    assert _nominal(plant).temperature_c == 20.0
    assert _nominal(plant).load_torque_nm == 0.0


def test_model_scope_sets_the_model_explicitly() -> None:
    plant = make_plant("egr", {"temperature_c": 100.0})
    law = make_law("super_twisting", plant=plant, model_overrides={"temperature_c": 100.0})
    assert _model(law).r_ohm == pytest.approx(R20_OHM * (1.0 + ALPHA_PER_K * 80.0))
    # a plant mismatch stays with the plant: the model keeps the nominal value
    plant = make_plant("egr", {"resistance_20c_ohm": 4.0})
    assert _model(make_law("super_twisting", plant=plant)).r_ohm == pytest.approx(R20_OHM)


def test_nominal_set_is_the_plants_param_set() -> None:
    plant = make_plant("sea", {"param_set": "case2", "enable_de": True, "j_m_kgm2": 3.0})
    law = make_law("pbsmc", plant=plant)
    assert _model(law).a_m3 == pytest.approx(1.0 / 2.1)  # Table 2's J_m, not the plant's 3.0
    # model.NAME applies on top of that set, not of the class defaults (Case 1)
    law = make_law("pbsmc", plant=plant, model_overrides={"b_m_nms": 0.4})
    assert _model(law).a_m2 == pytest.approx(0.4 / 2.1)


def test_batch_model_is_nominal_for_every_scenario() -> None:
    sc = Scenario(plant="egr", law="super_twisting", plant_params={"temperature_c": np.array([20.0, 60.0, 100.0])})
    plant, law, _ = build(sc, batch=3)
    assert np.asarray(_params(plant).resistance_ohm())[2] == pytest.approx(R20_OHM * (1.0 + ALPHA_PER_K * 80.0))
    assert np.all(np.asarray(_model(law).r_ohm) == pytest.approx(R20_OHM))


def test_run_at_100_degc_differs_from_a_law_told_100_degc() -> None:
    hot = {"temperature_c": 100.0}
    base = Scenario(plant="egr", law="super_twisting", config={"surface": "s2"}, duration_s=1.5, plant_params=hot)
    unaware = run(base)
    nominal = run(replace(base, model_params={"temperature_c": 20.0}))
    told = run(replace(base, model_params={"temperature_c": 100.0}))
    np.testing.assert_array_equal(unaware.command, nominal.command)  # the default is the nominal model
    assert not np.array_equal(unaware.command, told.command)
    assert np.max(np.abs(unaware.command - told.command)) > 0.01  # volts: not a rounding difference
