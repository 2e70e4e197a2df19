"""The registry's joint names of each plant are the plant classes' own (the bag readers use the registry's, so
as not to import a plant module and its compiled kernels)."""

from __future__ import annotations

from smc_plant_sim.registry import PLANT_JOINTS, PLANTS, plant_class


def test_the_registry_names_every_plant_s_joints_as_its_class_does() -> None:
    assert set(PLANT_JOINTS) == set(PLANTS)
    for name in PLANTS:
        assert PLANT_JOINTS[name] == tuple(plant_class(name).joint_names), name
