"""The position sensor of a plant: an encoder's counts, Gaussian noise and a delay in samples, written once.

At its sample k (each ``measure()``: once a period in the offline simulator, once a tick in the plant node) the
sensor reads, for each joint's true angle theta_k,

    y_k = Q(theta_(k-d) + n_(k-d)),   Q(x) = res * floor(x / res + 1/2),   res = 2 pi / counts_per_rev

* ``encoder_counts_per_rev``: counts per revolution of the joint (0 = no quantization). Q is a mid-tread
  quantizer (round to the nearest count): a real incremental encoder truncates, which differs by a constant half
  count.
* ``noise_std_rad``: seeded Gaussian noise n_k added before the quantizer (a vibrating shaft, an analogue angle
  sensor's noise); ``reset()`` restarts the sequence, the plant's ``seed`` chooses it.
* ``sensor_delay_samples``: d, the samples the reading lags the plant (a filtering or transport stage). The first
  sample after a reset fills the delay line: until d samples have passed the sensor reads its first one.

The kernel :func:`smc_plant_sim.kernels.sensor.sense` (quantizer and delay line) is what every path calls: the plant's
``measure()`` through :class:`Sensor`, for one plant or a batch, in the offline simulator and the plant node; the
compiled closed loop of the offline simulator reads through :func:`smc_plant_sim.kernels.sensor.quantize` (the same
quantizer) and is used only when there is no noise and no delay (:attr:`Sensor.compiled`).

Velocities are not measured by this model (a plant reports its true velocity; the laws differentiate the
position). The ideal sensor (all three 0) is the default.

The parameters are fields of the plant's parameter set (:class:`SensorParams` is a base of it), so one name goes
from ``smc sim --param plant.encoder_counts_per_rev=4096`` to the plant node's parameter of the same name.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import Any

import numpy as np

from smc_msgs_py.schema import ParameterError, ParamSet, param
from smc_plant_sim.kernels import sensor as k

__all__ = ["BENCH_COUNTS_PER_REV", "Sensor", "SensorParams", "resolution_rad"]

BENCH_COUNTS_PER_REV = 4096
"""The encoder of the ``bench`` parameter set (seed 001's test bench): 12 bits, 1.534 mrad a count. The paper does
not give its sensor; 12 bits is the usual resolution of the contactless (Hall-effect) angle sensors of electric
throttle and EGR actuators, and the count is of the order of the chattering the paper measures (5 mrad is about 3
counts). docs/sensor.md gives the runs."""


@dataclass(frozen=True)
class SensorParams(ParamSet):
    """The position sensor's parameters (a base of a plant's parameter set; module docstring)."""

    encoder_counts_per_rev: int = param(0, lo=0, hi=2**24, unit="1/rev",
                                        doc="encoder counts per revolution (0 = ideal: no quantization)")
    noise_std_rad: float = param(0.0, lo=0.0, hi=1.0, unit="rad",
                                 doc="std of the Gaussian noise on the measured position, before the encoder (0 = off)")
    sensor_delay_samples: int = param(0, lo=0, hi=1000,
                                      doc="samples the measured position lags the plant (0 = none)")


def resolution_rad(counts_per_rev: int) -> float:
    """The count size 2 pi / counts (rad); 0 for the ideal sensor (counts = 0)."""
    return 2.0 * math.pi / counts_per_rev if counts_per_rev > 0 else 0.0


class Sensor:
    """The sensor of ``n_joints`` positions of one plant (``batch`` None) or of a batch of B plants (each position
    a (B,) array); ``params`` is the plant's parameter set (a :class:`SensorParams`: its sensor fields are read)."""

    def __init__(self, params: SensorParams, n_joints: int = 1, *, batch: int | None = None,
                 seed: int = 0) -> None:
        counts, delay, std = params.encoder_counts_per_rev, params.sensor_delay_samples, params.noise_std_rad
        if isinstance(counts, np.ndarray) or isinstance(delay, np.ndarray):
            raise ParameterError("encoder_counts_per_rev, sensor_delay_samples: one value for the whole batch")
        self.n_joints, self.batch, self.seed = n_joints, batch, seed
        self.res = resolution_rad(int(counts))
        self.delay = int(delay)
        self.std = std
        self.noisy = bool(np.any(np.asarray(std) > 0.0))
        # the reading is the true angle: read() skips the kernel (the plant node's hot path, about 2 us a sample)
        self.ideal = self.compiled and self.res == 0.0
        self.reset()

    @property
    def compiled(self) -> bool:
        """True when the reading is the quantizer alone (no noise, no delay): what the compiled closed loop
        computes itself."""
        return not self.noisy and self.delay == 0

    def reset(self) -> None:
        """Back to sample 0: the noise sequence restarts and the next reading fills the delay line."""
        self._k = 0
        shape = (self.n_joints, self.delay + 1) if self.batch is None else (self.n_joints, self.batch, self.delay + 1)
        self._buf = np.zeros(shape)
        if self.batch is None:
            self._rng_scalar = random.Random(self.seed)
        else:
            self._rng_array = np.random.default_rng(self.seed)
            self._res_rows = np.full(self.batch, self.res)
            self._std_rows = np.broadcast_to(np.asarray(self.std, dtype=float), (self.batch,))

    def read(self, positions: tuple[Any, ...]) -> tuple[Any, ...]:
        """The sensor's reading of the true ``positions`` (one float, or one (B,) array, per joint) at this sample."""
        if self.ideal:
            return positions
        k_now = self._k
        self._k = k_now + 1
        if self.batch is None:
            out = []
            for j, theta in enumerate(positions):
                q = float(theta) + self._rng_scalar.gauss(0.0, self.std) if self.noisy else float(theta)
                out.append(float(k.sense(self._buf[j], k_now, q, self.res)))
            return tuple(out)
        rows = []
        for j, theta in enumerate(positions):
            qb = np.ascontiguousarray(np.broadcast_to(np.asarray(theta, dtype=float), (self.batch,)))
            if self.noisy:
                qb = qb + self._std_rows * self._rng_array.standard_normal(self.batch)
            y = np.empty(self.batch)
            k.sense_rows(self._buf[j], k_now, qb, self._res_rows, y)
            rows.append(y)
        return tuple(rows)
