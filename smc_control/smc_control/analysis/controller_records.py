"""The controller's ``/controller/state`` records on the plant's samples.

A record belongs to the sample whose stamp is nearest its ``stamp_s``
(:func:`smc_control.analysis.time_alignment.match_stamps`); the first record of a sample gives its fields on the
samples' grid (:meth:`ControllerRecords.per_sample`), NaN where the controller did not step. Of a bag in which two
controllers answered one plant, ``--law`` takes one controller's records (their ``law_index``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smc_control.analysis.experiment_choice import MixedBagError
from smc_control.analysis.time_alignment import match_stamps
from smc_control.bags import BagError, FloatArraySeries, JointStateSeries
from smc_msgs_py import topics as tp

__all__ = ["ControllerRecords", "controlled_columns", "controller_records", "field_slices", "windowed"]


def field_slices(series: FloatArraySeries) -> dict[str, slice]:
    offsets: dict[str, slice] = {}
    start = 0
    for label, size in zip(series.labels, series.sizes, strict=True):
        offsets[label] = slice(start, start + size)
        start += size
    return offsets


class ControllerRecords:
    """``/controller/state`` records attached to the samples they were computed from."""

    def __init__(self, series: FloatArraySeries | None, stamps: NDArray[np.int64], notes: list[str]) -> None:
        self.series = series
        self.fields: dict[str, slice] = {}
        self.index = np.full(0, -1, np.int64)
        self.n = stamps.size
        self.first = np.full(self.n, -1, np.int64)
        if series is None or not len(series):
            self.series = None
            return
        self.fields = field_slices(series)
        if "stamp_s" not in self.fields:
            notes.append(f"{tp.CONTROLLER_STATE} has no stamp_s field; its records are not used")
            self.series = None
            return
        self.index = match_stamps(stamps, series.data[:, self.fields["stamp_s"]][:, 0])
        if np.any(self.index < 0):
            notes.append(f"{int(np.count_nonzero(self.index < 0))} controller records match no plant sample")
        for i in np.nonzero(self.index >= 0)[0][::-1]:  # the first record of a sample wins
            self.first[self.index[i]] = i

    def has(self, name: str) -> bool:
        return self.series is not None and name in self.fields

    def width(self, name: str) -> int:
        sl = self.fields[name]
        return int(sl.stop - sl.start)

    def raw(self, name: str) -> NDArray[np.float64]:
        assert self.series is not None
        return self.series.data[:, self.fields[name]]

    def per_sample(self, name: str, width: int) -> NDArray[np.float64]:
        """The field on the samples' grid; NaN for samples without a record."""
        out = np.full((self.n, width), np.nan)
        if self.has(name):
            have = self.first >= 0
            out[have] = self.raw(name)[self.first[have], :width]
        return out


def _records_of_law(series: FloatArraySeries, law: str) -> FloatArraySeries:
    """The records of the controller that ran ``law`` (their ``law_index`` field)."""
    from smc_control.laws import LAWS

    names = tuple(LAWS)
    if law not in names:
        raise BagError(f"--law {law!r}: accepted {', '.join(names)}")
    fields = field_slices(series)
    if "law_index" not in fields:
        raise BagError(f"{series.topic} has no law_index field: the records cannot be told apart by law")
    return windowed(series, series.data[:, fields["law_index"]][:, 0] == float(names.index(law)))


def windowed(series: FloatArraySeries, keep: NDArray[np.bool_]) -> FloatArraySeries:
    """The messages of ``series`` where ``keep``."""
    return dataclasses.replace(series, t_recv_ns=series.t_recv_ns[keep], data=series.data[keep])


def controller_records(path: Path, rec_series: JointStateSeries | FloatArraySeries | None, state_t: str,
                       law: str | None, stamps: NDArray[np.int64], notes: list[str]) -> ControllerRecords:
    """The controller's records on the samples; those of the controller running ``law`` when given, else
    :class:`MixedBagError` when two controllers answered the same samples."""
    if isinstance(rec_series, FloatArraySeries) and law is not None:
        rec_series = _records_of_law(rec_series, law)
    recs = ControllerRecords(rec_series if isinstance(rec_series, FloatArraySeries) else None, stamps, notes)
    if recs.series is not None and law is None:
        per_sample = np.bincount(recs.index[recs.index >= 0], minlength=1)
        doubled = int(np.count_nonzero(per_sample > 1))
        if doubled > max(10, 0.05 * np.count_nonzero(per_sample)):
            raise MixedBagError(f"bag {path}: {doubled} samples were answered by {int(per_sample.max())} controllers "
                                f"({state_t}): two controllers drove one plant; choose one with --law")
    return recs


def controlled_columns(js: JointStateSeries, rec_pos: NDArray[np.float64] | None, rec_index: NDArray[np.int64],
                       scenario: Mapping[str, Any]) -> list[int]:
    """The sample columns of the controlled joints: those equal to the controller's ``position_rad``; without
    records, the plant class's ``controlled_joints`` when the plant is known, else every joint."""
    n_all = js.position.shape[1]
    if rec_pos is not None and rec_pos.shape[1] and np.any(rec_index >= 0):
        ok = rec_index >= 0
        cols = []
        for j in range(rec_pos.shape[1]):
            diff = np.nanmax(np.abs(js.position[rec_index[ok]] - rec_pos[ok, j : j + 1]), axis=0)
            best = int(np.argmin(diff))
            cols.append(best)
        return cols
    plant = scenario.get("plant")
    if plant:
        try:
            from smc_plant_sim.registry import plant_class

            cls = plant_class(str(plant))
            if tuple(cls.joint_names) == js.names:
                return list(cls.controlled_joints)
        except Exception:  # unknown plant name: fall through
            pass
    return list(range(n_all))
