"""Plugins from outside the project's tree: a throwaway plant and law installed from a temporary folder (a
dist-info with entry_points.txt on sys.path is what importlib.metadata finds), run through ``smc sim``; and each
kind of bad plugin refused in one line, exit 2, the built-ins unaffected (docs/extending.md)."""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from smc_control import parameters
from smc_control.commands import sim
from smc_control.laws import LAWS
from smc_plant_sim.registry import PLANTS, TRAJECTORIES

PLUGIN = '''
from dataclasses import dataclass
import math
from numba import njit
from smc_msgs_py.schema import ParamSet, param
from smc_plant_sim.kernel_plant import KernelPlant
from smc_control.laws.kernel_law import OWN_PARAMS, KernelLaw, estimate, finish, model


@dataclass(frozen=True)
class MassParams(ParamSet):
    inertia_kg_m2: float = param(0.01, lo=1e-6, hi=10.0, unit="kg m^2", doc="inertia")
    torque_limit_nm: float = param(2.0, lo=0.1, hi=100.0, unit="N m", doc="input bound")


@njit
def mass_step(x, u, c):
    t = min(c[1], max(-c[1], u))
    h = c[2]
    x[0] += h * x[1] + 0.5 * h * h * t * c[0]
    x[1] += h * t * c[0]
    x[2] = t


@njit
def mass_measure(x, c):
    return x[0]


class Mass(KernelPlant):
    name = "mass"
    params_type = MassParams
    joint_names = ("axis",)
    inputs = ("axis_torque",)
    input_unit = "torque"
    state_names = ("theta", "omega", "torque")
    velocity_index, effort_index, n_constants = 1, 2, 3
    kernel_step = staticmethod(mass_step)
    kernel_measure = staticmethod(mass_measure)

    def constant_columns(self, dt_s):
        return {0: 1.0 / self.params.inertia_kg_m2, 1: self.params.torque_limit_nm, 2: dt_s}

    def input_limit(self):
        return self.params.torque_limit_nm

    def linear_model(self, params):
        return 0.0, 0.0, 0.0, 1.0 / params.inertia_kg_m2


@dataclass(frozen=True)
class PdParams(ParamSet):
    kp: float = param(400.0, lo=0.0, hi=1e6, unit="1/s^2", doc="stiffness")
    kd: float = param(40.0, lo=0.0, hi=1e4, unit="1/s", doc="damping")


@njit
def pd_step(st, p, q, r0, r1, r2, dt):
    e, de, dde, z0, z1 = estimate(st, p, q, r0, r1, r2, dt)
    f, g = model(p, z0, z1)
    raw = (-f + r2 - p[OWN_PARAMS] * e - p[OWN_PARAMS + 1] * de) / g
    cmd, sat = finish(st, p, raw, dt)
    return cmd, e, de, sat, p[OWN_PARAMS], p[OWN_PARAMS + 1]


class PdLaw(KernelLaw):
    name = "pd_kernel"
    params_type = PdParams
    reported = ("kp", "kd")
    kernel = staticmethod(pd_step)

    def gains(self):
        return self.params.kp, self.params.kd


@njit
def nan_step(st, p, q, r0, r1, r2, dt):
    cmd, s, ds, sat, ga, gb = pd_step(st, p, q, r0, r1, r2, dt)
    return (math.nan if q > 0.5 else cmd), s, ds, sat, ga, gb


class NanLaw(PdLaw):
    name = "nan_law"
    kernel = staticmethod(nan_step)


from smc_plant_sim.trajectories import SineTrajectory


class SlowSine(SineTrajectory):
    name = "slow_sine"
'''

BAD = {  # module text appended to PLUGIN, entry point, the words the refusal must hold
    "import_error": ("import nowhere_to_be_found_xyz\n", "smc.plants", "broken = {m}:Mass",
                     ["'broken'", "ModuleNotFoundError", "nowhere_to_be_found_xyz"]),
    "bad_unit": ('''
@dataclass(frozen=True)
class VoltParams(MassParams):
    supply: float = param(12.0, lo=0.0, hi=50.0, unit="volts", doc="supply")

class Volt(Mass):
    name = "volt"
    params_type = VoltParams
''', "smc.plants", "volt = {m}:Volt", ["'volt'", "parameter supply", "'volts'"]),
    "bad_range": ('''
@dataclass(frozen=True)
class OpenParams(MassParams):
    gain: float = param(1.0, lo=0.0, unit="1", doc="no upper bound")

class Open(Mass):
    name = "open_range"
    params_type = OpenParams
''', "smc.plants", "open_range = {m}:Open", ["'open_range'", "parameter gain", "range"]),
    "not_compilable": ('''
def helper(x):
    return x

@njit
def bad_step(x, u, c):
    x[0] = helper(u)

class Bad(Mass):
    name = "bad_step"
    kernel_step = staticmethod(bad_step)
''', "smc.plants", "bad_step = {m}:Bad", ["'bad_step'", "kernel_step is not numba-compilable", "helper"]),
    "wrong_shape": ('''
@njit
def short_step(st, p, q, r0, r1, r2, dt):
    e, de, dde, z0, z1 = estimate(st, p, q, r0, r1, r2, dt)
    return -e, e, de, False, 0.0

class Short(PdLaw):
    name = "short"
    kernel = staticmethod(short_step)
''', "smc.laws", "short = {m}:Short", ["'short'", "expected 6 values"]),
    "not_a_law": ("", "smc.laws", "not_a_law = {m}:Mass", ["'not_a_law'", "not a subclass", "KernelLaw"]),
}


def _install(root: Path, dist: str, module: str, text: str, entries: dict[str, list[str]]) -> None:
    (root / f"{module}.py").write_text(text)
    info = root / f"{dist}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("".join(f"[{group}]\n" + "\n".join(lines) + "\n"
                                                   for group, lines in entries.items()))


def _reload() -> None:
    for table in (PLANTS, LAWS, TRAJECTORIES):
        table.reload()
    parameters._specs.cache_clear()


@pytest.fixture
def plugin_root(tmp_path: Path) -> Iterator[Path]:
    """A folder on sys.path for throwaway plugins; the registries read again before and after."""
    sys.path.insert(0, str(tmp_path))
    before = set(sys.modules)
    try:
        yield tmp_path
    finally:
        sys.path.remove(str(tmp_path))
        for name in set(sys.modules) - before:
            if name.startswith("throwaway_"):
                del sys.modules[name]
        _reload()


def test_a_throwaway_plugin_from_a_temporary_folder_runs_compiled_in_smc_sim(plugin_root: Path,
                                                                            capsys: pytest.CaptureFixture[str]) -> None:
    _install(plugin_root, "throwaway-plugin", "throwaway_good", PLUGIN,
             {"smc.plants": ["mass = throwaway_good:Mass"], "smc.laws": ["pd_kernel = throwaway_good:PdLaw"],
              "smc.trajectories": ["slow_sine = throwaway_good:SlowSine"]})
    _reload()
    help_text = sim.build_parser().format_help()
    assert "mass" in help_text and "pd_kernel" in help_text and "slow_sine" in help_text
    # the nodes' parameters, their ROS descriptors (what ros2 param describe shows) from the plugin's schema
    from smc_msgs_py.ros_params import descriptor

    specs = parameters.experiment_specs("mass", "step")
    kp = descriptor(specs["controller"]["pd_kernel.kp"], "pd_kernel.kp").floating_point_range[0]
    assert (kp.from_value, kp.to_value) == (0.0, 1.0e6)
    assert specs["plant"]["inertia_kg_m2"].unit == "kg m^2" and specs["plant"]["inertia_kg_m2"].read_only
    from smc_control.simulator import Scenario, _kernel_loop, build, plugins_of, run

    # what a bag's experiment record says of them (smc_control.runtime.experiment)
    assert plugins_of("mass", "pd_kernel", "step") == {
        "plant": {"name": "mass", "package": "throwaway-plugin", "version": "0.1"},
        "law": {"name": "pd_kernel", "package": "throwaway-plugin", "version": "0.1"}}
    assert plugins_of("egr", "super_twisting", "step") == {}

    sc = Scenario(plant="mass", law="pd_kernel", trajectory="step", duration_s=1.0,
                  trajectory_params={"t_step_s": 0.1, "final_rad": 0.3})
    plant, law, traj = build(sc)
    assert _kernel_loop(plant, law, traj, 0.0) is not None  # the compiled closed loop, not the objects
    result = run(sc)
    # a PD on the exact model: e'' + kd e' + kp e = 0 (poles -20, -20 1/s): settled within 0.9 s (to the few mrad of
    # the limit cycle the sign-based differentiator leaves it)
    assert abs(result.position[-1, 0] - 0.3) < 5e-3
    assert sim.main(["--plant", "mass", "--law", "pd_kernel", "--trajectory", "step", "--duration", "1",
                     "--param", "reference.final_rad=0.3", "--param", "reference.t_step_s=0.1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["plant"] == "mass" and out["law"] == "pd_kernel"
    assert out["rms_error_rad"] == pytest.approx(float(np.sqrt(np.mean((result.position[:, 0] - result.reference[:, 0])
                                                                        ** 2))), rel=1e-6)
    # a batch (--grid) runs the same loop row by row: its row of the default gains is the single run
    assert sim.main(["--plant", "mass", "--law", "pd_kernel", "--trajectory", "step", "--duration", "1",
                     "--param", "reference.final_rad=0.3", "--param", "reference.t_step_s=0.1",
                     "--grid", "controller.pd_kernel.kp=400,900", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert rows[0]["rms_error_rad"] == pytest.approx(out["rms_error_rad"], rel=1e-12)
    assert rows[1]["rms_error_rad"] < rows[0]["rms_error_rad"]
    assert sim.main(["--plant", "mass", "--law", "pd_kernel", "--trajectory", "slow_sine", "--duration", "0.5",
                     "--param", "reference.frequency_hz=0.2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["trajectory"] == "slow_sine"


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_plugin_is_refused_in_one_line_and_the_built_ins_keep_working(
        case: str, plugin_root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    extra, group, entry, words = BAD[case]
    module = f"throwaway_{case}"
    _install(plugin_root, f"throwaway-{case.replace('_', '-')}", module, PLUGIN + extra,
             {group: [entry.format(m=module)]})
    _reload()
    name = entry.partition(" ")[0]
    option = "--plant" if group == "smc.plants" else "--law"
    args = [option, name] + (["--law", "super_twisting"] if option == "--plant" else ["--plant", "egr"])
    assert sim.main([*args, "--duration", "0.05"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    for word in words:
        assert word in err[0], err[0]
    assert "throwaway" in err[0]  # the plugin's package named
    assert sim.main(["--plant", "egr", "--duration", "0.05", "--json"]) == 0  # the built-ins unaffected
    assert json.loads(capsys.readouterr().out)["plant"] == "egr"


@pytest.mark.parametrize("entry", ["egr = throwaway_clash:Mass", "mass = throwaway_clash"])
def test_a_clashing_or_malformed_entry_point_is_left_out_in_one_line(entry: str, plugin_root: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    _install(plugin_root, "throwaway-clash", "throwaway_clash", PLUGIN, {"smc.plants": [entry]})
    _reload()
    from smc_plant_sim.plants.egr import EgrPlant
    from smc_plant_sim.registry import plant_class

    assert plant_class("egr") is EgrPlant
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "throwaway-clash" in err[0], err
    assert ("clashes with the built-in plant 'egr'" if entry.startswith("egr") else "malformed") in err[0]
    if entry.startswith("mass"):
        assert sim.main(["--plant", "mass", "--duration", "0.05"]) == 2
        assert "malformed" in capsys.readouterr().err


def test_a_plugin_law_s_non_finite_command_is_counted_and_not_sent(plugin_root: Path) -> None:
    _install(plugin_root, "throwaway-nan", "throwaway_nan", PLUGIN,
             {"smc.plants": ["mass = throwaway_nan:Mass"], "smc.laws": ["nan_law = throwaway_nan:NanLaw"]})
    _reload()
    from smc_control.controller_loop import CONTROLLER_FAULTS, ControllerLoop
    from smc_control.controller_schema import build_law, controller_parameter_specs
    from smc_control.simulator import make_plant
    from smc_msgs_py.faults import InputFaults
    from smc_msgs_py.param_specs import changed_values
    from smc_msgs_py.preview import Preview

    specs, laws = controller_parameter_specs("mass")
    values = changed_values("controller", specs, {k: v.default for k, v in specs.items()},
                            {"plant": "mass", "law": "nan_law"})
    plant = make_plant("mass")
    now = [10**12]
    loop = ControllerLoop(plant, build_law(values, plant, laws, 1.0e-3),
                          InputFaults(CONTROLLER_FAULTS, lambda _text: None, lambda: now[0] * 1.0e-9),
                          period_s=1.0e-3, lockstep=False, gap_reset_s=0.5, stamp_tolerance_s=1.0,
                          now_ns=lambda: now[0], mono_ns=lambda: now[0])
    assert loop.take_preview(Preview(origin_ns=now[0], t_first_s=-1.0, dt_s=1.0e-3, n_samples=4000, n_joints=1,
                                     n_derivatives=3, values=[0.3, 0.0, 0.0] * 4000))
    for _ in range(3):
        now[0] += 1_000_000
        assert loop.step(now[0], (0.29,)) is not None
    now[0] += 1_000_000
    assert loop.step(now[0], (0.6,)) is None  # the kernel's NaN: nothing sent (the plant's watchdog covers)
    assert loop.faults.counts["steps:non_finite_command"] == 1


def test_smc_run_takes_the_law_of_its_params_file_unless_law_is_given(tmp_path: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """A best.yaml of ``smc tune`` names its law (a plugin's, say): ``smc run --params-file`` runs that law."""
    from smc_control.commands import run as run_cmd

    best = tmp_path / "best.yaml"
    best.write_text("/controller:\n  ros__parameters:\n    plant: 'egr'\n    law: 'twisting'\n"
                    "    twisting.r1: 30000.0\n")
    ran: list[Any] = []
    monkeypatch.setattr(run_cmd, "run_experiment", lambda spec: ran.append(spec) or 0)
    assert run_cmd.main(["--params-file", str(best), "--bag", str(tmp_path / "a"), "--rt-priority", "0"]) == 0
    assert run_cmd.main(["--params-file", str(best), "--law", "super_twisting", "--bag", str(tmp_path / "b"),
                         "--rt-priority", "0"]) == 0
    assert [spec.law for spec in ran] == ["twisting", "super_twisting"]
