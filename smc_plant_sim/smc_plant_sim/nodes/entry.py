"""The executables of this package's nodes (setup.py ``console_scripts``), started through
:func:`smc_msgs_py.entry.node_main` (a stop signal during start-up ends them quietly)."""

from smc_msgs_py.entry import node_main


def plant() -> int:
    return node_main("smc_plant_sim.nodes.plant_node")


def reference() -> int:
    return node_main("smc_plant_sim.nodes.reference_node")
