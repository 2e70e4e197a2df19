"""``smc sim``: one offline closed-loop run, printed as a table or JSON; or a grid of runs.

Parameters go through ``--param NAME=VALUE``, NAME as the nodes declare them (``NODE.NAME``:
``controller.super_twisting.k1``, ``controller.lambda_per_s``, ``controller.model.resistance_20c_ohm``,
``plant.temperature_c``, ``reference.time_scale``; the node may be left out when one node alone declares the
name), resolved and checked once by :mod:`smc_control.parameters`. A setting of a node the offline loop does not
model (``plant.rate_hz``, another law's gains) is refused. Exit code 2 on anything refused.

``--grid NAME=V1,V2,...`` (repeatable, the same names) runs the cartesian product of the
values as one batch (:func:`smc_control.batch.run_batch`): ``--json`` prints a list of one
object per scenario (its metrics and its ``scenario`` values), the table one row per
scenario, and ``--csv FILE`` writes those rows.

``--params-file FILE`` takes a ROS parameters file (``smc tune``'s best.yaml, or one written for the nodes):
each node's section gives its values (the controller's ``law`` and the reference's ``trajectory`` too); what the
loop does not simulate is left out; ``--law``, ``--trajectory``, ``--param`` and the options win over it.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from collections.abc import Sequence
from typing import Any

from smc_control import parameters
from smc_control.commands.util import ArgumentParser, UsageError, format_cell
from smc_control.laws import LAWS
from smc_control.simulator import Scenario, run
from smc_control.surfaces import SURFACES
from smc_msgs_py.param_specs import parse_text
from smc_msgs_py.schema import FieldSpec, ParameterError
from smc_plant_sim.registry import PLANTS, TRAJECTORIES

__all__ = ["add_scenario_arguments", "batch_axis", "build_parser", "main", "scenario_from_args"]

TABLE_KEYS = ("time_response_s", "rise_time_s", "overshoot_pct", "chattering_rad", "hold_error_mean_rad",
              "hold_error_peak_rad", "command_chattering", "command_chattering_hz", "rms_error_rad",
              "max_abs_error_rad", "max_abs_error_after_1s_rad", "control_energy", "control_tv_per_s",
              "sim_s", "wall_s")


def add_scenario_arguments(p: argparse.ArgumentParser) -> None:
    """The options that describe one scenario (shared by ``smc sim``, ``smc campaign`` and ``smc tune``)."""
    p.add_argument("--plant", default="egr", help=f"one of {', '.join(PLANTS)}")
    p.add_argument("--law", default=None, help=f"one of {', '.join(LAWS)} (default: the --params-file's law, "
                                              "else pbsmc for sea and super_twisting for the others)")
    p.add_argument("--surface", default=None, help=f"one of {', '.join(SURFACES)} (default s2)")
    p.add_argument("--trajectory", default=None, help=f"one of {', '.join(TRAJECTORIES)}")
    p.add_argument("--temperature", type=float, default=None, help="winding temperature (degC)")
    p.add_argument("--load", type=float, default=None, help="external load torque (N m, constant, towards closed)")
    p.add_argument("--brake", type=float, default=None,
                   help="EGR hysteresis brake (N m): a friction opposing the motion, the paper's 25 mN m load test")
    p.add_argument("--duration", type=float, default=None, help="simulated time (s); default the trajectory's")
    p.add_argument("--dt", type=float, default=1e-3, help="control period (s)")
    p.add_argument("--delay", type=int, default=0, help="periods of command delay (0 or 1)")
    p.add_argument("--latency", type=float, default=0.0,
                   help="command latency within the period (s): the previous command is held that long, as "
                        "through the nodes (their latency_p50_ms in smc analyze)")
    p.add_argument("--pre-roll", type=float, default=0.0, metavar="S",
                   help="run S s before t = 0 on the reference's first value held, as the nodes do before their "
                        "origin (smc run --start-delay, 1 s by default); recorded from t = 0 (default 0)")
    p.add_argument("--params-file", metavar="FILE", default=None,
                   help="a ROS parameters file (e.g. smc tune's best.yaml): each node's section gives its values "
                        "(the law, its gains, the plant's parameters...); --law and --param given here win over it")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="a parameter as the nodes name it, NODE.NAME (repeatable)")


def build_parser(prog: str = "smc sim") -> argparse.ArgumentParser:
    p = ArgumentParser(prog=prog, description="Offline closed-loop simulation of one scenario.")
    add_scenario_arguments(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--csv", metavar="FILE", help="write the time series as CSV")
    p.add_argument("--segments", action="store_true", help="include per-segment metrics in the JSON")
    p.add_argument("--grid", action="append", default=[], metavar="NAME=V1,V2,...",
                   help="a batch axis (repeatable): every combination of the values is one scenario")
    p.add_argument("--workers", type=int, default=None, help="threads for a --grid batch (default: one per core)")
    return p


def _default_law(plant: str) -> str:
    """The law of the plant's paper: PBSMC for the series elastic actuator (seed 002), super-twisting else."""
    return {"sea": "pbsmc"}.get(plant, "super_twisting")


def _default_trajectory(plant: str) -> str:
    return {"egr": "egr_benchmark", "sea": "sea_case1", "spherical": "step"}.get(plant, "step")


def batch_axis(ns: argparse.Namespace, sc: Scenario, option: str, name: str) -> tuple[str, FieldSpec]:
    """The batch axis (``NODE.NAME``, :mod:`smc_control.parameters`) of a ``--grid``/``--vary`` NAME and its spec;
    ParameterError if it is unknown, not a number, not a batch axis, or already fixed by the scenario."""
    return parameters.batch_axis(_experiment_specs(sc), sc, name, option)


def grid_from_args(ns: argparse.Namespace, sc: Scenario) -> dict[str, Any]:
    """The ``--grid`` axes as ``NODE.NAME`` -> value lists (empty without ``--grid``)."""
    axes: dict[str, list[float]] = {}
    for item in ns.grid:
        name, sep, text = item.partition("=")
        if not sep or not name or not text:
            raise ParameterError(f"--grid {item!r}: expected NAME=V1,V2,...")
        key, spec = batch_axis(ns, sc, "--grid", name)
        if key in axes:
            raise ParameterError(f"--grid {name}: {key} is given twice")
        try:
            axes[key] = [float(parse_text(spec, v, key)) for v in text.split(",")]
        except ParameterError as err:
            if "cannot be read" not in str(err):
                raise ParameterError(f"--grid {name}: {err}") from None
            raise ParameterError(f"--grid {name}: values must be numbers separated by commas, got {text!r}") from None
    return axes


def _experiment_specs(sc: Scenario) -> dict[str, dict[str, FieldSpec]]:
    return parameters.experiment_specs(sc.plant, sc.trajectory)


def scenario_from_args(ns: argparse.Namespace) -> Scenario:
    """The scenario of the options: ``--params-file`` sections, then ``--param``, then the options that name a
    parameter (``--surface``, ``--temperature``...), each name resolved and each value checked once
    (:mod:`smc_control.parameters`)."""
    PLANTS.load(ns.plant)  # a plugin is checked once, here: its refusal is the one line
    from_file = parameters.file_values(ns.params_file) if getattr(ns, "params_file", None) else {}
    for node, values in from_file.items():
        if "plant" in values and str(values["plant"]) != ns.plant:
            raise ParameterError(f"parameters file {ns.params_file}: the {node}'s plant is {values['plant']!r}, "
                                 f"not {ns.plant!r} (--plant)")
    file_law = from_file.get(parameters.CONTROLLER, {}).get("law")
    file_traj = from_file.get(parameters.REFERENCE, {}).get("trajectory")
    ns.law = ns.law or (str(file_law) if file_law else None) or _default_law(ns.plant)
    LAWS.load(ns.law)
    traj = ns.trajectory or (str(file_traj) if file_traj else None) or _default_trajectory(ns.plant)
    TRAJECTORIES.load(traj)
    if ns.surface is not None and ns.surface not in SURFACES:
        raise ParameterError(f"unknown surface {ns.surface!r}; accepted: {', '.join(SURFACES)}")
    sc = Scenario(plant=ns.plant, law=ns.law, trajectory=traj, duration_s=ns.duration, dt_s=ns.dt,
                  delay_periods=ns.delay, latency_s=ns.latency, pre_roll_s=_pre_roll(ns))
    options = {"controller.surface": ns.surface, "plant.temperature_c": ns.temperature,
               "plant.load_torque_nm": ns.load, "plant.brake_torque_nm": ns.brake}
    return parameters.offline_scenario(_experiment_specs(sc), sc, from_file, [
        *(parameters.split_item(item, "--param") for item in ns.param),
        *((k, v) for k, v in options.items() if v is not None)])


def _pre_roll(ns: argparse.Namespace) -> float:
    value = float(getattr(ns, "pre_roll", 0.0))
    if not (value >= 0.0 and math.isfinite(value)):
        raise ParameterError(f"--pre-roll {value}: must be >= 0 s")
    return value


def write_csv(path: str, columns: dict[str, Any]) -> None:
    names = list(columns)
    rows = zip(*(columns[n] for n in names), strict=True)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in rows:
            w.writerow([f"{v:.9g}" for v in row])


GRID_KEYS = ("time_response_s", "rise_time_s", "chattering_rad", "hold_error_mean_rad", "command_chattering",
             "rms_error_rad", "max_abs_error_rad", "overshoot_pct", "control_energy", "control_tv_per_s")


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        ns = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
        sc = scenario_from_args(ns)
        axes = grid_from_args(ns, sc)
        if axes:
            if ns.segments:
                raise UsageError("--segments is per run; a --grid batch keeps no segments")
            if ns.workers is not None and ns.workers < 1:
                raise UsageError(f"--workers {ns.workers}: must be at least 1")
            return _main_grid(ns, sc, axes)
        result = run(sc)
    except (ParameterError, UsageError, ValueError) as err:
        print(f"smc sim: {err}", file=sys.stderr)
        return 2
    metrics = result.metrics()
    if not ns.segments:
        metrics.pop("segments", None)
    metrics.update(_labels(sc, result.command_unit))
    if ns.csv:
        write_csv(ns.csv, result.columns())
    if ns.json:
        print(json.dumps(metrics, indent=2, sort_keys=True))
    else:
        print(f"plant {sc.plant}  law {sc.law}  trajectory {sc.trajectory}  surface {metrics['surface']}")
        for key in TABLE_KEYS:
            print(f"  {key:<28} {format_cell(metrics.get(key), 6)}")
        for name, pj in metrics.get("joints", {}).items():
            print(f"  joint {name}: " + ", ".join(f"{k}={format_cell(v, 6)}" for k, v in pj.items()))
    return 0


def _labels(sc: Scenario, command_unit: str) -> dict[str, Any]:
    return {"plant": sc.plant, "law": sc.law, "trajectory": sc.trajectory,
            "surface": sc.config.get("surface", "s2"), "command_unit": command_unit}


def _main_grid(ns: argparse.Namespace, sc: Scenario, axes: dict[str, list[float]]) -> int:
    """``smc sim --grid ...``: the batch, one row or JSON object per scenario."""
    from smc_control.batch import check_batch_memory, grid, grid_size, run_batch

    values = grid(axes, "--grid")  # refused before the product is built: more than SMC_MAX_GRID scenarios
    check_batch_memory(sc, grid_size(axes), "--grid")
    t0 = time.perf_counter()
    result, metrics = run_batch(sc, values, workers=ns.workers)
    wall = time.perf_counter() - t0
    labels = _labels(sc, result.command_unit)
    for m in metrics:
        m.update(labels)
    names = list(axes)
    if ns.csv:
        with open(ns.csv, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([*names, *GRID_KEYS])
            for m in metrics:
                w.writerow([f"{m['scenario'][n]:.9g}" for n in names]
                           + ["" if m.get(k) is None else f"{m[k]:.9g}" for k in GRID_KEYS])
    b = len(metrics)
    if ns.json:
        print(json.dumps(metrics, indent=2, sort_keys=True))
        return 0
    print(f"plant {sc.plant}  law {sc.law}  trajectory {sc.trajectory}  surface {labels['surface']}  "
          f"{b} scenarios")
    print("  ".join(f"{k:>16}" for k in [*names, *GRID_KEYS]))
    for m in metrics:
        row = [*(m["scenario"][n] for n in names), *(m.get(k) for k in GRID_KEYS)]
        print("  ".join(f"{format_cell(v, 6):>16}" for v in row))
    sim_total = sum(m["sim_s"] for m in metrics)
    print(f"{b} scenarios, {sim_total:.0f} s simulated in {wall:.2f} s wall ({sim_total / wall:.0f} sim-s per wall-s)")
    return 0
