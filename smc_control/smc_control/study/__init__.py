"""Studies over many sampled scenarios: Monte Carlo campaigns and robust gain tuning (``smc campaign``, ``smc tune``).

Pure library code: the command modules (:mod:`smc_control.commands.campaign`, :mod:`smc_control.commands.tune`)
parse the arguments and call these.
"""
