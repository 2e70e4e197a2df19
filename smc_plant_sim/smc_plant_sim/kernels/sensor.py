"""Compiled kernels of the position sensor (smc_plant_sim.sensor documents the model): the quantizer and the delay
line every path calls (the plant's sensor, a batch row by row, the compiled closed loop's quantizer)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from smc_plant_sim.kernels.common import JIT

__all__ = ["quantize", "sense", "sense_rows"]


@njit(**JIT)
def quantize(q: float, res: float) -> float:
    """An encoder's angle: ``q`` rounded to the nearest count of ``res`` rad (mid-tread); ``res`` = 0: ``q``."""
    if res > 0.0:
        return math.floor(q / res + 0.5) * res
    return q


@njit(**JIT)
def sense(buf: np.ndarray, k: int, q: float, res: float) -> float:
    """The sensor's reading at its sample ``k`` (0 after a reset) of the angle ``q`` (noise already added):
    quantized to ``res``, delayed by ``d = len(buf) - 1`` samples through the ring buffer ``buf`` (sample k is
    stored in slot k mod (d + 1); slot (k + 1) mod (d + 1) holds sample k - d). The first sample fills the
    buffer: until d samples have passed, the sensor reads its first one."""
    r = quantize(q, res)
    n = buf.shape[0]
    if k == 0:
        buf[:] = r
    buf[k % n] = r
    return buf[(k + 1) % n]


@njit(**JIT)
def sense_rows(buf: np.ndarray, k: int, q: np.ndarray, res: np.ndarray, out: np.ndarray) -> None:
    """:func:`sense` for every row of a batch: ``buf`` (B, d + 1), ``q``, ``res``, ``out`` (B,)."""
    for b in range(q.shape[0]):
        out[b] = sense(buf[b], k, q[b], res[b])


# loaded from numba's cache (or compiled) at import, as smc_plant_sim.kernels.egr explains
sense(np.zeros(1), 0, 0.0, 0.0)
