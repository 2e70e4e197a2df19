"""The batch runner: one compiled loop over a grid, in parallel over numba's threads without changing a number."""

from __future__ import annotations

import os

import numba
import numpy as np
import pytest

from smc_control.batch import default_workers, grid, run_batch
from smc_control.simulator import Scenario, run
from smc_msgs_py.schema import ParameterError

GRID = grid({"plant.temperature_c": [20.0, 60.0, 100.0], "plant.load_torque_nm": [0.0, 0.025]})
BASE = Scenario(duration_s=1.5)


def _same_metrics(a: dict, b: dict) -> bool:
    drop = ("wall_s",)
    return {k: v for k, v in a.items() if k not in drop} == {k: v for k, v in b.items() if k not in drop}


def test_threads_give_the_single_thread_result_number_for_number() -> None:
    one, m_one = run_batch(BASE, GRID, workers=1)
    two, m_two = run_batch(BASE, GRID, workers=2)
    assert two.position.shape == one.position.shape == (1501, 1, 6)
    for name in ("position", "velocity", "command", "sliding"):
        assert np.array_equal(getattr(one, name), getattr(two, name)), name
    assert np.array_equal(one.reference, two.reference)
    assert all(_same_metrics(a, b) for a, b in zip(m_one, m_two, strict=True))
    # the grid reached the plants: hotter and loaded scenarios differ from the nominal one
    assert len({round(m["rms_error_rad"], 12) for m in m_one}) == 6
    assert m_two[3]["scenario"] == {"plant.temperature_c": 60.0, "plant.load_torque_nm": 0.025}


def test_a_batch_of_another_plant_runs_as_arrays() -> None:
    result, metrics = run_batch(Scenario(plant="sea", law="pid", trajectory="sea_case1", duration_s=0.3,
                                         plant_params={"enable_de": True}),
                                {"plant.de_amplitude_rad_s2": np.array([0.0, 10.0])}, workers=2)
    assert result.position.shape[2] == 2 and len(metrics) == 2
    assert metrics[0]["rms_error_rad"] != metrics[1]["rms_error_rad"]


def test_each_scenario_of_the_batch_is_its_scalar_run() -> None:
    _, metrics = run_batch(BASE, GRID, workers=2)
    for b in (0, 5):
        point = {k.split(".", 1)[1]: float(v[b]) for k, v in GRID.items()}
        single = run(Scenario(duration_s=1.5, plant_params=point)).metrics()
        for key in ("rms_error_rad", "max_abs_error_rad", "control_energy", "time_response_s"):
            assert metrics[b][key] == pytest.approx(single[key], rel=1e-6, abs=1e-9), key


def test_scenarios_advanced_together_are_each_their_own_run_number_for_number() -> None:
    """The batch loop advances a group of scenarios together, period by period and substep by substep
    (smc_control.closed_loop.INTERLEAVE, four): the six scenarios are a full group and a partial one, and every trace of
    each is its own single run's, to the last bit (no scenario reads another's state or constants)."""
    result, _ = run_batch(BASE, GRID, workers=2)
    for b in range(6):
        point = {k.split(".", 1)[1]: float(v[b]) for k, v in GRID.items()}
        single = run(Scenario(duration_s=1.5, plant_params=point))
        for name in ("position", "velocity", "command", "sliding"):
            assert np.array_equal(getattr(result, name)[:, 0, b], getattr(single, name)[:, 0]), (b, name)


@pytest.mark.parametrize("law", ["pid", "adaptive_smc"])
def test_a_batch_of_a_law_without_a_compiled_loop_is_its_scalar_runs(law: str) -> None:
    """Laws stepped in Python over a batch plant (no compiled closed loop: PID, adaptive SMC): the plant's state is
    read as a copy, not a view the kernel moves on in place (a law that kept a view saw the next step's state:
    0.3127 against 0.3153 rad RMS at 60 degC for PID before)."""
    temps = [20.0, 60.0]
    _, metrics = run_batch(Scenario(law=law, duration_s=1.0), {"plant.temperature_c": np.array(temps)}, workers=1)
    for b, t in enumerate(temps):
        single = run(Scenario(law=law, duration_s=1.0, plant_params={"temperature_c": t})).metrics()
        for key in ("rms_error_rad", "control_energy"):
            assert metrics[b][key] == pytest.approx(single[key], rel=1e-9, abs=1e-12), (t, key)


def test_a_noisy_batch_is_reproducible() -> None:
    base = Scenario(duration_s=0.5, plant_params={"noise_std_rad": 1e-4})
    a, _ = run_batch(base, GRID, workers=2)
    b, _ = run_batch(base, GRID, workers=1)
    assert np.array_equal(a.position, b.position)
    quiet, _ = run_batch(Scenario(duration_s=0.5), GRID, workers=1)
    step = np.diff(a.position - quiet.position, axis=0)
    assert 0.5e-4 < float(np.std(step)) < 5e-4  # the measurements carry the noise


def test_worker_count_is_checked_and_defaults_to_cores() -> None:
    with pytest.raises(ParameterError, match="workers = 0"):
        run_batch(BASE, GRID, workers=0)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    assert default_workers(1) == 1
    assert default_workers(4096) == min(cores, numba.config.NUMBA_NUM_THREADS)
