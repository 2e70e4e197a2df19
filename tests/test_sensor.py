"""The position sensor (smc_plant_sim.sensor): encoder counts, noise, delay; the bench preset; one name from
``smc sim --param`` to the plant node."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from smc_control import bags
from smc_control.simulator import Scenario, build, make_plant, run, simulate
from smc_msgs_py.schema import ParameterError
from smc_plant_sim.plant_schema import plant_parameter_specs
from smc_plant_sim.plants.egr import EGR_PARAM_SETS, EgrParams, EgrPlant

DT = 1.0e-3


def _readings(plant: EgrPlant, n: int, volts: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """(measured, true) angles over n periods of a constant voltage (the valve opening)."""
    got, true = [], []
    for _ in range(n):
        got.append(plant.measure().position[0])
        true.append(plant.state[0])
        plant.step((volts,), DT)
    return np.array(got), np.array(true)


def test_the_ideal_sensor_reads_the_true_angle() -> None:
    got, true = _readings(EgrPlant(), 300)
    assert np.array_equal(got, true) and np.ptp(true) > 0.1


@pytest.mark.parametrize("delay", [1, 3])
def test_a_delayed_sensor_reads_the_angle_d_samples_late(delay: int) -> None:
    got, true = _readings(EgrPlant(EgrParams(sensor_delay_samples=delay)), 300)
    assert np.array_equal(got[delay:], true[:-delay])
    assert np.all(got[:delay] == true[0])  # the first sample fills the delay line
    # reset empties it: the same readings again
    plant = EgrPlant(EgrParams(sensor_delay_samples=delay))
    first, _ = _readings(plant, 50)
    plant.reset()
    again, _ = _readings(plant, 50)
    assert np.array_equal(first, again)


def test_encoder_noise_and_delay_compose_in_that_order() -> None:
    """The delayed reading of a noisy encoder is the undelayed one, d samples late (same seed)."""
    counts, std = 4096, 2.0e-3
    now, _ = _readings(EgrPlant(EgrParams(encoder_counts_per_rev=counts, noise_std_rad=std), seed=3), 200)
    late, true = _readings(EgrPlant(EgrParams(encoder_counts_per_rev=counts, noise_std_rad=std,
                                              sensor_delay_samples=2), seed=3), 200)
    assert np.array_equal(late[2:], now[:-2])
    res = 2.0 * math.pi / counts
    assert np.allclose(now / res, np.round(now / res), atol=1e-9)  # on the encoder's grid after the noise
    assert 0.5 * std < float(np.std(now - true)) < 2.0 * std  # the noise is there (std of noise + rounding)


def test_a_batch_reads_as_its_rows_do_alone() -> None:
    p = EgrParams(encoder_counts_per_rev=1024, sensor_delay_samples=2, temperature_c=np.array([20.0, 100.0]))
    batch = EgrPlant(p, batch=2)
    rows = [EgrPlant(EgrParams(encoder_counts_per_rev=1024, sensor_delay_samples=2, temperature_c=t))
            for t in (20.0, 100.0)]
    for _ in range(200):
        got = batch.measure().position[0]
        assert [r.measure().position[0] for r in rows] == list(got)
        batch.step((3.0,), DT)
        for r in rows:
            r.step((3.0,), DT)
    assert got[0] != got[1]  # the hot valve lags: the rows differ


def test_the_bench_set_is_the_default_plant_read_by_a_12_bit_encoder() -> None:
    bench, default = EGR_PARAM_SETS["bench"], EgrParams()
    assert bench.encoder_counts_per_rev == 4096
    assert {k: v for k, v in bench.as_dict().items() if k != "encoder_counts_per_rev"} == \
        {k: v for k, v in default.as_dict().items() if k != "encoder_counts_per_rev"}
    got, true = _readings(EgrPlant(bench), 300)
    count = 2.0 * math.pi / 4096
    assert count == pytest.approx(1.534e-3, abs=1e-6)
    assert np.max(np.abs(got - true)) <= 0.5 * count + 1e-15 and np.max(np.abs(got - true)) > 0.4 * count


def test_sensor_parameters_are_validated_and_named() -> None:
    with pytest.raises(ParameterError, match=r"encoder_counts_per_rev = -1 is outside its range \[0, 1\.67772e\+07\]"):
        EgrParams(encoder_counts_per_rev=-1)
    with pytest.raises(ParameterError, match=r"sensor_delay_samples = 1001 is outside its range \[0, 1000\]"):
        EgrParams(sensor_delay_samples=1001)
    with pytest.raises(ParameterError, match=r"sensor_delay_samples = 1\.5: expected an integer"):
        EgrParams(sensor_delay_samples=1.5)  # type: ignore[arg-type]


def test_one_name_from_smc_sim_to_the_plant_node() -> None:
    """The plant node declares the sensor's fields under their names, with description and range, read-only;
    the offline scenario takes the same names (and the bench set as param_set)."""
    specs, fields, conditions = plant_parameter_specs("egr")
    for name, unit in (("encoder_counts_per_rev", "1/rev"), ("noise_std_rad", "rad"), ("sensor_delay_samples", "")):
        assert name in fields and name not in conditions
        assert specs[name].read_only and specs[name].unit == unit and specs[name].lo == 0
    assert "counts per revolution" in specs["encoder_counts_per_rev"].description()
    plant = make_plant("egr", {"encoder_counts_per_rev": "4096", "sensor_delay_samples": "2"})
    assert (plant.params.encoder_counts_per_rev, plant.params.sensor_delay_samples) == (4096, 2)
    bench_specs, _, _ = plant_parameter_specs("egr", "bench")
    assert bench_specs["encoder_counts_per_rev"].default == 4096


def test_the_offline_run_takes_the_compiled_loop_only_without_noise_and_delay() -> None:
    """The bench encoder runs compiled and matches the object loop's run; a delay goes through the objects (and
    changes the closed loop)."""
    quantized = Scenario(duration_s=0.5, plant_params={"param_set": "bench"})
    compiled = run(quantized)
    plant, law, traj = build(quantized)
    plant._noisy = True  # force the period-by-period loop through plant.measure()
    objects = simulate(plant, law, traj, 0.5, quantized.dt_s)
    np.testing.assert_allclose(compiled.position, objects.position, rtol=0, atol=1e-12)
    np.testing.assert_allclose(compiled.command, objects.command, rtol=1e-9, atol=1e-9)
    delayed = run(Scenario(duration_s=0.5, plant_params={"param_set": "bench", "sensor_delay_samples": 2}))
    assert not np.allclose(delayed.command, compiled.command)


def test_the_plant_node_publishes_what_the_bench_encoder_reads(shared_smc_run: dict[str, Any]) -> None:
    """Through the nodes (smc run, real processes: conftest.py's shared run, ``--param plant.param_set=bench``): with
    the bench set every position on /joint_states is a whole count of the 12-bit encoder, and the valve moved
    across many counts."""
    done = shared_smc_run["done"]
    assert done.returncode == 0, done.stdout + done.stderr
    q = bags.read_joint_states(shared_smc_run["bag"]).position[:, 0]
    counts = q / (2.0 * math.pi / 4096)
    assert q.size > 500 and np.allclose(counts, np.round(counts), atol=1e-6)
    assert np.unique(np.round(counts)).size > 20


# -- the SEA and the spherical motor read their angles through the same sensor ---------------------------------

def _plant_readings(plant_name: str, n: int, **sensor: int | float) -> tuple[np.ndarray, np.ndarray]:
    """(measured, true) positions, shape (n, joints), over n periods of a constant torque that moves every joint."""
    plant = make_plant(plant_name, dict(sensor))
    torque = (5.0,) if plant_name == "sea" else (0.05, 0.03, 0.02)
    got, true = [], []
    for _ in range(n):
        got.append(plant.measure().position)
        true.append(plant.state[0:4:2] if plant_name == "sea" else plant.state[:3])
        plant.step(torque, DT)
    return np.array(got, dtype=float), np.array(true, dtype=float)


@pytest.mark.parametrize("plant_name", ["sea", "spherical"])
def test_the_sea_and_spherical_sensors_are_ideal_by_default(plant_name: str) -> None:
    got, true = _plant_readings(plant_name, 300)
    assert np.array_equal(got, true) and np.all(np.ptp(true, axis=0) > 1e-3)


@pytest.mark.parametrize("plant_name", ["sea", "spherical"])
@pytest.mark.parametrize(("counts", "delay"), [(4096, 0), (1000, 3)])
def test_the_sea_and_spherical_encoders_round_to_a_count_d_samples_late(plant_name: str, counts: int,
                                                                        delay: int) -> None:
    """Closed form: y_k = res round(theta_(k-d) / res), res = 2 pi / counts, on every joint; the first sample
    fills the delay line."""
    got, true = _plant_readings(plant_name, 400, encoder_counts_per_rev=counts, sensor_delay_samples=delay)
    res = 2.0 * math.pi / counts
    expected = res * np.floor(true / res + 0.5)
    assert np.array_equal(got[delay:], expected[:len(expected) - delay])
    assert np.all(got[:delay] == expected[0])
    assert np.max(np.abs(got[delay:] - true[:len(true) - delay])) <= 0.5 * res + 1e-15
    assert len(np.unique(got[:, 0])) > 3  # the joints moved across several counts


@pytest.mark.parametrize("plant_name", ["sea", "spherical"])
def test_the_sea_and_spherical_noise_is_seeded_and_restarts_on_reset(plant_name: str) -> None:
    std = 1.0e-3
    a, true = _plant_readings(plant_name, 300, noise_std_rad=std)
    b, _ = _plant_readings(plant_name, 300, noise_std_rad=std)
    assert np.array_equal(a, b)  # the same seed, the same sequence
    assert 0.7 * std < float(np.std(a - true)) < 1.3 * std


@pytest.mark.parametrize("plant_name", ["sea", "spherical"])
def test_the_sea_and_spherical_nodes_take_the_sensor_under_its_names(plant_name: str) -> None:
    specs, fields, conditions = plant_parameter_specs(plant_name)
    for name in ("encoder_counts_per_rev", "noise_std_rad", "sensor_delay_samples"):
        assert name in fields and name not in conditions and specs[name].read_only
    with pytest.raises(ParameterError, match=r"sensor_delay_samples = 1001 is outside its range \[0, 1000\]"):
        make_plant(plant_name, {"sensor_delay_samples": "1001"})
