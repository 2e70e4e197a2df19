"""The reference preview (``/reference``): samples of the reference ahead of time, encoded and decoded.

Pure functions, duck-typed readers as in :mod:`smc_msgs_py.conversions`; the layout is
:data:`smc_msgs_py.layouts.PREVIEW_DIM_LABELS` with a header of :data:`~smc_msgs_py.layouts.PREVIEW_HEADER_SIZE`
values (origin sec, origin nanosec, first sample's time, sample period).

Modelling choice for the reference between preview samples: the value at time t is the Taylor expansion from the
last sample at or before t, using the derivatives the sample carries (exact for trajectories that are cubic
between samples; a step of the reference is seen at the first sample at or after it, i.e. quantized to the
preview's sample period). Outside the preview the first or last sample is held with zero derivatives and the
result is flagged stale.
"""

from __future__ import annotations

import array
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from smc_msgs_py.conversions import NS_PER_S, join_ns, set_layout, split_ns
from smc_msgs_py.errors import SmcError
from smc_msgs_py.layouts import PREVIEW_DIM_LABELS, PREVIEW_HEADER_SIZE

__all__ = ["Preview", "PreviewError", "make_preview_msg", "preview_data", "read_preview"]

_EPS = 1.0e-9


class PreviewError(SmcError, ValueError):
    """A reference preview message whose layout does not match :mod:`smc_msgs_py.layouts`."""


@dataclass(frozen=True)
class Preview:
    """Reference samples ahead of time, decoded from a ``/reference`` message.

    Sample i holds, per controlled joint, the reference and its derivatives (rad, rad/s, ...) at experiment time
    ``t_first_s + i * dt_s``; ``values`` is flat, row-major (samples, joints, derivatives).
    """

    origin_ns: int
    t_first_s: float
    dt_s: float
    n_samples: int
    n_joints: int
    n_derivatives: int
    values: Sequence[float]

    @property
    def t_last_s(self) -> float:
        return self.t_first_s + (self.n_samples - 1) * self.dt_s

    def covers(self, t_s: float) -> bool:
        return self.t_first_s - _EPS <= t_s <= self.t_last_s + self.dt_s + _EPS

    def sample(self, i: int) -> tuple[tuple[float, ...], ...]:
        """Sample ``i`` as a tuple per joint of (r, r', ...)."""
        d = self.n_derivatives
        base = i * self.n_joints * d
        v = self.values
        return tuple(tuple(v[base + j * d + k] for k in range(d)) for j in range(self.n_joints))

    def at(self, t_s: float) -> tuple[tuple[tuple[float, ...], ...], bool]:
        """(reference per joint at experiment time ``t_s``, whether the preview covered ``t_s``)."""
        d = self.n_derivatives
        v = self.values
        pos = (t_s - self.t_first_s) / self.dt_s
        if not (-_EPS <= pos <= self.n_samples + _EPS):
            i = 0 if pos < 0.0 else self.n_samples - 1
            base = i * self.n_joints * d
            held = tuple((v[base + j * d],) + (0.0,) * (d - 1) for j in range(self.n_joints))
            return held, False
        i = min(max(math.floor(pos + _EPS), 0), self.n_samples - 1)
        tau = t_s - (self.t_first_s + i * self.dt_s)
        if abs(tau) < 1.0e-12:
            return self.sample(i), True
        base = i * self.n_joints * d
        out = []
        for j in range(self.n_joints):
            c = v[base + j * d : base + (j + 1) * d]
            derivs = []
            for k in range(d):
                acc = 0.0
                term = 1.0
                for m in range(d - k):
                    acc += c[k + m] * term
                    term *= tau / (m + 1)
                derivs.append(acc)
            out.append(tuple(derivs))
        return tuple(out), True


def _preview_values(origin_ns: int, t_first_s: float, dt_s: float,
                    samples: Any) -> tuple[list[tuple[str, int, int]], np.ndarray]:
    """(dims, data as a float array) of a preview message; ``samples[i][j][k]`` = k-th derivative of joint j at
    sample i (nested sequences, or an array of shape (samples, joints, derivatives))."""
    if not dt_s > 0.0:
        raise PreviewError(f"preview sample period {dt_s!r} must be positive")
    if len(samples) == 0:
        raise PreviewError("a preview needs at least one sample")
    try:
        arr = np.asarray(samples, dtype=float)
    except ValueError as err:   # ragged
        raise PreviewError("every preview sample needs the same joints and derivatives") from err
    if arr.ndim != 3:
        raise PreviewError("every preview sample needs the same joints and derivatives")
    n, n_joints, n_der = arr.shape
    sec, nanosec = split_ns(origin_ns)
    data = np.concatenate([(float(sec), float(nanosec), float(t_first_s), float(dt_s)), arr.ravel()])
    labels = PREVIEW_DIM_LABELS
    dims = [(labels[0], n, n * n_joints * n_der), (labels[1], n_joints, n_joints * n_der), (labels[2], n_der, n_der)]
    return dims, data


def preview_data(origin_ns: int, t_first_s: float, dt_s: float,
                 samples: Any) -> tuple[list[tuple[str, int, int]], list[float]]:
    """(dims, data) of a preview message; ``samples[i][j][k]`` = k-th derivative of joint j at sample i."""
    dims, data = _preview_values(origin_ns, t_first_s, dt_s, samples)
    return dims, data.tolist()


def make_preview_msg(origin_ns: int, t_first_s: float, dt_s: float, samples: Any) -> Any:
    from std_msgs.msg import Float64MultiArray

    dims, data = _preview_values(origin_ns, t_first_s, dt_s, samples)
    msg = Float64MultiArray()
    set_layout(msg, dims, PREVIEW_HEADER_SIZE)
    msg.data = array.array("d", data.tobytes())
    return msg


def read_preview(msg: Any) -> Preview:
    """Decode a ``/reference`` message; :class:`PreviewError` if its layout is not a preview."""
    dims = msg.layout.dim
    labels = tuple(d.label for d in dims)
    if labels != PREVIEW_DIM_LABELS:
        raise PreviewError(f"preview dimensions are {labels}; expected {PREVIEW_DIM_LABELS}")
    if int(msg.layout.data_offset) != PREVIEW_HEADER_SIZE:
        raise PreviewError(f"preview data_offset {msg.layout.data_offset}; expected {PREVIEW_HEADER_SIZE}")
    n, n_joints, n_der = (int(d.size) for d in dims)
    data = msg.data
    if len(data) != PREVIEW_HEADER_SIZE + n * n_joints * n_der or n < 1:
        raise PreviewError(f"preview of {n}x{n_joints}x{n_der} samples carries {len(data)} values")
    if n_joints < 1 or n_der < 1:
        raise PreviewError(f"preview of {n}x{n_joints}x{n_der} samples: needs at least one joint and one value")
    dt_s = float(data[3])
    if not (dt_s > 0.0 and math.isfinite(dt_s)):
        raise PreviewError(f"preview sample period {dt_s!r} must be positive and finite")
    sec, nanosec, t_first_s = float(data[0]), float(data[1]), float(data[2])
    if not (math.isfinite(sec) and sec == int(sec) and 0.0 <= sec < 2.0**62 / NS_PER_S):
        raise PreviewError(f"preview origin_sec {sec!r} is not a whole number of seconds in range")
    if not (math.isfinite(nanosec) and nanosec == int(nanosec) and 0.0 <= nanosec < NS_PER_S):
        raise PreviewError(f"preview origin_nanosec {nanosec!r} is not a whole number in [0, 1e9)")
    if not math.isfinite(t_first_s):
        raise PreviewError(f"preview t_first_s {t_first_s!r} is not finite")
    values = data[PREVIEW_HEADER_SIZE:]
    if isinstance(values, np.ndarray):
        values = values.tolist()
    if not all(map(math.isfinite, values)):
        raise PreviewError("preview samples hold non-finite values")
    return Preview(join_ns(sec, nanosec), t_first_s, dt_s, n, n_joints, n_der, values)
