"""Control laws, by name (the same on the command line and in ROS parameters): the entry points of the group
``smc.laws`` (:mod:`smc_plant_sim.registry`), the built-ins declared in smc_control's setup.py, a plugin's in its
own package (docs/extending.md)."""

from __future__ import annotations

from typing import Any

from smc_plant_sim.registry import Entry, Registry

__all__ = ["LAWS", "law_class"]


def _check_law(entry: Entry, obj: Any) -> None:
    from smc_control.laws.kernel_law import check_law_class

    check_law_class(entry, obj)


LAWS = Registry("law", ("smc", "twisting", "super_twisting", "quasi_continuous", "adaptive_smc",
                        "adaptive_super_twisting", "pbsmc", "pid", "backstepping", "constant"), _check_law)
"""The laws by name; the built-ins in this order (the controller's ``law_index`` is a position in it), then the
plugins by name."""


def law_class(name: str) -> Any:
    return LAWS.load(name)
