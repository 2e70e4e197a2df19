"""Sliding variables of seed 001, section V (the kernel is :func:`smc_control.kernels.sliding`).

``s1``: S1 = e, relative degree 2 in the input (second-order laws act on u).
``s2``: S2 = de/dt + lambda e, relative degree 1 (super-twisting acts on u; twisting
and quasi-continuous then act on du/dt).
"""

from __future__ import annotations

__all__ = ["SURFACES"]

SURFACES = ("s1", "s2")
