"""The errors of an experiment run (:mod:`smc_control.runtime.experiment`)."""

from __future__ import annotations

from smc_msgs_py.errors import RefusedError, SmcError

__all__ = ["ExperimentError", "ForeignSourceError", "OccupiedError"]


class ExperimentError(SmcError, RuntimeError):
    """The experiment could not run (a node died, the origin never came, ...)."""


class ForeignSourceError(ExperimentError):
    """Lockstep: a publisher other than the bench's plant on its ``/joint_states`` or ``/clock``."""


class OccupiedError(RefusedError):
    """Another experiment's nodes are in the namespace on the domain: nothing was started (``smc run`` exit 2)."""
