"""Read a recorded run back: align reference, state and command on the plant's sample times.

A bag written by the recorder (or by ``ros2 bag record``) holds the loop's topics
(:mod:`smc_msgs_py.topics`, layouts in :mod:`smc_msgs_py.layouts`). :func:`load_run`
turns it into the offline simulator's :class:`~smc_control.simulator.SimResult`, so the
metrics (``SimResult.metrics`` -> :func:`smc_control.metrics.compute_metrics`) and the
CSV columns (``SimResult.columns``) are the very same code as ``smc sim``'s, plus the
loop's timing (:mod:`smc_control.analysis.timing`).

Choices made here (also in ``docs/analysis.md``):

- **Sample times** are the ``/joint_states`` header stamps (the plant's sample times),
  sorted, a repeated stamp kept once. A ``/controller/state`` record belongs to the
  sample whose stamp is nearest its ``stamp_s`` within :data:`STAMP_MATCH_NS` (a float
  second at 1.8e9 s resolves 0.24 us).
- **Experiment time** ``t_s`` (the time the trajectory and its segments are written in)
  is the controller's own ``t_s`` for samples it stepped on; for other samples,
  (stamp - origin), the origin taken from the ``/reference`` preview header (exact), else
  estimated from the controller records (stamp_s - t_s, median), else the first stamp.
- **Reference**: the controller's recorded ``reference_rad`` (what the loop was told);
  samples without a record take the value of the ``/reference`` preview at their time
  (:meth:`smc_msgs_py.conversions.Preview.at`), else linear interpolation between the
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
  trajectory than the bag's is refused (:class:`ScenarioMismatchError`).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smc_control.analysis.timing import NS_PER_MS, command_latency_ns, loop_timing, stale_steps
from smc_control.bags import (
    BagError,
    FloatArraySeries,
    JointStateSeries,
    list_topics,
    read_messages,
    read_topics,
    release,
)
from smc_control.sim_result import SimResult
from smc_msgs_py import topics as tp
from smc_msgs_py.layouts import UNIT_LABEL_MODES
from smc_msgs_py.preview import Preview, PreviewError, read_preview
from smc_msgs_py.schema import ParameterError
from smc_plant_sim.registry import PLANT_JOINTS
from smc_plant_sim.trajectory_base import Segment, Trajectory

__all__ = [
    "STAMP_MATCH_NS",
    "BagRun",
    "ScenarioMismatchError",
    "load_run",
    "match_stamps",
    "pair_commands",
    "preview_reference",
    "read_experiment",
    "read_parameters",
    "scenario_from_parameters",
]

STAMP_MATCH_NS = 2_000
"""Largest difference (ns) between a record's float ``stamp_s`` and a sample stamp that still matches."""
NS_PER_S = 1_000_000_000
STATE_FIELDS = frozenset({"stamp_s", "t_s", "law_index", "reference_ok", "position_rad", "reference_rad", "sliding",
                          "command"})
"""The ``/controller/state`` fields :func:`load_run` uses."""
PARAMETER_EVENTS = "/parameter_events"
SCENARIO_FILE = "scenario.json"
PARAMS_FILE = "params.yaml"
START_PARAMETERS = frozenset({"start_time_ns"})
"""Parameters a node sets once when the experiment starts (the reference node's origin): not run-time changes."""
_PARAM_HOLDERS = {"plant": "plant", "law": "controller", "surface": "controller", "trajectory": "reference"}
"""Scenario key -> the node whose parameter of that name is read first."""


class ScenarioMismatchError(ParameterError):
    """What the user said about a run (``--trajectory``) contradicts what its bag records."""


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


# -- scenario ------------------------------------------------------------------------------------------------


def _param_value(value: Any) -> Any:
    """A ``rcl_interfaces/ParameterValue`` as a Python value (type codes of ParameterType)."""
    kind = int(value.type)
    plain = {1: value.bool_value, 2: value.integer_value, 3: value.double_value, 4: value.string_value}
    if kind in plain:
        v = plain[kind]
        return bool(v) if kind == 1 else int(v) if kind == 2 else float(v) if kind == 3 else str(v)
    arrays = {5: "byte_array_value", 6: "bool_array_value", 7: "integer_array_value",
              8: "double_array_value", 9: "string_array_value"}
    if kind in arrays:
        return [x.item() if hasattr(x, "item") else x for x in getattr(value, arrays[kind])]
    return None


def read_parameters(path: str | Path, until_ns: int | None = None,
                    end_ns: int | None = None) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """Parameters per node from ``/parameter_events`` (events up to ``until_ns``), and the later changes.

    Returns ({node: {name: value}}, ["node.name = value at t ns", ...]). A bag without the
    topic gives ({}, []). :data:`START_PARAMETERS` are start-up values whenever they come, and so is a
    parameter's declaration (``new_parameters``: a node that came up after the first sample, as under ``ros2
    launch``, states its values, it does not change them; the first declaration counts).
    Events logged after ``end_ns`` (another experiment's, in a bag of several) are left out.
    """
    path = Path(path)
    if PARAMETER_EVENTS not in list_topics(path):
        return {}, []
    nodes: dict[str, dict[str, Any]] = {}
    later: list[str] = []
    for t_ns, msg in read_messages(path, PARAMETER_EVENTS):
        if end_ns is not None and t_ns > end_ns:
            break
        node = str(msg.node).lstrip("/")
        values = nodes.setdefault(node, {})
        for p in msg.new_parameters:
            if until_ns is None or t_ns <= until_ns or str(p.name) not in values:
                values[str(p.name)] = _param_value(p.value)
        for p in msg.changed_parameters:
            value = _param_value(p.value)
            if until_ns is None or t_ns <= until_ns or str(p.name) in START_PARAMETERS:
                values[str(p.name)] = value
            else:
                later.append(f"{node}.{p.name} = {value!r} at log time {t_ns} ns")
    return nodes, later


def read_experiment(path: str | Path, namespace: str = "/", until_ns: int | None = None) -> dict[str, Any]:
    """The run's ``/smc_run/experiment`` record (plant, law, surface, trajectory, ``parameters`` by node, faults)
    of the bench in ``namespace``, ``{}`` when the bag has none or it is not readable. In a bag of several runs,
    ``until_ns`` takes the last record logged up to then (the run that was going on), else the first."""
    from smc_control.fault_plan import EXPERIMENT_TOPIC, decode

    topic = tp.in_namespace(EXPERIMENT_TOPIC, namespace)
    if topic not in list_topics(path):
        return {}
    found: dict[str, Any] = {}
    for t_ns, msg in read_messages(path, topic):
        if found and (until_ns is None or t_ns > until_ns):
            break
        try:
            found = decode(str(msg.data))
        except ValueError:
            continue
    return found


def _from_experiment(record: Mapping[str, Any]) -> dict[str, Any]:
    """The scenario (as :func:`scenario_from_parameters` gives it) of an ``/smc_run/experiment`` record."""
    nodes = record.get("parameters")
    out = scenario_from_parameters(nodes) if isinstance(nodes, Mapping) else {}
    for key in ("plant", "law", "surface", "trajectory"):
        if isinstance(record.get(key), str) and record[key]:
            out[key] = record[key]
    return out


def _from_file(path: Path) -> dict[str, Any]:
    """A ``scenario.json`` in or beside the bag folder ({"plant": ..., "law": ..., ...}), if any."""
    for candidate in (path / SCENARIO_FILE, path.with_name(path.name + "." + SCENARIO_FILE)):
        if candidate.is_file():
            try:
                data = json.loads(candidate.read_text())
            except (OSError, ValueError):
                continue
            if isinstance(data, dict):
                return data
    return {}


def _from_params_file(path: Path) -> dict[str, dict[str, Any]]:
    """Node parameters from the ROS 2 parameters file ``smc run`` writes (``<bag>_run/params.yaml``)."""
    # `smc run --bag DIR` writes DIR_run/params.yaml; `smc demo` writes runs/<stamp>/{bag,params.yaml}
    found = [c for c in (path.with_name(path.name + "_run") / PARAMS_FILE, path.parent / PARAMS_FILE) if c.is_file()]
    if not found:
        return {}
    candidate = found[0]
    from ruamel.yaml import YAML

    try:
        data = YAML(typ="safe").load(candidate.read_text())
    except Exception:  # a file that is not YAML: ignored
        return {}
    nodes: dict[str, dict[str, Any]] = {}
    if isinstance(data, dict):
        for node, body in data.items():
            params = body.get("ros__parameters") if isinstance(body, dict) else None
            if isinstance(params, dict):
                nodes[str(node).lstrip("/")] = dict(params)
    return nodes


def scenario_from_parameters(nodes: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The run's scenario from node parameters.

    ``plant`` is read from the plant node first, ``law`` and ``surface`` from the controller,
    ``trajectory`` from the reference node (then from any node that has the name). The
    trajectory's parameters are the reference node's parameters that are fields of the
    trajectory's parameter set; the plant's, the plant node's; the law's, the controller's
    ``<law>.<gain>`` parameters.
    """
    out: dict[str, Any] = {}
    holder: dict[str, str] = {}
    for key, preferred in _PARAM_HOLDERS.items():
        order = [preferred] + [n for n in nodes if n != preferred]
        for node in order:
            value = nodes.get(node, {}).get(key)
            if isinstance(value, str) and value:
                out[key] = value
                holder[key] = node
                break
    if "trajectory" in out:
        try:
            from smc_msgs_py.schema import fields_of
            from smc_plant_sim.registry import trajectory_class

            names = {f.name for f in fields_of(trajectory_class(out["trajectory"]).params_type)}
        except Exception:  # a name the registry does not know: no parameters then
            names = set()
        params = nodes.get(holder["trajectory"], {})
        out["trajectory_params"] = {k: v for k, v in params.items() if k in names}
    if "plant" in out:
        out["plant_params"] = {k: v for k, v in nodes.get(holder["plant"], {}).items() if k != "plant"}
    if "law" in out:
        prefix = out["law"] + "."
        law_node = nodes.get(holder["law"], {})
        out["law_params"] = {k.removeprefix(prefix): v for k, v in law_node.items() if k.startswith(prefix)}
    return out


def _trajectory(scenario: Mapping[str, Any], n_joints: int) -> Trajectory | None:
    name = scenario.get("trajectory")
    if not name:
        return None
    from smc_plant_sim.registry import make_trajectory

    return make_trajectory(str(name), dict(scenario.get("trajectory_params") or {}), n_joints=n_joints)


# -- alignment (pure functions on arrays) ------------------------------------------------------------------


def match_stamps(sample_ns: NDArray[np.int64], record_stamp_s: NDArray[np.float64],
                 tol_ns: int = STAMP_MATCH_NS) -> NDArray[np.int64]:
    """Index of the sample each record belongs to (-1: none within ``tol_ns``); ``sample_ns`` sorted.

    The float stamps are compared as offsets from the first sample, so no precision is lost
    to the epoch's size beyond that of ``stamp_s`` itself.
    """
    if sample_ns.size == 0:
        return np.full(record_stamp_s.size, -1, np.int64)
    base = int(sample_ns[0])
    rel = np.rint((record_stamp_s - base / NS_PER_S) * NS_PER_S)
    rel = np.where(np.isfinite(rel), rel, -1e30)
    s_rel = (sample_ns - base).astype(float)
    pos = np.clip(np.searchsorted(s_rel, rel), 1, max(s_rel.size - 1, 1))
    left = np.clip(pos - 1, 0, s_rel.size - 1)
    right = np.clip(pos, 0, s_rel.size - 1)
    pick = np.where(np.abs(s_rel[left] - rel) <= np.abs(s_rel[right] - rel), left, right)
    ok = np.abs(s_rel[pick] - rel) <= tol_ns
    return np.where(ok, pick, -1).astype(np.int64)


def _same(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Row-wise equality within 1e-12, NaN equal to NaN."""
    close = (np.abs(a - b) <= 1e-12) | (np.isnan(a) & np.isnan(b))
    return np.asarray(np.all(close, axis=-1))


PAIR_BLOCK = 65536
"""Commands paired with their records a block at a time (:func:`pair_commands`)."""


def pair_commands(cmd_recv_ns: NDArray[np.int64], cmd_values: NDArray[np.float64], rec_recv_ns: NDArray[np.int64],
                  rec_command: NDArray[np.float64]) -> NDArray[np.int64]:
    """The controller record each command message belongs to (-1: none); both sorted by receive time.

    The controller publishes a command and its record together; a command pairs with the
    record nearest it on the recorder's clock whose ``command`` field holds the same values
    (so a lost message on either topic does not shift the pairing). Each record pairs once.
    """
    out = np.full(cmd_recv_ns.size, -1, np.int64)
    n_rec = rec_recv_ns.size
    if n_rec == 0 or cmd_recv_ns.size == 0:
        return out
    width = min(cmd_values.shape[1], rec_command.shape[1])
    cmd_v, rec_v = cmd_values[:, :width], rec_command[:, :width]
    pos = np.searchsorted(rec_recv_ns, cmd_recv_ns)
    # the nearest record and the equality test a block of commands at a time: a 10-minute bag's full-length
    # temporaries would be most of the read-back's peak memory
    nearest = np.empty(cmd_recv_ns.size, np.int64)
    ok = np.empty(cmd_recv_ns.size, bool)
    for lo in range(0, cmd_recv_ns.size, PAIR_BLOCK):
        hi = lo + PAIR_BLOCK
        at, t = pos[lo:hi], cmd_recv_ns[lo:hi]
        left, right = np.clip(at - 1, 0, n_rec - 1), np.clip(at, 0, n_rec - 1)
        near = np.where(np.abs(rec_recv_ns[left] - t) <= np.abs(rec_recv_ns[right] - t), left, right)
        nearest[lo:hi] = near
        ok[lo:hi] = _same(rec_v[near], cmd_v[lo:hi])
    taken = np.zeros(n_rec, bool)
    first_use = np.zeros(cmd_recv_ns.size, bool)
    idx = np.nonzero(ok)[0]
    chosen = nearest[idx]
    if chosen.size < 2 or bool(np.all(chosen[1:] >= chosen[:-1])):  # sorted (both sides are): first of each run
        first = np.flatnonzero(np.concatenate(([True], chosen[1:] != chosen[:-1]))) if chosen.size else chosen
    else:
        _, first = np.unique(chosen, return_index=True)
    del chosen
    first_use[idx[first]] = True
    out[first_use] = nearest[first_use]
    taken[nearest[first_use]] = True
    for i in np.nonzero(~first_use)[0]:  # the few the fast path left: look at the neighbours
        p = int(pos[i])
        cands = [c for c in (p - 2, p - 1, p, p + 1) if 0 <= c < n_rec and not taken[c]]
        cands.sort(key=lambda c: abs(int(rec_recv_ns[c]) - int(cmd_recv_ns[i])))
        for c in cands:
            if _same(rec_v[c], cmd_v[i]):
                out[i] = c
                taken[c] = True
                break
    return out


def _applied_commands(sample_recv_ns: NDArray[np.int64], cmd_recv_ns: NDArray[np.int64],
                      cmd_values: NDArray[np.float64], n_inputs: int) -> NDArray[np.float64]:
    """Per sample k: the last command received before sample k+1 (see the module docstring)."""
    n = sample_recv_ns.size
    out = np.zeros((n, n_inputs))
    if cmd_recv_ns.size == 0 or n == 0:
        return out
    limit = np.empty(n, np.int64)
    limit[:-1] = sample_recv_ns[1:]
    limit[-1] = max(int(sample_recv_ns[-1]), int(cmd_recv_ns[-1])) + 1
    last = np.searchsorted(cmd_recv_ns, limit, side="left") - 1
    ok = last >= 0
    out[ok] = cmd_values[last[ok], :n_inputs]
    return out


def _fill_gaps(t: NDArray[np.float64], values: NDArray[np.float64]) -> NDArray[np.float64]:
    """Linear interpolation over NaN rows, column by column (held at the ends)."""
    out = values.copy()
    for j in range(out.shape[1]):
        col = out[:, j]
        good = np.isfinite(col)
        if good.any() and not good.all():
            col[~good] = np.interp(t[~good], t[good], col[good])
    return out


# -- reading a bag -------------------------------------------------------------------------------------------


def _fields(series: FloatArraySeries) -> dict[str, slice]:
    offsets: dict[str, slice] = {}
    start = 0
    for label, size in zip(series.labels, series.sizes, strict=True):
        offsets[label] = slice(start, start + size)
        start += size
    return offsets


def _controlled_columns(js: JointStateSeries, rec_pos: NDArray[np.float64] | None, rec_index: NDArray[np.int64],
                        scenario: Mapping[str, Any]) -> list[int]:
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


def _read_previews(path: Path, topic: str = tp.REFERENCE) -> list[Preview]:
    """Every decodable ``/reference`` preview, by increasing ``t_first_s``, WITHOUT its samples (a
    :class:`_Header`: ``values`` empty, ``message`` its index in the topic, for :func:`_with_values`): a 10-minute
    run has some 17 000 previews of 1000 values, and only the few samples without a controller record need any."""
    previews: list[Preview] = []
    for i, (_, msg) in enumerate(read_messages(path, topic)):
        try:
            p = read_preview(msg)
        except PreviewError:
            continue
        previews.append(_Header(p.origin_ns, p.t_first_s, p.dt_s, p.n_samples, p.n_joints, p.n_derivatives, (), i))
    previews.sort(key=lambda p: p.t_first_s)
    return previews


@dataclass(frozen=True)
class _Header(Preview):
    """A preview without its samples, and which message of its topic it is."""

    message: int = -1


def _with_values(path: Path, topic: str, previews: Sequence[Preview], wanted: Sequence[int]) -> list[Preview]:
    """``previews`` with the samples of those at positions ``wanted`` read again from the bag (the others as
    they are)."""
    by_message = {p.message: k for k in wanted if isinstance(p := previews[k], _Header)}
    out = list(previews)
    if not by_message:
        return out
    last = max(by_message)
    for i, (_, msg) in enumerate(read_messages(path, topic)):
        if i in by_message:
            out[by_message[i]] = read_preview(msg)
        if i >= last:
            break
    return out


def _previews_used(previews: Sequence[Preview], t_s: NDArray[np.float64]) -> list[int]:
    """The positions in ``previews`` that :func:`preview_reference` reads at times ``t_s``."""
    if not previews:
        return []
    firsts = np.array([p.t_first_s for p in previews])
    i = np.searchsorted(firsts, t_s + 1e-9, side="right") - 1
    return sorted(int(k) for k in np.unique(i[i >= 0]))


def preview_reference(previews: Sequence[Preview], t_s: NDArray[np.float64], n_joints: int) -> NDArray[np.float64]:
    """Reference (rad) of ``n_joints`` joints at experiment times ``t_s`` from the latest preview that
    starts at or before each time and covers it; NaN where none does."""
    out = np.full((t_s.size, n_joints), np.nan)
    if not previews:
        return out
    firsts = np.array([p.t_first_s for p in previews])
    for k, tk in enumerate(t_s):
        i = int(np.searchsorted(firsts, tk + 1e-9, side="right")) - 1
        if i < 0:
            continue
        p = previews[i]
        if p.covers(float(tk)) and p.n_joints >= n_joints:
            ref, _ = p.at(float(tk))
            out[k] = [r[0] for r in ref[:n_joints]]
    return out


class _Records:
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
        self.fields = _fields(series)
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


def _experiment_time(stamps: NDArray[np.int64], t_ctrl: NDArray[np.float64], origin: int | None,
                     notes: list[str]) -> tuple[NDArray[np.float64], bool]:
    """(experiment time per sample, whether the bag gave an origin)."""
    good = np.isfinite(t_ctrl)
    if origin is None and good.any():
        origin = int(np.median(stamps[good] - np.rint(t_ctrl[good] * NS_PER_S)))
    known = origin is not None
    if origin is None:
        origin = int(stamps[0])
        notes.append("no experiment time origin in the bag: time counted from the first sample")
    from_stamps = (stamps - origin) / NS_PER_S
    t = from_stamps.copy()
    t[good] = t_ctrl[good]
    if np.any(np.diff(t) <= 0.0):
        notes.append("controller t_s not monotonic with the stamps: experiment time from the stamps")
        return from_stamps, known
    return t, known


def _segments(scenario: Mapping[str, Any], t: NDArray[np.float64], n_joints: int,
              notes: list[str]) -> list[Segment]:
    traj = None
    try:
        traj = _trajectory(scenario, n_joints)
    except Exception as err:  # a name or value the registry refuses
        notes.append(f"trajectory {scenario.get('trajectory')!r} not usable ({err}): no per-step metrics")
    if traj is not None:
        return traj.segments()
    if scenario.get("trajectory") is None:
        notes.append("trajectory unknown (not in the bag; give --trajectory): no per-step metrics")
    return [Segment(float(t[0]), float(t[-1]) + 1e-9, "smooth", joint=j) for j in range(n_joints)]


def _command_unit(labels: Sequence[str], scenario: Mapping[str, Any]) -> str:
    if labels and labels[0] in UNIT_LABEL_MODES:
        return UNIT_LABEL_MODES[labels[0]]
    if scenario.get("plant"):
        try:
            from smc_control.scenario import make_plant

            return str(make_plant(str(scenario["plant"])).input_mode)
        except Exception:  # unknown plant
            pass
    return "unknown"


class MixedBagError(BagError):
    """A bag that holds more than one experiment (``smc analyze`` exit 2)."""


def _records_of_law(series: FloatArraySeries, law: str) -> FloatArraySeries:
    """The records of the controller that ran ``law`` (their ``law_index`` field)."""
    from smc_control.laws import LAWS

    names = tuple(LAWS)
    if law not in names:
        raise BagError(f"--law {law!r}: accepted {', '.join(names)}")
    fields = _fields(series)
    if "law_index" not in fields:
        raise BagError(f"{series.topic} has no law_index field: the records cannot be told apart by law")
    return _windowed(series, series.data[:, fields["law_index"]][:, 0] == float(names.index(law)))


def _bench_namespace(path: Path, present: Mapping[str, Any], namespace: str | None) -> str:
    """The namespace of the bench to read: ``namespace`` if given (checked), else the only one in the bag."""
    found = tp.bench_namespaces(present)
    if namespace is not None:
        try:
            ns = tp.check_namespace(namespace)
        except ValueError as err:
            raise BagError(str(err)) from None
        if found and ns not in found:
            raise BagError(f"bag {path}: no bench in namespace {ns}; the bag holds {', '.join(found)}")
        return ns
    if len(found) > 1:
        raise MixedBagError(f"bag {path}: holds the topics of {len(found)} benches (namespaces {', '.join(found)}); "
                            "choose one with --namespace")
    return found[0] if found else "/"


def _origin_spans(previews: Sequence[Preview]) -> dict[int, tuple[int, int]]:
    """Per experiment origin, the stamps (ns) its previews cover: from the first preview's first sample to one
    sample period past the last one's last (the pre-roll included: the first preview comes with the origin's
    setting, before it)."""
    spans: dict[int, tuple[int, int]] = {}
    for p in previews:
        lo = p.origin_ns + round(p.t_first_s * NS_PER_S)
        hi = p.origin_ns + round((p.t_last_s + p.dt_s) * NS_PER_S)
        old = spans.get(p.origin_ns, (lo, hi))
        spans[p.origin_ns] = (min(old[0], lo), max(old[1], hi))
    return spans


def _choose_origin(path: Path, topic: str, previews: Sequence[Preview],
                   origin: int | None) -> tuple[list[Preview], tuple[int, int] | None]:
    """The previews of the experiment to read and the stamps (ns) its samples lie in (None: the whole bag).

    A bag of one origin is read whole (``origin``, if given, must be that one). Of several, ``origin`` chooses one
    (:class:`MixedBagError` without it, naming the choices), provided no other experiment's previews cover the
    same times: two experiments that ran at once on the same topics cannot be told apart."""
    spans = _origin_spans(previews)
    if origin is not None and spans and origin not in spans:
        raise ScenarioMismatchError(f"--origin {origin}: bag {path} has no experiment of that origin; {topic} holds "
                                    f"{_origin_choices(spans)}")
    if len(spans) <= 1:
        return list(previews), None
    overlaps = [(a, b) for a in spans for b in spans
                if a < b and spans[a][0] < spans[b][1] and spans[b][0] < spans[a][1]]
    if origin is None or any(origin in pair for pair in overlaps):
        if overlaps:
            a, b = next(pair for pair in overlaps if origin in pair) if origin is not None else overlaps[0]
            raise MixedBagError(f"bag {path}: {topic} holds {len(spans)} experiment origins, and those of {a} and {b} "
                                "ns ran at the same time: their samples cannot be told apart; record each bench in its "
                                "own namespace or domain")
        raise MixedBagError(f"bag {path}: {topic} holds {len(spans)} experiment origins ({_origin_choices(spans)}): "
                            "several experiments were recorded one after another; choose one with --origin ORIGIN_NS")
    return [p for p in previews if p.origin_ns == origin], spans[origin]


def _origin_choices(spans: Mapping[int, tuple[int, int]]) -> str:
    """``<origin> ns (a s long), ...`` for a message: what ``--origin`` accepts."""
    return ", ".join(f"{o} ns ({(hi - lo) / NS_PER_S:.3g} s of previews)" for o, (lo, hi) in sorted(spans.items()))


def _between(t_ns: NDArray[np.int64], keep: NDArray[np.bool_], values: NDArray[np.int64]) -> NDArray[np.bool_]:
    """Where ``values`` (receive times) fall strictly between the last ``t_ns`` left out before the first kept one
    and the first left out after the last kept one: the stretch of the recording that belongs to the kept samples."""
    kept, dropped = t_ns[keep], t_ns[~keep]
    if not kept.size:
        return np.zeros(values.size, bool)
    before, after = dropped[dropped < kept.min()], dropped[dropped > kept.max()]
    lo = before.max() if before.size else np.iinfo(np.int64).min
    hi = after.min() if after.size else np.iinfo(np.int64).max
    return np.asarray((values > lo) & (values < hi))


def _sorted_by(t_ns: NDArray[np.int64], rows: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """``t_ns`` and ``rows`` in the (stable) order of ``t_ns``: the arrays themselves when already in it (a bag's
    log times are), so no copy is made."""
    if t_ns.size < 2 or bool(np.all(t_ns[1:] >= t_ns[:-1])):
        return t_ns, rows
    order = np.argsort(t_ns, kind="stable")
    return t_ns[order], rows[order]


def _windowed(series: FloatArraySeries, keep: NDArray[np.bool_]) -> FloatArraySeries:
    return dataclasses.replace(series, t_recv_ns=series.t_recv_ns[keep], data=series.data[keep])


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
    fewer than two samples, no reference at all), and :class:`MixedBagError` for a bag that holds more than one
    experiment: the topics of several benches (``namespace`` chooses one: ``/a`` reads ``/a/joint_states`` ...),
    or, within one bench, previews of several experiment origins, or records of several controllers answering the
    same samples (``law`` takes the records of the controller running that law). Of experiments recorded one after
    another on the same topics, ``origin`` (ns, as the previews carry it) takes one: the samples its previews cover,
    the commands, records and diagnostics received meanwhile.
    """
    path = Path(path)
    present = list_topics(path)
    ns = _bench_namespace(path, present, namespace)
    js_t, state_t, cmd_t, diag_t, ref_t = (tp.in_namespace(t, ns) for t in (
        tp.JOINT_STATES, tp.CONTROLLER_STATE, tp.CONTROLLER_COMMANDS, tp.PLANT_DIAGNOSTICS, tp.REFERENCE))
    if js_t not in present:
        have = ", ".join(sorted(present)) or "none"
        raise BagError(f"bag {path}: no {js_t} (the plant's samples); topics present: {have}")
    wanted = [t for t, root in ((js_t, tp.JOINT_STATES), (state_t, tp.CONTROLLER_STATE),
                                (cmd_t, tp.CONTROLLER_COMMANDS), (diag_t, tp.PLANT_DIAGNOSTICS))
              if t in present and present[t].msgtype == tp.TOPIC_TYPES[root]]
    # of the controller's records, the fields read here (a record has a dozen more: gains, estimates)
    fields = STATE_FIELDS if law is not None else STATE_FIELDS - {"law_index"}
    # the plant's samples by its joint names (the run's record names the plant): another publisher's are left out
    plant = read_experiment(path, ns).get("plant")
    joints = {js_t: PLANT_JOINTS[plant]} if isinstance(plant, str) and plant in PLANT_JOINTS else None
    series = read_topics(path, wanted, fields={state_t: fields}, joints=joints)
    js = series[js_t]
    if not isinstance(js, JointStateSeries) or len(js) < 2:
        raise BagError(f"bag {path}: {js_t} holds {len(js)} message(s); at least two are needed")
    notes: list[str] = []
    if js.foreign:
        notes.append(f"{js.foreign} {js_t} messages of another publisher (joints {list(js.foreign_names[0])}) "
                     "left out")

    # one experiment: the origin's previews, and with several origins the samples and messages of the chosen one
    has_preview = ref_t in present and present[ref_t].msgtype == tp.TOPIC_TYPES[tp.REFERENCE]
    previews, span = _choose_origin(path, ref_t, _read_previews(path, ref_t) if has_preview else [], origin)
    in_span = np.ones(len(js), bool)
    end_ns: int | None = None
    if span is not None:
        in_span = (js.t_stamp_ns >= span[0]) & (js.t_stamp_ns < span[1])
        if np.count_nonzero(in_span) < 2:
            raise BagError(f"bag {path}: {int(np.count_nonzero(in_span))} {js_t} sample(s) of origin {origin} ns")
        for topic in (state_t, cmd_t, diag_t):
            sub = series.get(topic)
            if isinstance(sub, FloatArraySeries):
                series[topic] = _windowed(sub, _between(js.t_recv_ns, in_span, sub.t_recv_ns))
        ends = js.t_recv_ns[~in_span & (js.t_recv_ns > js.t_recv_ns[in_span].max())]
        end_ns = int(ends.min()) if ends.size else None
        notes.append(f"experiment of origin {origin} ns: {int(np.count_nonzero(~in_span))} samples of the bag's "
                     "other experiments left out")

    # samples: sorted by stamp, each stamp once
    order = np.argsort(js.t_stamp_ns, kind="stable")
    order = order[in_span[order]]
    keep = np.concatenate([[True], np.diff(js.t_stamp_ns[order]) > 0])
    if not keep.all():
        notes.append(f"{int(np.count_nonzero(~keep))} repeated {js_t} stamps dropped")
    sel = order[keep]
    all_stamps, all_recv = js.t_stamp_ns[sel], js.t_recv_ns[sel]

    # scenario: the parameters in force when the first sample was received, then a scenario file, then the fallback
    first_recv = int(all_recv.min())
    nodes, later = read_parameters(path, until_ns=first_recv, end_ns=end_ns)
    experiment = read_experiment(path, ns, until_ns=first_recv)
    if isinstance(experiment.get("parameters"), Mapping):
        nodes = {**{str(k): dict(v) for k, v in experiment["parameters"].items()}, **nodes}
    scenario = _from_experiment(experiment)
    for key, value in scenario_from_parameters(nodes).items():
        scenario.setdefault(key, value)
    if not scenario.get("trajectory"):
        for key, value in scenario_from_parameters(_from_params_file(path)).items():
            scenario.setdefault(key, value)
    for key, value in _from_file(path).items():
        scenario.setdefault(key, value)
    if later:
        notes.append(f"{len(later)} parameter change(s) during the run, first: {later[0]}")
    if trajectory and scenario.get("trajectory") and trajectory != scenario["trajectory"]:
        raise ScenarioMismatchError(f"--trajectory {trajectory}: bag {path} records trajectory "
                                    f"{scenario['trajectory']!r}")
    if trajectory and not scenario.get("trajectory"):
        scenario["trajectory"] = trajectory
        scenario["trajectory_params"] = dict(trajectory_params or {})
    scenario["parameters"] = nodes

    rec_series = series.get(state_t)
    if isinstance(rec_series, FloatArraySeries) and law is not None:
        rec_series = _records_of_law(rec_series, law)
    recs = _Records(rec_series if isinstance(rec_series, FloatArraySeries) else None, all_stamps, notes)
    if recs.series is not None and law is None:
        per_sample = np.bincount(recs.index[recs.index >= 0], minlength=1)
        doubled = int(np.count_nonzero(per_sample > 1))
        if doubled > max(10, 0.05 * np.count_nonzero(per_sample)):
            raise MixedBagError(f"bag {path}: {doubled} samples were answered by {int(per_sample.max())} controllers "
                                f"({state_t}): two controllers drove one plant; choose one with --law")
    rec_pos = recs.raw("position_rad") if recs.has("position_rad") else None
    cols = _controlled_columns(js, rec_pos, recs.index, scenario)
    n_j = len(cols)

    origin_ns = previews[-1].origin_ns if previews else None
    all_t, origin_known = _experiment_time(all_stamps, recs.per_sample("t_s", 1)[:, 0], origin_ns, notes)

    # the experiment window: t_s >= 0 when the bag says where t_s = 0 is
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
    t, stamps, recv = all_t[window], all_stamps[window], all_recv[window]
    position, velocity = js.position[sel][window][:, cols], js.velocity[sel][window][:, cols]
    names = js.names
    del js, series[js_t], order, keep, sel, all_recv   # what the samples gave is in the arrays above
    release(path, js_t)  # and not kept by a held-open bag either
    n = stamps.size

    # reference: records, then the preview, then interpolation
    reference = recs.per_sample("reference_rad", n_j)[window]
    missing = ~np.isfinite(reference).all(axis=1)
    if missing.any() and previews:
        full = _with_values(path, ref_t, previews, _previews_used(previews, t[missing]))
        reference[missing] = preview_reference(full, t[missing], n_j)
        del full
    if not np.isfinite(reference).any():
        raise BagError(f"bag {path}: no reference recorded ({state_t} records or {ref_t} previews)")
    if not np.isfinite(reference).all():
        notes.append(f"{int(np.count_nonzero(~np.isfinite(reference).all(axis=1)))} samples: reference interpolated")
        reference = _fill_gaps(t, reference)
    ref_ok = recs.per_sample("reference_ok", 1)[window, 0]
    if np.any(ref_ok == 0.0):
        notes.append(f"{int(np.count_nonzero(ref_ok == 0.0))} samples stepped on a held (stale) reference")

    # commands, as the plant held them
    cmd = series.get(cmd_t)
    labels: tuple[str, ...] = ()
    if isinstance(cmd, FloatArraySeries) and len(cmd):
        cmd_recv, cmd_vals = _sorted_by(cmd.t_recv_ns, cmd.data)
        n_in, labels = cmd_vals.shape[1], cmd.labels
    else:
        cmd_recv, cmd_vals = np.zeros(0, np.int64), np.zeros((0, 0))
        n_in = recs.width("command") if recs.has("command") else 1
        notes.append(f"no {cmd_t} recorded: command taken as the safe input 0")
    command = _applied_commands(recv, cmd_recv, cmd_vals, n_in)
    if not cmd_recv.size or cmd_recv[0] > recv[0]:
        notes.append("samples before the first command: the plant's safe input (0) is taken as applied")

    # which sample each command answers: through its controller record
    answered: NDArray[np.int64] | None = None
    if recs.series is not None and cmd_recv.size and recs.has("command"):
        r_order = np.argsort(recs.series.t_recv_ns, kind="stable")
        r_recv, r_command = _sorted_by(recs.series.t_recv_ns, recs.raw("command"))
        pairs = pair_commands(cmd_recv, cmd_vals, r_recv, r_command)
        del r_recv, r_command
        answered = np.full(cmd_recv.size, -1, np.int64)
        ok = pairs >= 0
        sample = recs.index[r_order[pairs[ok]]]
        answered[ok] = np.where(sample >= 0, all_stamps[np.maximum(sample, 0)], -1)
        if np.any(~ok):
            notes.append(f"{int(np.count_nonzero(~ok))} commands without a controller record")
        del r_order, pairs, ok, sample
    # the records have given what they give: free them before the timing's own arrays
    sliding = recs.per_sample("sliding", n_j)[window]
    plant_share = _plant_stale_share(series.get(diag_t))
    del recs, rec_series, rec_pos, cmd, cmd_vals, all_stamps
    series.clear()

    timing = loop_timing(stamps, recv, cmd_recv if cmd_recv.size else None, answered_stamp_ns=answered,
                         messages={k: v.count for k, v in present.items()})
    timing["stale_source"] = "bag receive times"
    if plant_share is not None:
        timing["stale_command_fraction_bag"] = timing["stale_command_fraction"]
        timing["stale_command_fraction"] = plant_share
        timing["stale_source"] = "plant diagnostics"

    latency_col = np.full(n, np.nan)
    if cmd_recv.size:
        lat, idx = command_latency_ns(stamps, recv, cmd_recv, answered)
        for i in np.nonzero(idx >= 0)[0][::-1]:  # the first answer of a sample
            latency_col[idx[i]] = lat[i] / NS_PER_MS
        fresh = ~stale_steps(recv, cmd_recv, idx if answered is not None else None)
    else:
        fresh = np.zeros(n - 1, bool)
    fresh_col = np.concatenate([fresh.astype(float), [np.nan]])

    segs = list(segments) if segments is not None else _segments(scenario, t, n_j, notes)
    joint_names = tuple(names[c] for c in cols) if names else tuple(f"joint{j}" for j in range(n_j))
    input_names = tuple(f"u{m}" for m in range(n_in)) if n_in > 1 else ("u",)
    result = SimResult(
        t_s=t, reference=reference, position=position, velocity=velocity, command=command,
        sliding=sliding, joint_names=joint_names, input_names=input_names,
        command_unit=_command_unit(labels, scenario), segments=segs,
        wall_s=float(recv[-1] - recv[0]) / NS_PER_S, sim_s=float(t[-1] - t[0]),
    )
    return BagRun(path=path, result=result, stamp_ns=stamps, timing=timing, scenario=scenario,
                  extra={"latency_ms": latency_col, "fresh_command": fresh_col}, notes=notes, namespace=ns,
                  span_ns=span)


def _plant_stale_share(diag: Any) -> float | None:
    """The plant's own count of steps without a fresh command (last finite share), if recorded."""
    if not isinstance(diag, FloatArraySeries) or not len(diag):
        return None
    fields = _fields(diag)
    if "share_without_fresh_command" not in fields:
        return None
    share = diag.data[:, fields["share_without_fresh_command"]][:, 0]
    finite = share[np.isfinite(share)]
    return float(finite[-1]) if finite.size else None
