"""Sliding variables of seed 001, section V.

``s1``: S1 = e, relative degree 2 in the input (second-order laws act on u).
``s2``: S2 = de/dt + lambda e, relative degree 1 (super-twisting acts on u; twisting
and quasi-continuous then act on du/dt).
"""

from __future__ import annotations

from typing import Any

__all__ = ["RELATIVE_DEGREE", "SURFACES", "sliding_variable"]

SURFACES = ("s1", "s2")
RELATIVE_DEGREE = {"s1": 2, "s2": 1}


def sliding_variable(surface: str, lambda_per_s: float, e: Any, de: Any, dde: Any) -> tuple[Any, Any]:
    """(s, ds/dt) from the tracking error and its first two derivatives."""
    if surface == "s1":
        return e, de
    if surface == "s2":
        return de + lambda_per_s * e, dde + lambda_per_s * de
    raise ValueError(f"surface {surface!r}: accepted values are {', '.join(SURFACES)}")
