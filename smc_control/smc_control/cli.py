"""The ``smc`` command: one entry point, one module per subcommand.

    smc sim      offline closed-loop simulation (smc_control.commands.sim)
    smc campaign Monte Carlo robustness study on Dask (smc_control.commands.campaign)
    smc tune     robust gain tuning with Optuna on Dask (smc_control.commands.tune)
    smc run      the same scenario as ROS 2 processes, recorded to a bag (smc_control.commands.run)
    smc demo     the EGR benchmark with super-twisting on S2 through the nodes (smc_control.commands.run)
    smc param    list/get/set parameters of a running node (smc_control.commands.param)
    smc analyze  metrics and timing from bags (smc_control.commands.analyze)
    smc report   reproduction report of the seed papers (smc_control.commands.report)
    smc bag      bag repair: make the MCAP bag of a killed recorder readable (smc_control.commands.bag)

Exit codes: 0 success, 1 a run failed, 2 the command line or a parameter was refused.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Sequence

from smc_msgs_py.environment import apply_defaults
from smc_msgs_py.memory import return_freed_memory

__all__ = ["COMMANDS", "main"]

COMMANDS: dict[str, tuple[str, str]] = {
    "sim": ("smc_control.commands.sim:main", "offline closed-loop simulation of one scenario"),
    "campaign": ("smc_control.commands.campaign:main", "Monte Carlo robustness study over sampled scenarios (Dask)"),
    "tune": ("smc_control.commands.tune:main", "robust gain tuning over sampled scenarios (Optuna, Dask)"),
    "run": ("smc_control.commands.run:main", "run a scenario as ROS 2 processes and record a bag"),
    "demo": ("smc_control.commands.run:demo_main", "EGR benchmark, super-twisting on S2, through the nodes"),
    "param": ("smc_control.commands.param:main", "list/get/set parameters of a running node"),
    "analyze": ("smc_control.commands.analyze:main", "metrics and loop timing from rosbag2 bags"),
    "report": ("smc_control.commands.report:main", "reproduction report of the seed papers"),
    "bag": ("smc_control.commands.bag:main", "bag maintenance: repair the MCAP bag of a killed recorder"),
}


def _usage() -> str:
    lines = ["usage: smc COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:<9} {text}" for name, (_, text) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    apply_defaults()
    return_freed_memory()  # the commands read bags and build traces into large arrays: keep no freed ones
    if not args or args[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0 if args else 2
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        print(f"smc: unknown command {name!r}; accepted: {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    module, _, func = COMMANDS[name][0].partition(":")
    try:
        handler = getattr(importlib.import_module(module), func)
    except ModuleNotFoundError as err:
        print(f"smc {name}: not available in this build ({err})", file=sys.stderr)
        return 2
    try:
        result = handler(rest)
        sys.stdout.flush()
    except BrokenPipeError:  # `smc ... | head`: the reader left; quiet, as a shell tool is
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + 13  # SIGPIPE
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
