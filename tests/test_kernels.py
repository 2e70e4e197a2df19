"""The compiled kernels: the closed loop equals the objects' loop, and NUMBA_DISABLE_JIT=1 gives the same run."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from smc_control.simulator import Scenario, build, run, simulate

SHORT = 0.6
CASES = [("super_twisting", "s2"), ("twisting", "s1"), ("twisting", "s2"), ("quasi_continuous", "s1"),
         ("quasi_continuous", "s2"), ("smc", "s2")]


def _object_loop(sc: Scenario, n: int, python_law: bool) -> np.ndarray:
    """The period loop of smc_control.simulator written out on the objects (measure, law step, plant step);
    ``python_law``: the law steps through its Python implementation (the batch and multi-joint path)
    instead of its kernel."""
    plant, law, traj = build(sc)
    if python_law:
        law._kp = None
        law.step = law._step_one
    rows = []
    for k in range(n):
        t = k * sc.dt_s
        m = plant.measure()
        out = law.step(t, m.position, traj.sample(t), sc.dt_s)
        rows.append((m.position[0], m.velocity[0], out.command[0], out.sliding[0]))
        if k < n - 1:
            plant.step(out.command, sc.dt_s)
    return np.asarray(rows)


@pytest.mark.parametrize(("law", "surface"), CASES)
def test_the_compiled_closed_loop_is_the_objects_loop(law: str, surface: str) -> None:
    sc = Scenario(law=law, config={"surface": surface}, duration_s=SHORT,
                  plant_params={"encoder_counts_per_rev": 65536})
    plant, law_obj, traj = build(sc)
    assert law_obj.kernel_params() is not None  # this run goes through the compiled loop
    r = simulate(plant, law_obj, traj, SHORT, sc.dt_s)
    got = np.column_stack([r.position[:, 0], r.velocity[:, 0], r.command[:, 0], r.sliding[:, 0]])
    for python_law in (False, True):
        ref = _object_loop(sc, r.t_s.size, python_law)
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12)
    assert np.ptp(ref[:, 0]) > 0.1  # the valve moved: the comparison is not between two rests


def test_the_plant_and_law_keep_their_states_after_a_compiled_run() -> None:
    sc = Scenario(duration_s=0.3)
    plant, law, traj = build(sc)
    simulate(plant, law, traj, 0.3, sc.dt_s)
    assert plant.t_s == pytest.approx(0.3)
    assert plant.state[0] > 0.01 and law.diffs[0].initialized
    assert law.integrator[0] != 0.0


_PRINT_RUN = ("import json; from smc_control.simulator import Scenario, run; "
              f"r = run(Scenario(duration_s={SHORT})); "
              "print(json.dumps([r.position[:, 0].tolist(), r.command[:, 0].tolist()]))")


def test_numba_disable_jit_gives_the_same_run() -> None:
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, "-c", _PRINT_RUN], env=env, capture_output=True, text=True, check=True,
                         timeout=300)
    position, command = (np.asarray(a) for a in json.loads(out.stdout))
    r = run(Scenario(duration_s=SHORT))
    np.testing.assert_allclose(position, r.position[:, 0], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(command, r.command[:, 0], rtol=1e-12, atol=1e-12)
    assert np.ptp(position) > 0.1


_PRINT_METRICS = ("import json; from smc_control.simulator import Scenario, run; "
                  "m = run(Scenario(duration_s=3.0)).metrics(); m.pop('wall_s'); print(json.dumps(m))")


def _flat(value: object, prefix: str = "") -> dict[str, object]:
    if isinstance(value, dict):
        return {k: v for key, item in value.items() for k, v in _flat(item, f"{prefix}/{key}").items()}
    if isinstance(value, list):
        return {k: v for i, item in enumerate(value) for k, v in _flat(item, f"{prefix}[{i}]").items()}
    return {prefix: value}


def test_numba_disable_jit_gives_the_same_metrics() -> None:
    """The metrics kernel (smc_control.metrics) as plain Python: every metric, per segment too, as compiled."""
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, "-c", _PRINT_METRICS], env=env, capture_output=True, text=True,
                         check=True, timeout=300)
    plain = json.loads(out.stdout)
    compiled = json.loads(subprocess.run([sys.executable, "-c", _PRINT_METRICS], capture_output=True, text=True,
                                         check=True, timeout=300).stdout)
    assert _flat(plain).keys() == _flat(compiled).keys()
    for key, value in _flat(plain).items():  # the two runs differ by rounding (the run's own test: 1e-12)
        want = _flat(compiled)[key]
        assert value == want if not isinstance(want, float) else value == pytest.approx(want, rel=1e-9), key
    assert plain["segments"] and plain["time_response_s"] is not None and plain["command_chattering"] > 0.0


_PRINT_PLANT_RUN = ("import json, sys; from smc_control.simulator import Scenario, run; "
                    "r = run(Scenario(plant=sys.argv[1], law=sys.argv[2], trajectory='staircase', duration_s=0.5, "
                    "plant_params={'enable_disturbance': True})); "
                    "print(json.dumps([r.position.tolist(), r.command.tolist()]))")


@pytest.mark.parametrize(("plant", "law"), [("sea", "pid"), ("spherical", "smc")])
def test_numba_disable_jit_gives_the_same_plant_run(plant: str, law: str) -> None:
    """The SEA and spherical plant kernels (smc_plant_sim.sea_kernel, .spherical_kernel) as plain Python."""
    runs = []
    for env in (dict(os.environ, NUMBA_DISABLE_JIT="1"), dict(os.environ)):
        out = subprocess.run([sys.executable, "-c", _PRINT_PLANT_RUN, plant, law], env=env, capture_output=True,
                             text=True, check=True, timeout=300)
        runs.append([np.asarray(a) for a in json.loads(out.stdout)])
    (pos_plain, cmd_plain), (pos, cmd) = runs
    # sin and cos round differently by an ulp now and then (the laws' differentiators amplify that in the command)
    np.testing.assert_allclose(pos_plain, pos, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(cmd_plain, cmd, rtol=1e-9, atol=1e-9)
    assert np.ptp(pos[:, 0]) > 0.01  # the plant moved
