"""Read a recorded run back: align reference, state and command on the plant's sample times.

A bag written by the recorder (or by ``ros2 bag record``) holds the loop's topics
(:mod:`smc_msgs_py.topics`, layouts in :mod:`smc_msgs_py.layouts`). :func:`load_run`
turns it into the offline simulator's :class:`~smc_control.simulator.SimResult`, so the
metrics (``SimResult.metrics`` -> :func:`smc_control.metrics.compute_metrics`) and the
CSV columns (``SimResult.columns``) are the very same code as ``smc sim``'s, plus the
loop's timing (:mod:`smc_control.analysis.timing`). Its steps: which experiment of the bag
(:mod:`~smc_control.analysis.experiment_choice`), which scenario ran it
(:mod:`~smc_control.analysis.recorded_scenario`), the controller's records on the samples
(:mod:`~smc_control.analysis.controller_records`), the alignment itself
(:mod:`~smc_control.analysis.time_alignment`).

Choices made here (also in ``docs/analysis.md``):

- **Sample times** are the ``/joint_states`` header stamps (the plant's sample times),
  sorted, a repeated stamp kept once. A ``/controller/state`` record belongs to the
  sample whose stamp is nearest its ``stamp_s`` within
  :data:`~smc_control.analysis.time_alignment.STAMP_MATCH_NS` (a float second at 1.8e9 s resolves 0.24 us).
- **Experiment time** ``t_s`` (the time the trajectory and its segments are written in)
  is the controller's own ``t_s`` for samples it stepped on; for other samples,
  (stamp - origin), the origin taken from the ``/reference`` preview header (exact), else
  estimated from the controller records (stamp_s - t_s, median), else the first stamp.
- **Reference**: the controller's recorded ``reference_rad`` (what the loop was told);
  samples without a record take the value of the ``/reference`` preview at their time
  (:meth:`smc_msgs_py.preview.Preview.at`), else linear interpolation between the
  neighbouring records.
- **Position, velocity**: ``/joint_states`` of the controlled joints. They are the
  columns equal to the controller's ``position_rad``; without controller records, the
  plant class's ``controlled_joints`` when the plant is known, else every joint.
- **Command**: the plant node applies a command the moment it arrives, so the command of
  sample k (held over the step to k+1) is rebuilt on the recorder's clock as the last
  ``/controller/commands`` message received before sample k+1 was; for the last sample,
  the last one received. Before the first command, the plant's safe input, 0. On a loop
  that keeps up this is the command computed from sample k, as offline with
  ``delay_periods=0``; a late command shows as the previous one held, and a command
  overtaken by the next is applied last, as the plant applied it.
- **Sliding variable**: the controller's ``sliding``; NaN where it did not step.
- **Segments** come from the run's trajectory: its name and parameters from the bag's
  ``/smc_run/experiment`` record (what ``smc run`` ran, :mod:`smc_control.fault_plan`), else its
  ``/parameter_events`` (or the ``<bag>_run/params.yaml`` that ``smc run`` writes, or a ``scenario.json``
  in the bag folder), else ``--trajectory``;
  without either, one 'smooth' segment per joint (no step metrics). A ``--trajectory`` naming another
  trajectory than the bag's is refused (:class:`~smc_control.analysis.recorded_scenario.ScenarioMismatchError`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from smc_control.analysis.controller_records import (
    ControllerRecords,
    controlled_columns,
    controller_records,
    field_slices,
    windowed,
)
from smc_control.analysis.experiment_choice import (
    bench_namespace,
    choose_origin,
    preview_reference,
    previews_used,
    read_previews,
    with_values,
)
from smc_control.analysis.recorded_scenario import command_unit, read_experiment, run_segments, scenario_of_run
from smc_control.analysis.time_alignment import (
    NS_PER_S,
    applied_commands,
    between,
    experiment_time,
    fill_gaps,
    pair_commands,
    sorted_by,
)
from smc_control.analysis.timing import NS_PER_MS, command_latency_ns, loop_timing, stale_steps
from smc_control.bags import (
    BagError,
    FloatArraySeries,
    JointStateSeries,
    TopicSummary,
    list_topics,
    read_topics,
    release,
)
from smc_control.sim_result import SimResult
from smc_msgs_py import topics as tp
from smc_msgs_py.preview import Preview
from smc_msgs_py.record_types import record_type_of_topic
from smc_plant_sim.registry import PLANT_JOINTS
from smc_plant_sim.trajectory_base import Segment

__all__ = ["BagRun", "load_run"]

STATE_FIELDS = frozenset({"stamp_s", "t_s", "law_index", "reference_ok", "position_rad", "reference_rad", "sliding",
                          "command"})
"""The ``/controller/state`` fields :func:`load_run` uses."""


@dataclass
class BagRun:
    """One recorded run, aligned.

    ``result`` is a SimResult on the plant's sample times (experiment time ``t_s``);
    ``stamp_ns`` the samples' header stamps; ``extra`` per-sample columns for the CSV
    (``latency_ms``: of the command that answered the sample, NaN if none;
    ``fresh_command``: 1 when a fresh command came in for the step that follows it);
    ``timing`` the loop's timing; ``scenario`` what the bag says about the run.
    """

    path: Path
    result: SimResult
    stamp_ns: NDArray[np.int64]
    timing: dict[str, Any]
    scenario: dict[str, Any]
    extra: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    namespace: str = "/"
    """The bench's namespace in the bag (its topics are ``/<namespace>/joint_states`` ...)."""
    span_ns: tuple[int, int] | None = None
    """The stamps (ns) of the experiment read, in a bag of several one after another (None: the whole bag)."""

    @property
    def label(self) -> str:
        law = self.scenario.get("law")
        surface = self.scenario.get("surface")
        name = self.path.name
        if law:
            return f"{law}/{surface} ({name})" if surface else f"{law} ({name})"
        return name

    def metrics(self) -> dict[str, Any]:
        """The offline simulator's metrics of the aligned data, plus the loop's timing."""
        m = self.result.metrics()
        m.update(self.timing)
        return m

    def columns(self) -> dict[str, NDArray[np.float64]]:
        """Time-aligned CSV columns: the simulator's (``t_s`` first), then ``stamp_s`` and :attr:`extra`."""
        cols = dict(self.result.columns())
        cols["stamp_s"] = self.stamp_ns / NS_PER_S
        cols.update(self.extra)
        return cols


class _Topics(NamedTuple):
    """The loop's topics of the bench read (in its namespace)."""

    joint_states: str
    state: str
    commands: str
    diagnostics: str
    reference: str

    @classmethod
    def of(cls, namespace: str) -> _Topics:
        return cls(*(tp.in_namespace(t, namespace) for t in (
            tp.JOINT_STATES, tp.CONTROLLER_STATE, tp.CONTROLLER_COMMANDS, tp.PLANT_DIAGNOSTICS, tp.REFERENCE)))


def load_run(path: str | Path, *, trajectory: str | None = None, trajectory_params: Mapping[str, Any] | None = None,
             segments: Sequence[Segment] | None = None, keep_preroll: bool = False,
             t_max_s: float | None = None, namespace: str | None = None, law: str | None = None,
             origin: int | None = None) -> BagRun:
    """Read and align one bag (see the module docstring).

    ``trajectory``/``trajectory_params`` are the fallback when the bag does not say which
    trajectory ran; ``segments`` overrides both. The samples before the experiment's origin
    (the reference node's pre-roll, t_s < 0) are left out unless ``keep_preroll``; metrics
    and timing then cover t_s >= 0, as an offline run does. ``t_max_s`` also leaves out the
    samples after that experiment time (``smc sim --duration`` covers 0 <= t_s <= duration).

    Raises :class:`~smc_control.bags.BagError` naming what is missing (no ``/joint_states``,
    fewer than two samples, no reference at all), and
    :class:`~smc_control.analysis.experiment_choice.MixedBagError` for a bag that holds more than one
    experiment: the topics of several benches (``namespace`` chooses one: ``/a`` reads ``/a/joint_states`` ...),
    or, within one bench, previews of several experiment origins, or records of several controllers answering the
    same samples (``law`` takes the records of the controller running that law). Of experiments recorded one after
    another on the same topics, ``origin`` (ns, as the previews carry it) takes one: the samples its previews cover,
    the commands, records and diagnostics received meanwhile.
    """
    path = Path(path)
    present = list_topics(path)
    ns = bench_namespace(path, present, namespace)
    topics = _Topics.of(ns)
    notes: list[str] = []
    series = _read_series(path, present, topics, ns, law, notes)
    js = series[topics.joint_states]
    assert isinstance(js, JointStateSeries)
    previews, span, in_span, end_ns = _one_experiment(path, present, topics, series, js, origin, notes)
    sel = _sample_order(js, in_span, topics.joint_states, notes)
    all_stamps, all_recv = js.t_stamp_ns[sel], js.t_recv_ns[sel]
    scenario = scenario_of_run(path, ns, int(all_recv.min()), end_ns, trajectory, trajectory_params, notes)

    recs = controller_records(path, series.get(topics.state), topics.state, law, all_stamps, notes)
    rec_pos = recs.raw("position_rad") if recs.has("position_rad") else None
    cols = controlled_columns(js, rec_pos, recs.index, scenario)
    n_j = len(cols)
    del rec_pos
    origin_ns = previews[-1].origin_ns if previews else None
    all_t, origin_known = experiment_time(all_stamps, recs.per_sample("t_s", 1)[:, 0], origin_ns, notes)
    window = _experiment_window(path, all_t, origin_known, keep_preroll, t_max_s, notes)
    t, stamps, recv = all_t[window], all_stamps[window], all_recv[window]
    position, velocity = js.position[sel][window][:, cols], js.velocity[sel][window][:, cols]
    names = js.names
    del js, series[topics.joint_states], sel, all_recv   # what the samples gave is in the arrays above
    release(path, topics.joint_states)  # and not kept by a held-open bag either

    reference = _reference(path, topics, previews, recs, window, t, n_j, notes)
    cmd_recv, cmd_vals, labels, command = _held_commands(series.get(topics.commands), topics.commands, recs, recv,
                                                         notes)
    answered = _answered_samples(recs, cmd_recv, cmd_vals, all_stamps, notes)
    # the records have given what they give: free them before the timing's own arrays
    sliding = recs.per_sample("sliding", n_j)[window]
    plant_share = _plant_stale_share(series.get(topics.diagnostics))
    del recs, cmd_vals, all_stamps
    series.clear()

    timing = _timing(stamps, recv, cmd_recv, answered, present, plant_share)
    latency_col, fresh_col = _answer_columns(stamps, recv, cmd_recv, answered)
    segs = list(segments) if segments is not None else run_segments(scenario, t, n_j, notes)
    joint_names = tuple(names[c] for c in cols) if names else tuple(f"joint{j}" for j in range(n_j))
    n_in = command.shape[1]
    input_names = tuple(f"u{m}" for m in range(n_in)) if n_in > 1 else ("u",)
    result = SimResult(
        t_s=t, reference=reference, position=position, velocity=velocity, command=command,
        sliding=sliding, joint_names=joint_names, input_names=input_names,
        command_unit=command_unit(labels, scenario), segments=segs,
        wall_s=float(recv[-1] - recv[0]) / NS_PER_S, sim_s=float(t[-1] - t[0]),
    )
    return BagRun(path=path, result=result, stamp_ns=stamps, timing=timing, scenario=scenario,
                  extra={"latency_ms": latency_col, "fresh_command": fresh_col}, notes=notes, namespace=ns,
                  span_ns=span)


def _read_series(path: Path, present: Mapping[str, TopicSummary], topics: _Topics, namespace: str, law: str | None,
                 notes: list[str]) -> dict[str, JointStateSeries | FloatArraySeries]:
    """The loop's topics present in the bag as series: the plant's samples (at least two) by its joint names (the
    run's record names the plant: another publisher's are left out), of the controller's records the fields read
    here (a record has a dozen more: gains, estimates)."""
    js_t = topics.joint_states
    if js_t not in present:
        have = ", ".join(sorted(present)) or "none"
        raise BagError(f"bag {path}: no {js_t} (the plant's samples); topics present: {have}")
    roots = (tp.JOINT_STATES, tp.CONTROLLER_STATE, tp.CONTROLLER_COMMANDS, tp.PLANT_DIAGNOSTICS)
    wanted = [t for t, root in zip(topics[:4], roots, strict=True)
              if t in present and present[t].msgtype in (tp.TOPIC_TYPES[root], record_type_of_topic(root))]
    fields = STATE_FIELDS if law is not None else STATE_FIELDS - {"law_index"}
    plant = read_experiment(path, namespace).get("plant")
    joints = {js_t: PLANT_JOINTS[plant]} if isinstance(plant, str) and plant in PLANT_JOINTS else None
    series = read_topics(path, wanted, fields={topics.state: fields}, joints=joints)
    js = series[js_t]
    if not isinstance(js, JointStateSeries) or len(js) < 2:
        raise BagError(f"bag {path}: {js_t} holds {len(js)} message(s); at least two are needed")
    if js.foreign:
        notes.append(f"{js.foreign} {js_t} messages of another publisher (joints {list(js.foreign_names[0])}) "
                     "left out")
    return series


def _one_experiment(path: Path, present: Mapping[str, TopicSummary], topics: _Topics,
                    series: dict[str, JointStateSeries | FloatArraySeries], js: JointStateSeries, origin: int | None,
                    notes: list[str]) -> tuple[list[Preview], tuple[int, int] | None, NDArray[np.bool_], int | None]:
    """The chosen experiment's previews, its stamps (None: the whole bag), which samples are in it, and the receive
    time (ns) after which the bag records another experiment (None: none). With several origins, the controller's
    records, the commands and the diagnostics in ``series`` are cut to those received meanwhile."""
    ref_t = topics.reference
    has_preview = ref_t in present and present[ref_t].msgtype == tp.TOPIC_TYPES[tp.REFERENCE]
    previews, span = choose_origin(path, ref_t, read_previews(path, ref_t) if has_preview else [], origin)
    in_span = np.ones(len(js), bool)
    end_ns: int | None = None
    if span is not None:
        in_span = (js.t_stamp_ns >= span[0]) & (js.t_stamp_ns < span[1])
        if np.count_nonzero(in_span) < 2:
            raise BagError(f"bag {path}: {int(np.count_nonzero(in_span))} {topics.joint_states} sample(s) of origin "
                           f"{origin} ns")
        for topic in (topics.state, topics.commands, topics.diagnostics):
            sub = series.get(topic)
            if isinstance(sub, FloatArraySeries):
                series[topic] = windowed(sub, between(js.t_recv_ns, in_span, sub.t_recv_ns))
        ends = js.t_recv_ns[~in_span & (js.t_recv_ns > js.t_recv_ns[in_span].max())]
        end_ns = int(ends.min()) if ends.size else None
        notes.append(f"experiment of origin {origin} ns: {int(np.count_nonzero(~in_span))} samples of the bag's "
                     "other experiments left out")
    return previews, span, in_span, end_ns


def _sample_order(js: JointStateSeries, in_span: NDArray[np.bool_], js_t: str, notes: list[str]) -> NDArray[np.intp]:
    """The samples of the experiment, sorted by stamp, each stamp once (indices into ``js``)."""
    order = np.argsort(js.t_stamp_ns, kind="stable")
    order = order[in_span[order]]
    keep = np.concatenate([[True], np.diff(js.t_stamp_ns[order]) > 0])
    if not keep.all():
        notes.append(f"{int(np.count_nonzero(~keep))} repeated {js_t} stamps dropped")
    return order[keep]


def _experiment_window(path: Path, all_t: NDArray[np.float64], origin_known: bool, keep_preroll: bool,
                       t_max_s: float | None, notes: list[str]) -> NDArray[np.bool_]:
    """The samples analysed: t_s >= 0 when the bag says where t_s = 0 is (unless ``keep_preroll``), t_s <=
    ``t_max_s``; at least two."""
    window = np.ones(all_t.size, bool)
    if origin_known and not keep_preroll:
        window = all_t >= 0.0
        if np.count_nonzero(~window):
            notes.append(f"{int(np.count_nonzero(~window))} pre-roll samples (t_s < 0) left out")
    if t_max_s is not None:
        late = all_t > t_max_s + 1e-9
        if np.count_nonzero(late & window):
            notes.append(f"{int(np.count_nonzero(late & window))} samples after t_s = {t_max_s:g} s left out")
        window &= ~late
    if np.count_nonzero(window) < 2:
        raise BagError(f"bag {path}: {int(np.count_nonzero(window))} sample(s) at t_s >= 0; the run never started "
                       "(no reference origin reached); --keep-preroll analyses what is there")
    return window


def _reference(path: Path, topics: _Topics, previews: Sequence[Preview], recs: ControllerRecords,
               window: NDArray[np.bool_], t: NDArray[np.float64], n_j: int, notes: list[str]) -> NDArray[np.float64]:
    """The reference per sample: the controller's records, then the previews, then interpolation."""
    reference = recs.per_sample("reference_rad", n_j)[window]
    missing = ~np.isfinite(reference).all(axis=1)
    if missing.any() and previews:
        full = with_values(path, topics.reference, previews, previews_used(previews, t[missing]))
        reference[missing] = preview_reference(full, t[missing], n_j)
        del full
    if not np.isfinite(reference).any():
        raise BagError(f"bag {path}: no reference recorded ({topics.state} records or {topics.reference} previews)")
    if not np.isfinite(reference).all():
        notes.append(f"{int(np.count_nonzero(~np.isfinite(reference).all(axis=1)))} samples: reference interpolated")
        reference = fill_gaps(t, reference)
    ref_ok = recs.per_sample("reference_ok", 1)[window, 0]
    if np.any(ref_ok == 0.0):
        notes.append(f"{int(np.count_nonzero(ref_ok == 0.0))} samples stepped on a held (stale) reference")
    return reference


def _held_commands(cmd: JointStateSeries | FloatArraySeries | None, cmd_t: str, recs: ControllerRecords,
                   recv: NDArray[np.int64], notes: list[str]
                   ) -> tuple[NDArray[np.int64], NDArray[np.float64], tuple[str, ...], NDArray[np.float64]]:
    """The commands as the plant held them: (receive times, values, layout labels, the command per sample)."""
    labels: tuple[str, ...] = ()
    if isinstance(cmd, FloatArraySeries) and len(cmd):
        cmd_recv, cmd_vals = sorted_by(cmd.t_recv_ns, cmd.data)
        n_in, labels = cmd_vals.shape[1], cmd.labels
    else:
        cmd_recv, cmd_vals = np.zeros(0, np.int64), np.zeros((0, 0))
        n_in = recs.width("command") if recs.has("command") else 1
        notes.append(f"no {cmd_t} recorded: command taken as the safe input 0")
    command = applied_commands(recv, cmd_recv, cmd_vals, n_in)
    if not cmd_recv.size or cmd_recv[0] > recv[0]:
        notes.append("samples before the first command: the plant's safe input (0) is taken as applied")
    return cmd_recv, cmd_vals, labels, command


def _answered_samples(recs: ControllerRecords, cmd_recv: NDArray[np.int64], cmd_vals: NDArray[np.float64],
                      stamps: NDArray[np.int64], notes: list[str]) -> NDArray[np.int64] | None:
    """Per command, the stamp of the sample it answers (-1: unknown), through its controller record; None without
    records."""
    if recs.series is None or not cmd_recv.size or not recs.has("command"):
        return None
    r_order = np.argsort(recs.series.t_recv_ns, kind="stable")
    r_recv, r_command = sorted_by(recs.series.t_recv_ns, recs.raw("command"))
    pairs = pair_commands(cmd_recv, cmd_vals, r_recv, r_command)
    del r_recv, r_command
    answered = np.full(cmd_recv.size, -1, np.int64)
    ok = pairs >= 0
    sample = recs.index[r_order[pairs[ok]]]
    answered[ok] = np.where(sample >= 0, stamps[np.maximum(sample, 0)], -1)
    if np.any(~ok):
        notes.append(f"{int(np.count_nonzero(~ok))} commands without a controller record")
    return answered


def _timing(stamps: NDArray[np.int64], recv: NDArray[np.int64], cmd_recv: NDArray[np.int64],
            answered: NDArray[np.int64] | None, present: Mapping[str, TopicSummary],
            plant_share: float | None) -> dict[str, Any]:
    """The loop's timing from the bag's receive times; the stale share the plant's own count when it recorded it."""
    timing = loop_timing(stamps, recv, cmd_recv if cmd_recv.size else None, answered_stamp_ns=answered,
                         messages={k: v.count for k, v in present.items()})
    timing["stale_source"] = "bag receive times"
    if plant_share is not None:
        timing["stale_command_fraction_bag"] = timing["stale_command_fraction"]
        timing["stale_command_fraction"] = plant_share
        timing["stale_source"] = "plant diagnostics"
    return timing


def _answer_columns(stamps: NDArray[np.int64], recv: NDArray[np.int64], cmd_recv: NDArray[np.int64],
                    answered: NDArray[np.int64] | None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per sample: the latency (ms) of its first answer (NaN: none), and 1 when a fresh command came in for the
    step that follows it (NaN for the last sample)."""
    n = stamps.size
    latency_col = np.full(n, np.nan)
    if cmd_recv.size:
        lat, idx = command_latency_ns(stamps, recv, cmd_recv, answered)
        for i in np.nonzero(idx >= 0)[0][::-1]:  # the first answer of a sample
            latency_col[idx[i]] = lat[i] / NS_PER_MS
        fresh = ~stale_steps(recv, cmd_recv, idx if answered is not None else None)
    else:
        fresh = np.zeros(n - 1, bool)
    return latency_col, np.concatenate([fresh.astype(float), [np.nan]])




def _plant_stale_share(diag: Any) -> float | None:
    """The plant's own count of steps without a fresh command (last finite share), if recorded."""
    if not isinstance(diag, FloatArraySeries) or not len(diag):
        return None
    fields = field_slices(diag)
    if "share_without_fresh_command" not in fields:
        return None
    share = diag.data[:, fields["share_without_fresh_command"]][:, 0]
    finite = share[np.isfinite(share)]
    return float(finite[-1]) if finite.size else None
