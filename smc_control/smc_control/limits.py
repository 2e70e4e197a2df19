"""Bounds on what the offline tools (``smc campaign``, ``smc tune``, ``smc sim --grid``, :func:`run_batch`) take on.

Each limit is checked before anything is allocated, and a value over it is refused with one line naming the limit,
the value asked and the environment variable that raises it:

    SMC_MAX_SCENARIOS     scenarios of one campaign, or robust scenarios (with corners) of one tuning run
    SMC_MAX_GRID          scenarios of one ``smc sim --grid`` batch (the product of the axes' lengths)
    SMC_MAX_BATCH_BYTES   trace memory of one batch (one ``run_batch`` call): samples x signals x scenarios x 8
    SMC_STALL_TIMEOUT_S   seconds a campaign or tuning run waits for the next batch before it gives up

A variable that is set must be a positive number (``SMC_MAX_SCENARIOS=2e6`` is accepted); anything else is refused
the same way, naming it.
"""

from __future__ import annotations

import os

from smc_msgs_py.schema import ParameterError

__all__ = ["LIMITS", "check_limit", "limit"]

LIMITS: dict[str, tuple[float, str]] = {
    "SMC_MAX_SCENARIOS": (1_000_000, "scenarios"),
    "SMC_MAX_GRID": (100_000, "scenarios"),
    "SMC_MAX_BATCH_BYTES": (2_000_000_000, "bytes of traces in one batch"),
    "SMC_STALL_TIMEOUT_S": (600, "s without a finished batch"),
}
"""name -> (default, unit). The defaults: a campaign of a million scenarios keeps about 100 MB of metrics (what its
summary needs), a batch of 2 GB of traces is about 5,000 scenarios of the 12 s EGR benchmark."""


def limit(name: str) -> float:
    """The limit ``name`` (an environment variable of :data:`LIMITS`), its default when unset."""
    default, _ = LIMITS[name]
    text = os.environ.get(name, "").strip()
    if not text:
        return default
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0.0 or value == float("inf"):
        raise ParameterError(f"{name}={text!r}: must be a positive number")
    return value


def check_limit(name: str, value: float, what: str) -> None:
    """ParameterError (one line) when ``value`` (``what`` asked it, e.g. ``--scenarios 1000000000``) exceeds the
    limit ``name``."""
    bound = limit(name)
    if value > bound:
        _, unit = LIMITS[name]
        raise ParameterError(f"{what}: {_text(value)} {unit} exceed the limit of {_text(bound)} ({name}; raise it "
                             f"with {name}=N in the environment)")


def _text(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else f"{value:.4g}"
