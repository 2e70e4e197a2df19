"""One name reaches the same kernel value from every entry point (no ROS process: the core and the commands'
functions, as ``smc sim``, ``smc campaign``, ``smc tune``, ``smc run``'s checks and the controller node call them)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from smc_control import parameters
from smc_control.batch import _scenario, grid
from smc_control.commands import sim as sim_cmd
from smc_control.commands.campaign import resolve_vary
from smc_control.commands.tune import controller_params, search_space
from smc_control.controller_schema import build_law, controller_parameter_specs
from smc_control.runtime.processes import write_params_file
from smc_control.runtime.spec import ExperimentSpec, parse_overrides, read_user_params_file, validate_overrides
from smc_control.sampling import sample
from smc_control.simulator import Scenario, build, make_plant
from smc_msgs_py.schema import ParameterError

K1 = 7.0
NAME = "controller.super_twisting.k1"


def _sim(*args: str) -> tuple[Any, Scenario]:
    ns = sim_cmd.build_parser().parse_args(list(args))
    return ns, sim_cmd.scenario_from_args(ns)


def _law_k1(sc: Scenario, batch: int | None = None) -> Any:
    return build(sc, batch=batch)[1].params.k1


def _node_law(values: dict[str, Any], param_set: str = "") -> Any:
    """The law as the controller node builds it: its declared defaults, the start-up values, build_law."""
    specs, laws = controller_parameter_specs("egr", "s2", param_set)
    all_values = {name: spec.default for name, spec in specs.items()} | values
    plant = make_plant("egr", {"param_set": param_set} if param_set else {})
    return build_law(all_values, plant, laws, 1.0e-3)


def test_one_name_reaches_the_same_gain_from_every_entry_point(tmp_path: Path) -> None:
    # smc sim --param, in full and without its node
    for given in (f"{NAME}=7", "super_twisting.k1=7"):
        assert _law_k1(_sim("--param", given)[1]) == K1
    # a parameters file, the one smc tune writes as best.yaml
    base = _sim()[1]
    best = write_params_file(tmp_path / "best.yaml", {"controller": controller_params(base, {NAME: K1})})
    assert _law_k1(_sim("--params-file", str(best))[1]) == K1
    # --grid and --vary: batch axes of that name
    ns, sc = _sim("--grid", f"{NAME}=7")
    axes = sim_cmd.grid_from_args(ns, sc)
    assert list(axes) == [NAME]
    assert np.all(_law_k1(_scenario(sc, grid(axes)), batch=1) == K1)
    dists = resolve_vary(ns, sc, [f"{NAME}=[7]"])
    assert [a for a, _ in dists] == [NAME]
    assert np.all(_law_k1(_scenario(sc, sample(dists, 2, 0)), batch=2) == K1)
    # smc tune's search space is keyed by it
    assert list(search_space(sc, ["super_twisting.k1=uniform(5,9)"])) == [NAME]
    # smc run --param, checked before anything starts, and the controller node's build from those values
    typed = validate_overrides(ExperimentSpec(params=parse_overrides(["super_twisting.k1=7"])))
    assert typed["controller"]["super_twisting.k1"] == K1
    assert _node_law(typed["controller"]).params.k1 == K1
    # smc run --params-file best.yaml
    from_file, warnings = read_user_params_file(ExperimentSpec(), best)
    assert warnings == []
    assert validate_overrides(ExperimentSpec(params=from_file))["controller"]["super_twisting.k1"] == K1


def test_the_nominal_model_is_the_controllers_model_parameters() -> None:
    """controller.model.NAME: the same model offline (smc sim --param) and in the node (build_law), and the
    model follows the nominal set (param_set) by default."""
    offline = build(_sim("--param", "controller.model.resistance_20c_ohm=4")[1])[1]
    node = _node_law({"model.resistance_20c_ohm": 4.0})
    assert offline.context.model.params.resistance_20c_ohm == node.context.model.params.resistance_20c_ohm == 4.0
    assert _node_law({}).context.model.params.resistance_20c_ohm != 4.0
    bench = _node_law({"param_set": "bench"}, "bench").context.model.params
    assert bench == make_plant("egr", {"param_set": "bench"}).params
    typed = validate_overrides(ExperimentSpec(params=parse_overrides(["controller.model.resistance_20c_ohm=4"])))
    assert typed["controller"]["model.resistance_20c_ohm"] == 4.0


@pytest.mark.parametrize(("args", "expect"), [
    (["--param", "law.k1=7"], "--param law.k1: parameters are named as the nodes declare them; write " + NAME),
    (["--param", "k1=7"], "write " + NAME),
    (["--param", "config.lambda_per_s=50"], "write controller.lambda_per_s"),
    (["--param", "trajectory.time_scale=2"], "write reference.time_scale"),
    (["--param", "controller.k1=7"], "controller has no parameter 'k1'; write " + NAME),
    (["--law", "twisting", "--param", f"{NAME}=7"], "super_twisting is not the law simulated"),
    (["--param", "param_set=bench"], "declared by 2 nodes; give one of plant.param_set, controller.param_set"),
    (["--param", "nonsense=1"], "unknown parameter"),
    (["--grid", "law.k1=1,2"], "write " + NAME),
])
def test_refusals_are_one_line_exit_2(args: list[str], expect: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert sim_cmd.main(["--duration", "0.1", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and expect in err, err


def test_smc_run_resolves_the_same_names() -> None:
    for items, expect in ((["k1=7"], "write " + NAME), (["param_set=bench"], "declared by 2 nodes"),
                          (["law.k1=7"], "write " + NAME)):
        with pytest.raises(ParameterError, match=expect):
            validate_overrides(ExperimentSpec(params=parse_overrides(items)))


def test_scenario_values_and_with_values_are_inverse() -> None:
    sc = Scenario(law="twisting", plant_params={"temperature_c": 90.0}, law_params={"r1": 5.0},
                  config={"lambda_per_s": 40.0}, model_params={"resistance_20c_ohm": 4.0, "param_set": "bench"},
                  trajectory_params={"time_scale": 2.0}, seed=3)
    values = parameters.scenario_values(sc)
    assert values == {"plant.temperature_c": 90.0, "controller.lambda_per_s": 40.0, "controller.twisting.r1": 5.0,
                      "controller.model.resistance_20c_ohm": 4.0, "controller.param_set": "bench",
                      "reference.time_scale": 2.0, "plant.seed": 3}
    assert parameters.with_values(Scenario(law="twisting"), values) == sc
