"""The compiled kernels: the closed loop equals the objects' loop, and NUMBA_DISABLE_JIT=1 gives the same run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from smc_control.simulator import Scenario, build, run, simulate

SHORT = 0.6
CASES = [("super_twisting", "s2"), ("twisting", "s1"), ("twisting", "s2"), ("quasi_continuous", "s1"),
         ("quasi_continuous", "s2"), ("smc", "s2"), ("adaptive_super_twisting", "s2"), ("adaptive_smc", "s2")]


def _object_loop(sc: Scenario, n: int) -> np.ndarray:
    """The period loop of smc_control.simulator written out on the objects (measure, law step, plant step): the
    nodes' path, one kernel call per object and period."""
    plant, law, traj = build(sc)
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
    assert law_obj.loop_params() is not None  # this run goes through the compiled loop
    r = simulate(plant, law_obj, traj, SHORT, sc.dt_s)
    got = np.column_stack([r.position[:, 0], r.velocity[:, 0], r.command[:, 0], r.sliding[:, 0]])
    ref = _object_loop(sc, r.t_s.size)
    np.testing.assert_array_equal(got, ref)
    assert np.ptp(ref[:, 0]) > 0.1  # the valve moved: the comparison is not between two rests


def test_the_plant_and_law_keep_their_states_after_a_compiled_run() -> None:
    sc = Scenario(duration_s=0.3)
    plant, law, traj = build(sc)
    simulate(plant, law, traj, 0.3, sc.dt_s)
    assert plant.t_s == pytest.approx(0.3)
    assert plant.state[0] > 0.01 and law.velocity_estimate()[0] != 0.0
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


PLANT_LAWS = [("sea", "pid"), ("sea", "pbsmc"), ("sea", "backstepping"), ("spherical", "smc"),
              ("spherical", "super_twisting"), ("spherical", "adaptive_smc"), ("spherical", "adaptive_super_twisting"),
              ("spherical", "pid"), ("egr", "pid"), ("egr", "adaptive_smc")]
_PRINT_PLANT_RUNS = ("import json, sys; from smc_control.simulator import Scenario, run; "
                     f"cases = {PLANT_LAWS!r}; "
                     "rs = [run(Scenario(plant=p, law=law, trajectory='staircase', duration_s=0.5, "
                     "plant_params={} if p == 'egr' else {'enable_disturbance': True})) for p, law in cases]; "
                     "print(json.dumps([[r.position.tolist(), r.command.tolist()] for r in rs]))")


def test_numba_disable_jit_gives_the_same_plant_runs() -> None:
    """Every plant and law kernel (smc_plant_sim.kernels.sea, .spherical, the SEA laws', the PID's, the
    multi-joint and adaptive laws' of smc_control.kernels) as plain Python: the same runs as compiled."""
    runs = []
    for env in (dict(os.environ, NUMBA_DISABLE_JIT="1"), dict(os.environ)):
        out = subprocess.run([sys.executable, "-c", _PRINT_PLANT_RUNS], env=env, capture_output=True, text=True,
                             check=True, timeout=600)
        runs.append(json.loads(out.stdout))
    for case, plain, compiled in zip(PLANT_LAWS, *runs, strict=True):
        (pos_plain, cmd_plain), (pos, cmd) = ([np.asarray(a) for a in run] for run in (plain, compiled))
        # sin, cos and cbrt round differently by an ulp now and then, and the differentiators' sign term amplifies
        # that (the PID on the spherical motor: 3e-15 N m at the 12th period, 2e-5 N m after 0.5 s, 3e-7 relative in
        # position): the first 100 periods agree to rounding, the rest within the amplified rounding
        np.testing.assert_allclose(cmd_plain[:100], cmd[:100], rtol=1e-9, atol=1e-9, err_msg=str(case))
        np.testing.assert_allclose(pos_plain, pos, rtol=1e-6, atol=1e-9, err_msg=str(case))
        np.testing.assert_allclose(cmd_plain, cmd, rtol=1e-4, atol=1e-4, err_msg=str(case))
        assert np.ptp(pos[:, 0]) > 0.01, case  # the plant moved


def test_kernels_without_numba_runtime_compile_as_such() -> None:
    """``borrowed`` (the one use of numba's private ``_nrt`` option) still works with the installed numba: the option
    is known to numba's CPU target, a borrowed kernel runs on arrays, has the runtime off, and one that allocates an
    array is refused (so the option is not silently ignored). The project's borrowed kernels carry it."""
    from numba import njit
    from numba.core import cpu, errors

    from smc_control import closed_loop, kernels
    from smc_plant_sim.kernels import common, egr

    assert hasattr(cpu.CPUTargetOptions, "_nrt"), "numba lost its _nrt option: see smc_plant_sim.kernels.common"

    def bump(x: np.ndarray) -> None:
        x[0] += 1.0

    def allocate(n: int) -> np.ndarray:
        return np.zeros(n)

    kernel = common.borrowed(bump, cache=False)
    x = np.zeros(2)
    kernel(x)
    assert x.tolist() == [1.0, 0.0]
    assert kernel.targetoptions["_nrt"] is False
    assert njit(cache=False)(allocate)(3).shape == (3,)
    with pytest.raises(errors.TypingError):
        common.borrowed(allocate, cache=False)(3)
    for k in (egr.egr_step, egr.egr_substep, kernels.law_step, kernels.family_step, kernels.reach):
        assert k.targetoptions["_nrt"] is False, k
    run_one, run_batch = closed_loop.egr_loops(kernels.REACH_SUPER_TWISTING, 2)
    assert run_one.targetoptions["_nrt"] is False and run_batch.targetoptions["parallel"]


def test_numba_private_options_are_named_in_one_module() -> None:
    """``_nrt`` appears in the product's sources only in smc_plant_sim/kernels/common.py."""
    root = Path(__file__).resolve().parents[1]
    users = [str(f.relative_to(root)) for pkg in ("smc_msgs_py", "smc_plant_sim", "smc_control")
             for f in sorted((root / pkg / pkg).rglob("*.py")) if "_nrt" in f.read_text()]
    assert users == ["smc_plant_sim/smc_plant_sim/kernels/common.py"]


def test_reaching_law_ids_are_the_named_constants() -> None:
    """REACHING maps every reaching law to its own ``REACH_*`` constant, which the kernels compare."""
    from smc_control import kernels

    named = {name: value for name, value in vars(kernels).items() if name.startswith("REACH_")}
    ids = list(kernels.REACHING.values())
    assert sorted(ids) == sorted(named.values())
    assert len(set(ids)) == len(named) == len(kernels.REACHING)
    assert set(kernels.INTEGRATING) <= set(named.values())
