"""Messages of a topic as arrays, one message at a time: the accumulators behind :func:`smc_control.bags.read_topics`.

Each message's values are copied into arrays preallocated for the count the bag's index gives (grown if the storage
holds more, widened for a longer row), so no message (nor the deserialized arrays that are views of its bytes)
outlives its row: a read holds the arrays it returns and one storage chunk, whatever the bag's length.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smc_control.bag_records import RECORD_MSGTYPES, flat_record
from smc_control.bags import FLOAT64_MULTI_ARRAY, JOINT_STATE, NS_PER_S, BagError, FloatArraySeries, JointStateSeries
from smc_msgs_py.record_types import COMMAND_TYPE

__all__ = ["ACCUMULATORS", "FloatArrayAccumulator", "JointStateAccumulator", "RecordAccumulator"]


class _Rows:
    """A float64 matrix filled a row at a time, preallocated for the count the bag's index gives (grown if the
    storage holds more, widened for a longer row), NaN where nothing was put. Each message's values are copied in
    as it is read, so no message (nor the deserialized arrays that are views of its bytes) outlives its row."""

    def __init__(self, n: int, width: int = 0) -> None:
        self.data = np.full((max(n, 1), width), np.nan)

    def put(self, i: int, values: Any) -> None:
        n = len(values)
        if i >= self.data.shape[0] or n > self.data.shape[1]:
            grown = np.full((max(self.data.shape[0], (i + 1) * 2 if i >= self.data.shape[0] else 0),
                             max(self.data.shape[1], n)), np.nan)
            grown[: self.data.shape[0], : self.data.shape[1]] = self.data
            self.data = grown
        self.data[i, :n] = values

    def result(self, n: int, width: int) -> NDArray[np.float64]:
        """The first ``n`` rows, ``width`` columns (a copy unless that is the whole matrix)."""
        if self.data.shape == (n, width):
            return self.data
        return self.data[:n, :width].copy()


class _Times:
    """int64 times filled one at a time (preallocated as :class:`_Rows`)."""

    def __init__(self, n: int) -> None:
        self.data = np.zeros(max(n, 1), np.int64)

    def put(self, i: int, t_ns: int) -> None:
        if i >= self.data.shape[0]:
            self.data = np.concatenate([self.data, np.zeros(i + 1, np.int64)])
        self.data[i] = t_ns

    def result(self, n: int) -> NDArray[np.int64]:
        return self.data[:n].copy() if n < self.data.shape[0] else self.data


class JointStateAccumulator:
    """A JointState topic's samples naming ``names`` (else the first message's joints); others counted."""

    def __init__(self, topic: str, count: int, names: Sequence[str] | None = None) -> None:
        self.topic = topic
        self.names: tuple[str, ...] | None = None
        self.n = 0
        self.t_stamp = _Times(count)
        self.t_recv = _Times(count)
        self.count = count
        self.rows: tuple[_Rows, _Rows, _Rows] | None = None
        self.foreign = 0
        self.foreign_names: list[tuple[str, ...]] = []
        if names is not None:
            self._start(tuple(names))

    def _start(self, names: tuple[str, ...]) -> None:
        self.names = names
        self.rows = (_Rows(self.count, len(names)), _Rows(self.count, len(names)), _Rows(self.count, len(names)))

    def add(self, t_ns: int, msg: Any) -> None:
        names = tuple(msg.name)
        if self.names is None:
            self._start(names)
        elif names != self.names:  # another publisher's: left out, counted
            self.foreign += 1
            short = names[:5]
            if len(self.foreign_names) < 3 and short not in self.foreign_names:
                self.foreign_names.append(short)
            return
        assert self.rows is not None
        n = len(names)
        i = self.n
        for rows, field in zip(self.rows, ("position", "velocity", "effort"), strict=True):
            values = getattr(msg, field)
            if len(values) == n:
                rows.put(i, values)
            elif len(values) != 0:
                raise BagError(
                    f"{self.topic}: message {i} has {len(values)} {field} values for {n} joints"
                )
            elif i >= rows.data.shape[0]:
                rows.put(i, ())
        self.t_stamp.put(i, msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec)
        self.t_recv.put(i, t_ns)
        self.n = i + 1

    def result(self) -> JointStateSeries:
        names = self.names or ()
        if self.rows is None:
            mats = [np.full((0, 0), np.nan) for _ in range(3)]
        else:
            mats = [rows.result(self.n, len(names)) for rows in self.rows]
        position, velocity, effort = mats
        return JointStateSeries(self.topic, names, self.t_stamp.result(self.n), self.t_recv.result(self.n), position,
                                velocity, effort, foreign=self.foreign, foreign_names=tuple(self.foreign_names))


class FloatArrayAccumulator:
    """A Float64MultiArray topic's rows; with ``fields``, only the layout's dimensions of those labels."""

    def __init__(self, topic: str, count: int, fields: Collection[str] | None = None,
                 msgtype: str = FLOAT64_MULTI_ARRAY) -> None:
        self.topic = topic
        self.msgtype = msgtype
        self.labels: tuple[str, ...] | None = None
        self.sizes: tuple[int, ...] = ()
        self.n = 0
        self.width = 0
        self.t_recv = _Times(count)
        self.rows: _Rows | None = None
        self.count = count
        self.fields = fields
        self.take: NDArray[np.intp] | None = None
        """With ``fields``: the columns kept, in the layout's order."""

    def _select(self, labels: tuple[str, ...], sizes: tuple[int, ...], n_values: int) -> None:
        if self.fields is None:
            self.labels, self.sizes = labels, sizes
            self.rows = _Rows(self.count, n_values)
            return
        keep: list[tuple[str, int]] = []
        cols: list[int] = []
        offset = 0
        for label, size in zip(labels, sizes, strict=False):
            if label in self.fields:
                keep.append((label, size))
                cols.extend(range(offset, offset + size))
            offset += size
        self.labels, self.sizes = tuple(k[0] for k in keep), tuple(k[1] for k in keep)
        self.take = np.asarray(cols, np.intp)
        self.width = len(cols)
        self.rows = _Rows(self.count, len(cols))

    def add(self, t_ns: int, msg: Any) -> None:
        if self.labels is None:
            dims = msg.layout.dim
            self._select(tuple(d.label for d in dims), tuple(int(d.size) for d in dims), len(msg.data))
        self._put(t_ns, msg.data)

    def _put(self, t_ns: int, data: Any) -> None:
        assert self.rows is not None
        i = self.n
        self.t_recv.put(i, t_ns)
        if self.take is None:
            self.rows.put(i, data)
            self.width = max(self.width, len(data))
        elif len(self.take) and len(data) > self.take[-1]:
            self.rows.put(i, np.asarray(data)[self.take])
        else:  # a row shorter than the layout: what it lacks is NaN, as in a whole read
            padded = np.full(int(self.take[-1]) + 1 if len(self.take) else 0, np.nan)
            padded[: len(data)] = data[: len(padded)]
            self.rows.put(i, padded[self.take])
        self.n = i + 1

    def result(self) -> FloatArraySeries:
        data = np.full((0, 0), np.nan) if self.rows is None else self.rows.result(self.n, self.width)
        return FloatArraySeries(self.topic, self.t_recv.result(self.n), data, self.labels or (), self.sizes)


class RecordAccumulator(FloatArrayAccumulator):
    """A record or command recorded as its ``smc_msgs`` type (:mod:`smc_control.bag_records`), read into the same
    series as its wire ``Float64MultiArray`` gives: labels, sizes and values as the wire record has them."""

    def add(self, t_ns: int, msg: Any) -> None:
        labels, sizes, values = flat_record(msg, self.msgtype)
        if self.labels is None:
            self._select(tuple(labels), tuple(sizes), len(values))
        self._put(t_ns, np.asarray(values, np.float64))


ACCUMULATORS: Mapping[str, type[JointStateAccumulator] | type[FloatArrayAccumulator]] = {
    JOINT_STATE: JointStateAccumulator,
    FLOAT64_MULTI_ARRAY: FloatArrayAccumulator,
    COMMAND_TYPE: FloatArrayAccumulator,  # its layout and data are the wire command's
    **dict.fromkeys(RECORD_MSGTYPES, RecordAccumulator),
}
