"""The reference node's parameters (executable ``reference``): their specs, and the trajectory they describe.

The node's own settings (:data:`NODE_SPECS`) and the fields of the chosen trajectory's parameter set, the same
specs ``smc run`` checks ``--param reference.NAME=VALUE`` against (:func:`reference_parameter_specs`).
"""

from __future__ import annotations

from typing import Any

from smc_msgs_py.param_specs import node_spec, schema_specs
from smc_msgs_py.schema import FieldSpec, ParameterError
from smc_plant_sim.registry import PLANTS, TRAJECTORIES, make_trajectory, trajectory_class
from smc_plant_sim.trajectory_base import Trajectory

__all__ = ["NODE_SPECS", "build_trajectory", "reference_parameter_specs"]

NODE_SPECS: dict[str, FieldSpec] = {
    "trajectory": node_spec("trajectory", "egr_benchmark", choices=tuple(TRAJECTORIES), read_only=True,
                            doc="reference trajectory"),
    "plant": node_spec("plant", "egr", choices=tuple(PLANTS), read_only=True,
                       doc="plant the reference is for (gives the number of controlled joints)"),
    "sample_period_s": node_spec("sample_period_s", 1.0e-3, lo=1.0e-5, hi=0.1, unit="s", read_only=True,
                                 doc="spacing of the preview samples"),
    "horizon_s": node_spec("horizon_s", 0.2, lo=1.0e-3, hi=10.0, unit="s", doc="how far ahead a preview reaches"),
    "history_s": node_spec("history_s", 0.05, lo=0.0, hi=10.0, unit="s", doc="how far back a preview starts"),
    "publish_period_s": node_spec("publish_period_s", 0.02, lo=1.0e-3, hi=5.0, unit="s", read_only=True,
                                  doc="period of preview messages"),
    "start_time_ns": node_spec("start_time_ns", 0, lo=0, unit="ns",
                               doc="experiment time origin as a ROS time (0 = not given: automatic, or set it once "
                                   "while running)"),
    "auto_start": node_spec("auto_start", True, read_only=True,
                            doc="without start_time_ns, fix the origin automatically (see wait_subscribers)"),
    "start_delay_s": node_spec("start_delay_s", 1.0, lo=0.0, hi=60.0, unit="s", read_only=True,
                               doc="automatic origin: this long after the first state once subscribers are there"),
    "wait_subscribers": node_spec("wait_subscribers", 1, lo=0, hi=100, read_only=True,
                                  doc="automatic origin: subscriptions to /reference to wait for"),
    "lockstep": node_spec("lockstep", False, read_only=True,
                          doc="deterministic sim-time mode: sim time, previews on a fixed grid of sim time "
                              "(docs/timing.md)"),
}


def reference_parameter_specs(trajectory: str = "egr_benchmark") -> tuple[dict[str, FieldSpec], set[str]]:
    """(every parameter of the node by name, names of the trajectory's fields)."""
    cls = trajectory_class(trajectory)
    fields = schema_specs(cls.params_type)
    clash = set(fields) & set(NODE_SPECS)
    if clash:
        raise ParameterError(f"trajectory {trajectory}: parameter names {sorted(clash)} clash with the node's own")
    return {**NODE_SPECS, **fields}, set(fields)


def build_trajectory(name: str, values: dict[str, Any], n_joints: int) -> Trajectory:
    """The trajectory of the node's field values (the registry's factory, which the offline loop uses too)."""
    return make_trajectory(name, values, n_joints=n_joints)
