"""Names of plants and trajectories: the same on the command line and in ROS parameters.

Entries are loaded lazily (``module:Class``) so that importing the registry is cheap.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from smc_msgs_py.schema import ParameterError, from_mapping

if TYPE_CHECKING:
    from smc_plant_sim.trajectory_base import Trajectory

__all__ = ["PLANTS", "PLANT_JOINTS", "TRAJECTORIES", "load", "make_trajectory", "plant_class", "trajectory_class"]

PLANTS: dict[str, str] = {
    "egr": "smc_plant_sim.plants.egr:EgrPlant",
    "sea": "smc_plant_sim.plants.sea:SeaPlant",
    "spherical": "smc_plant_sim.plants.spherical:SphericalPlant",
}

PLANT_JOINTS: dict[str, tuple[str, ...]] = {"egr": ("valve",), "sea": ("load", "motor"),
                                            "spherical": ("alpha", "beta", "gamma")}
"""Each plant's ``joint_names`` without importing its module (which loads its compiled kernels): what a reader of
bags needs to tell the plant's ``/joint_states`` samples from another publisher's (``tests/test_plant_registry.py``
checks them against the classes)."""

TRAJECTORIES: dict[str, str] = {
    "egr_benchmark": "smc_plant_sim.trajectories:EgrBenchmark",
    "sea_case1": "smc_plant_sim.trajectories:SeaCase1",
    "sea_case2": "smc_plant_sim.trajectories:SeaCase2",
    "step": "smc_plant_sim.trajectories:StepTrajectory",
    "staircase": "smc_plant_sim.trajectories:Staircase",
    "ramp": "smc_plant_sim.trajectories:RampTrajectory",
    "sine": "smc_plant_sim.trajectories:SineTrajectory",
}


def load(table: dict[str, str], kind: str, name: str) -> Any:
    """The class registered as ``name``; a clear error listing what is accepted."""
    if name not in table:
        raise ParameterError(f"unknown {kind} {name!r}; accepted: {', '.join(table)}")
    module, _, attr = table[name].partition(":")
    return getattr(importlib.import_module(module), attr)


def plant_class(name: str) -> Any:
    return load(PLANTS, "plant", name)


def trajectory_class(name: str) -> Any:
    return load(TRAJECTORIES, "trajectory", name)


def make_trajectory(name: str, overrides: Mapping[str, Any] | None = None, *, n_joints: int = 1) -> Trajectory:
    """A reference trajectory by registry name, its parameters from ``overrides`` over its defaults."""
    cls = trajectory_class(name)
    traj: Trajectory = cls(from_mapping(cls.params_type, dict(overrides or {})), n_joints=n_joints)
    return traj
