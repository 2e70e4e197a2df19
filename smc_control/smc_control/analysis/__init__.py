"""Bag analysis, figures and the reproduction report (``smc analyze``, ``smc report``).

- :mod:`~smc_control.analysis.align`: a recorded run read back and aligned on the plant's samples, as the
  offline simulator's ``SimResult`` (so metrics and CSV columns are the simulator's own code). Its steps:
  :mod:`~smc_control.analysis.experiment_choice` (which experiment of the bag),
  :mod:`~smc_control.analysis.recorded_scenario` (which scenario ran),
  :mod:`~smc_control.analysis.controller_records` (the controller's records on the samples),
  :mod:`~smc_control.analysis.time_alignment` (the alignment, on arrays).
- :mod:`~smc_control.analysis.timing`: plant rate and period, command latency, stale commands.
- :mod:`~smc_control.analysis.fault_report`: the faults a run recorded.
- :mod:`~smc_control.analysis.plots`: figures like the papers' (PNG, Agg backend).
- :mod:`~smc_control.analysis.rule`: the report's judging rule (clauses, factors, terms, the classifier);
  :mod:`~smc_control.analysis.claims`: what an experiment, a claim and a value are, how a claim is judged;
  :mod:`~smc_control.analysis.experiments`: the seed experiments and the papers' claims about them;
  :mod:`~smc_control.analysis.report_writer`: the report's ``report.md`` and ``report.json``.
- :mod:`~smc_control.commands.analyze`, :mod:`~smc_control.commands.report`: the two commands.

Nothing here imports rclpy: ``smc report --ros`` starts ``smc run`` as a separate process.
Submodules are imported on use (``import smc_control.analysis`` stays cheap).
"""

from __future__ import annotations

__all__: list[str] = []
