"""The registry's joint names of each built-in plant are the plant classes' own (the bag readers use the registry's,
so as not to import a plant module and its compiled kernels); the built-ins are entry points of the project's own
packages, in their fixed order."""

from __future__ import annotations

from smc_control.laws import LAWS
from smc_plant_sim.registry import PLANT_JOINTS, PLANTS, TRAJECTORIES, plant_class, plant_joints


def test_the_registry_names_every_plant_s_joints_as_its_class_does() -> None:
    builtins = [name for name, entry in PLANTS.entries().items() if entry.builtin]
    assert builtins == list(PLANT_JOINTS)
    for name in PLANTS:
        assert plant_joints(name) == tuple(plant_class(name).joint_names), name


def test_the_built_ins_are_entry_points_first_in_their_order() -> None:
    for table in (PLANTS, LAWS, TRAJECTORIES):
        entries = list(table.entries().values())
        builtins = [e.name for e in entries if e.builtin]
        assert builtins == list(table.order), table.group
        assert [e.name for e in entries[:len(builtins)]] == builtins
        assert {e.package.replace("-", "_") for e in entries if e.builtin} <= {"smc_plant_sim", "smc_control"}
