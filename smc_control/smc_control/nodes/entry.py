"""The executables of this package's nodes (setup.py ``console_scripts``), started through
:func:`smc_msgs_py.entry.node_main` (a stop signal during start-up ends them quietly)."""

from smc_msgs_py.entry import node_main


def bench() -> int:
    return node_main("smc_control.nodes.bench_node")


def controller() -> int:
    return node_main("smc_control.nodes.controller_node")


def live() -> int:
    return node_main("smc_control.nodes.live_node")


def recorder() -> int:
    return node_main("smc_control.nodes.recorder_node")
