"""``smc tune``: robust gain tuning of one law over sampled scenarios (Optuna's TPE, seeded, on Dask).

    smc tune --plant egr --law super_twisting --objective 'rms_error_rad + 10*chattering_rad' \\
        [--spec 'time_response_s<=0.15'] --budget N --robust M [--quantile q] [--seed S] --out DIR

The scenario options are ``smc sim``'s. The M robust scenarios are drawn once (``--vary``, the syntax of
``smc campaign``; default: the plant's operating range, :data:`OPERATING_RANGES`) and every trial runs on all
of them, with the same measurement-noise draws (common random numbers). A trial's value is the worst case
(``--quantile q``: the q-quantile) over the M scenarios of ``--objective``, an arithmetic expression of metric
names (:func:`smc_control.study.tuning.parse_objective`); a metric missing in a scenario makes its objective infinite.

Search space: every numeric gain of the law, log-uniform from a tenth to ten times its default (within its
declared range); ``--search NAME=uniform(a,b)`` / ``loguniform(a,b)`` / ``[v1,...]`` (repeatable) gives the
gains to search and their ranges instead, checked against the declared ranges. Gains fixed with ``--param``
stay fixed. The shipped defaults are the first trial (the baseline the others are compared with).

Gain conditions (:func:`smc_control.gains.check_gains`, for twisting, super-twisting and quasi-continuous):
checked against ``--bounds C,KM_MIN,KM_MAX``; by default against the largest C whose conditions the shipped
defaults meet with a known input gain (Km = KM = 1), so a tuned law keeps at least the certificate the
defaults have. A trial that violates a condition (or the law's own parameter checks) is pruned: not
simulated, not counted in ``--budget`` (the number of simulated trials), told to TPE with the value inf and
marked infeasible (``Trial.set_constraint``), so TPE learns the feasible region; a trial whose scenarios fail a
``--spec`` is simulated and marked infeasible by the fraction failing. The best trial is the best feasible one.

``--corners`` adds the corners of the varied box (2^d scenarios) to the M draws: the worst case of a box is
often at a corner that few random draws come near (docs/campaigns.md has an EGR example).

Written to DIR: ``best.yaml`` (a ROS parameters file for the controller node, also taken by
``smc sim --params-file``), ``history.csv`` (one row per trial), ``scenarios.csv`` (the robust scenarios),
``objective.png`` (objective against trial),
``summary.json`` (also printed with ``--json``). Ctrl-C stops after the trial under way (its scenarios
cancelled) and writes the trials done. Exit code 2 on anything refused, 1 if no trial was feasible.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from smc_control import parameters
from smc_control.commands.campaign import (
    INTERRUPTED,
    add_executor_arguments,
    check_draws,
    check_executor_arguments,
    resolve_vary,
)
from smc_control.commands.sim import add_scenario_arguments, scenario_from_args
from smc_control.commands.util import ArgumentParser, UsageError
from smc_control.gains import DisturbanceBounds
from smc_control.laws import law_class
from smc_control.laws.base import ControllerConfig
from smc_control.limits import check_limit
from smc_control.sampling import Distribution, parse_distribution
from smc_control.simulator import Scenario, law_defaults
from smc_control.study.campaign import check_on_dummy_row, parse_spec
from smc_control.study.plots import plot_history
from smc_control.study.tuning import (
    CONDITIONED_LAWS,
    ClusterError,
    SearchSettings,
    Tuner,
    bare_gains,
    default_bound,
    parse_objective,
    robust_scenarios,
    write_history,
    write_scenarios,
)
from smc_msgs_py.schema import FieldSpec, ParameterError, from_mapping
from smc_plant_sim.registry import plant_class

__all__ = ["OPERATING_RANGES", "controller_params", "main", "search_space"]

DEFAULT_OBJECTIVE = "rms_error_rad + 10*chattering_rad"
OPERATING_RANGES: dict[str, tuple[str, ...]] = {
    "egr": ("temperature_c=uniform(20,100)", "brake_torque_nm=uniform(0,0.025)",
            "controller.model.resistance_20c_ohm=uniform(2.68,4.02)"),
}
"""``--vary`` of ``smc tune`` when none is given: the EGR valve's operating range (20 to 100 degC, 0 to
25 mN m of load, +-20 % resistance mismatch of the controller's model). Every axis reaches the loop: the law's
model is the nominal plant, so the plant's temperature and brake are disturbances it is not told, and the model's
resistance is a mismatch of its own. The load is seed 001's hysteresis brake (a friction opposing the motion,
``brake_torque_nm``), what the report's robustness runs apply; the constant torque towards closed
(``load_torque_nm``) stays available through ``--vary``. A plugin plant gives its own as ``operating_ranges``."""
TUNE_BATCH = 16


def build_parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog="smc tune", description="Robust gain tuning over sampled scenarios (Optuna TPE).")
    add_scenario_arguments(p)
    p.add_argument("--objective", default=DEFAULT_OBJECTIVE,
                   help=f"expression of metrics (default {DEFAULT_OBJECTIVE!r})")
    p.add_argument("--spec", action="append", default=[], metavar="METRIC<=LIMIT",
                   help="a specification every robust scenario must meet (repeatable)")
    p.add_argument("--budget", type=int, default=50, metavar="N",
                   help="simulated trials (default 50; trials violating a gain condition are not simulated)")
    p.add_argument("--robust", type=int, default=16, metavar="M", help="sampled scenarios per trial (default 16)")
    p.add_argument("--quantile", type=float, default=None, metavar="Q",
                   help="minimize this quantile of the objective over the scenarios (default: the worst case)")
    p.add_argument("--vary", action="append", default=[], metavar="NAME=DIST",
                   help="the scenarios' distribution (as smc campaign; default: the plant's operating range)")
    p.add_argument("--corners", action="store_true",
                   help="add the corners of the varied ranges (every combination of each bounded distribution's "
                        "smallest and largest value) to the M sampled scenarios")
    p.add_argument("--search", action="append", default=[], metavar="GAIN=DIST",
                   help="a gain to search and its range: uniform(a,b), loguniform(a,b) or [v1,...] (repeatable)")
    p.add_argument("--bounds", default=None, metavar="C,KM_MIN,KM_MAX",
                   help="disturbance bounds of the gain conditions (default: those the shipped gains meet)")
    add_executor_arguments(p)
    p.set_defaults(batch_size=TUNE_BATCH)
    return p


def _gain_fields(sc: Scenario) -> dict[str, FieldSpec]:
    """The law's numeric gains by parameter name (``controller.super_twisting.k1``)."""
    specs = parameters.experiment_specs(sc.plant, sc.trajectory)[parameters.CONTROLLER]
    return {f"{parameters.CONTROLLER}.{name}": spec for name, spec in specs.items()
            if name.startswith(f"{sc.law}.") and spec.kind is float and spec.choices is None}


def _defaults(sc: Scenario) -> dict[str, Any]:
    """The law's gains by parameter name as the simulator starts from them: declared defaults, the surface
    preset, --param."""
    cls = law_class(sc.law)
    surface = (sc.config.get("surface") or getattr(plant_class(sc.plant), "controller_defaults", {}).get("surface")
               or ControllerConfig().surface)
    gains = from_mapping(cls.params_type, {**law_defaults(cls, str(surface)), **sc.law_params}).as_dict()
    return {f"{parameters.CONTROLLER}.{sc.law}.{k}": v for k, v in gains.items()}


def search_space(sc: Scenario, items: Sequence[str]) -> dict[str, Distribution]:
    """gain (``controller.LAW.NAME``) -> its search distribution (see the module docstring)."""
    fields = _gain_fields(sc)
    defaults = _defaults(sc)
    fixed = parameters.scenario_values(sc)
    space: dict[str, Distribution] = {}
    if not items:
        for name, spec in fields.items():
            if name in fixed:
                continue
            d = float(defaults[name])
            lo, hi = max(d / 10.0, spec.lo or 0.0), min(d * 10.0, math.inf if spec.hi is None else spec.hi)
            if d > 0.0 and lo > 0.0 and lo < hi:
                space[name] = Distribution("loguniform", (lo, hi))
        if not space:
            raise ParameterError(f"law {sc.law}: no gain to search by default; give --search GAIN=DIST")
        return space
    specs = parameters.experiment_specs(sc.plant, sc.trajectory)
    for item in items:
        name, sep, text = item.partition("=")
        where = f"--search {item!r}"
        try:
            key = ".".join(parameters.resolve(specs, name.strip(), "--search", sc.law))
        except ParameterError as err:
            key, why = "", f" ({err})"
        else:
            why = ""
        if not sep or key not in fields:
            raise ParameterError(f"{where}: expected GAIN=DIST with GAIN a gain of {sc.law}: "
                                 f"{', '.join(fields)}{why}")
        if key in fixed:
            raise ParameterError(f"{where}: {key} is fixed by --param")
        dist = parse_distribution(text, where)
        if dist.kind == "normal":
            raise ParameterError(f"{where}: a search range is uniform(a,b), loguniform(a,b) or [v1,...]")
        spec = fields[key]
        lo, hi = dist.bounds
        if (spec.lo is not None and lo < spec.lo) or (spec.hi is not None and hi > spec.hi):
            raise ParameterError(f"{where}: outside the declared range of {key}, {spec.range_text()}")
        space[key] = dist
    return space


def _parse_bounds(text: str) -> DisturbanceBounds:
    try:
        c, km, kbig = (float(v) for v in text.split(","))
    except ValueError:
        raise ParameterError(f"--bounds {text!r}: expected C,KM_MIN,KM_MAX (three numbers)") from None
    return DisturbanceBounds(c, km, kbig)


def controller_params(sc: Scenario, gains: Mapping[str, float]) -> dict[str, Any]:
    """The controller node's parameters for ``gains`` (typed: what the node declares)."""
    cls = law_class(sc.law).params_type
    law_values = from_mapping(cls, bare_gains({**_defaults(sc), **gains})).as_dict()
    cfg = from_mapping(ControllerConfig, dict(sc.config)).as_dict()
    out: dict[str, Any] = {"plant": sc.plant, "law": sc.law}
    out.update({k: cfg[k] for k in sc.config})
    out.update({f"{sc.law}.{k}": v for k, v in law_values.items()})
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        ns = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
        for opt, v in (("--budget", ns.budget), ("--robust", ns.robust)):
            if v < 1:
                raise UsageError(f"{opt} {v}: must be at least 1")
        if ns.quantile is not None and not 0.0 <= ns.quantile <= 1.0:
            raise UsageError(f"--quantile {ns.quantile:g}: must be within [0, 1]")
        check_executor_arguments(ns)
        sc = scenario_from_args(ns)
        vary = ns.vary or list(OPERATING_RANGES.get(sc.plant, ())
                               or getattr(plant_class(sc.plant), "operating_ranges", ()))
        if not vary:
            raise UsageError(f"plant {sc.plant}: no operating range is known; give --vary NAME=DIST")
        dists = resolve_vary(ns, sc, vary)
        if any(a.startswith(f"{parameters.CONTROLLER}.{sc.law}.") for a, _ in dists):
            raise UsageError("--vary: the law's gains are what smc tune searches (--search), not scenario axes")
        objective = parse_objective(ns.objective)
        specs = [parse_spec(s) for s in ns.spec]
        check_on_dummy_row(specs, objective)
        space = search_space(sc, ns.search)
        if ns.bounds is not None:
            bounds: DisturbanceBounds | None = _parse_bounds(ns.bounds)
        elif sc.law in CONDITIONED_LAWS:
            shipped = bare_gains(_defaults(sc))
            bounds = DisturbanceBounds(default_bound(sc.law, shipped, law_class(sc.law).params_type), 1.0, 1.0)
        else:
            bounds = None
        corners = 2 ** sum(d.kind != "normal" for _, d in dists) if ns.corners else 0
        total = ns.robust + corners
        check_limit("SMC_MAX_SCENARIOS", total, f"--robust {ns.robust}" + (f" with {corners} corners" * bool(corners)))
        from smc_control.batch import check_batch_memory

        check_batch_memory(sc, min(ns.batch_size, total), f"--batch-size {ns.batch_size}")
        scenarios = robust_scenarios(dists, ns.robust, ns.seed, ns.corners)
        check_draws(sc, dists, scenarios)
        out = Path(ns.out)
        out.mkdir(parents=True, exist_ok=True)
    except (ParameterError, UsageError, ValueError, OSError) as err:
        print(f"smc tune: {err}", file=sys.stderr)
        return 2
    settings = SearchSettings(ns.budget, ns.batch_size, ns.seed, ns.quantile, ns.scheduler, ns.workers,
                              progress=not ns.no_progress)
    tuner = Tuner(settings, sc, scenarios, space, objective, specs, bounds, fixed=_defaults(sc))
    try:
        interrupted = tuner.run()
    except KeyboardInterrupt:
        interrupted = True
    except (ConnectionError, ParameterError) as err:
        print(f"smc tune: {err}", file=sys.stderr)
        return 2
    except ClusterError as err:
        print(f"smc tune: {err}", file=sys.stderr)
        return 1
    except Exception as err:  # a worker's failure, in one line
        print(f"smc tune: a scenario batch failed: {type(err).__name__}: {err}", file=sys.stderr)
        return 1
    names = list(space)
    write_history(out / "history.csv", tuner.records, names)
    write_scenarios(out / "scenarios.csv", scenarios)
    best = tuner.best()
    baseline = tuner.records[0] if tuner.records and all(
        tuner.records[0].gains[k] == float(tuner.fixed[k]) for k in names) else None
    what = "worst case" if ns.quantile is None else f"q{ns.quantile:g}"
    if tuner.records:
        plot_history(out / "objective.png", tuner.records, f"{what} of {ns.objective}")
    summary: dict[str, Any] = {
        "plant": sc.plant, "law": sc.law, "trajectory": sc.trajectory, "objective": ns.objective, "robust": what,
        "scenarios": len(next(iter(scenarios.values()))), "corners": ns.corners,
        "vary": {a: d.text() for a, d in dists}, "specs": [s.text for s in specs],
        "search": {k: d.text() for k, d in space.items()},
        "bounds": None if bounds is None else {"c": bounds.c, "k_min": bounds.k_min, "k_max": bounds.k_max},
        "trials": len(tuner.records), "budget": ns.budget, "complete": not interrupted, "seed": ns.seed,
        "infeasible_not_simulated": sum(not r.simulated for r in tuner.records),
        "executor": getattr(tuner, "executor", None),
        "default": None if baseline is None else {"gains": baseline.gains, "objective": baseline.value,
                                                  "feasible": baseline.feasible},
        "best": None if best is None else {"trial": best.number, "gains": best.gains, "objective": best.value,
                                           "objective_mean": best.mean},
    }
    if best is not None:
        from smc_control.runtime.processes import write_params_file

        write_params_file(out / "best.yaml", {"controller": controller_params(sc, best.gains)})
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if ns.json:
        print(json.dumps(summary, indent=2))
    else:
        state = "INTERRUPTED" if interrupted else "complete"
        print(f"tune {sc.plant}/{sc.law}: {len(tuner.records)} trials ({state}), "
              f"{what} of {ns.objective} over {summary['scenarios']} scenarios")
        if bounds is not None:
            print(f"  gain conditions checked with {bounds.text()}; {summary['infeasible_not_simulated']} trials "
                  "violated them (not simulated)")
        if baseline is not None:
            print(f"  defaults {baseline.gains}: {baseline.value:.6g}" + ("" if baseline.feasible else " (infeasible)"))
        if best is not None:
            print(f"  best (trial {best.number}) {best.gains}: {best.value:.6g}")
            print(f"  written: {out}/best.yaml, history.csv, objective.png, summary.json")
    if interrupted:
        print(f"smc tune: interrupted; {len(tuner.records)} trials kept in {out}", file=sys.stderr)
        return INTERRUPTED
    if best is None:
        print("smc tune: no feasible trial (see history.csv's violations)", file=sys.stderr)
        return 1
    return 0
