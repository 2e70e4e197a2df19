"""Control laws, by name (the same on the command line and in ROS parameters)."""

from __future__ import annotations

from typing import Any

from smc_plant_sim.registry import load

__all__ = ["LAWS", "law_class"]

LAWS: dict[str, str] = {
    "smc": "smc_control.laws.first_order:FirstOrderSmc",
    "twisting": "smc_control.laws.second_order:Twisting",
    "super_twisting": "smc_control.laws.second_order:SuperTwisting",
    "quasi_continuous": "smc_control.laws.second_order:QuasiContinuous",
    "adaptive_smc": "smc_control.laws.adaptive_smc:AdaptiveSmc",
    "adaptive_super_twisting": "smc_control.laws.adaptive_st:AdaptiveSuperTwisting",
    "pbsmc": "smc_control.laws.pbsmc:PassivityBasedTwisting",
    "pid": "smc_control.laws.baselines:Pid",
    "backstepping": "smc_control.laws.baselines:Backstepping",
    "constant": "smc_control.laws.baselines:Constant",
}


def law_class(name: str) -> Any:
    return load(LAWS, "law", name)
