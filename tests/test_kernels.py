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
