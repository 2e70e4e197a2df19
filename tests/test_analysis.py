"""smc analyze: bags built here with rosbags from a SimResult read back to the same metrics; timing on known
stamps; CSV columns; clear errors for bags that lack what the analysis needs."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from smc_control.analysis.align import load_run
from smc_control.analysis.recorded_scenario import read_parameters, scenario_from_parameters
from smc_control.analysis.time_alignment import match_stamps, pair_commands
from smc_control.analysis.timing import TimingError, command_latency_ns, loop_timing, period_stats, stale_steps
from smc_control.bags import BagError, jazzy_typestore
from smc_control.commands import analyze as analyze_cmd
from smc_control.metrics import compute_metrics
from smc_control.simulator import Scenario, SimResult, run
from smc_msgs_py import topics
from smc_msgs_py.conversions import pack_record
from smc_msgs_py.layouts import COMMAND_UNIT_LABELS, PREVIEW_HEADER_SIZE, controller_state_layout
from smc_msgs_py.preview import preview_data
from smc_plant_sim.trajectory_base import Segment

TS = jazzy_typestore()
ORIGIN_NS = 1_765_432_100_123_456_789
MS = 1_000_000


# -- building bags -------------------------------------------------------------------------------------------


def synthetic_result(duration_s: float = 3.0, dt_s: float = 1e-3) -> SimResult:
    """A one-joint run with two steps and a hold: first-order response plus a small 50 Hz ripple."""
    n = round(duration_s / dt_s) + 1
    t = np.arange(n) * dt_s
    ref = np.where(t < 1.0, 0.5, 0.2)
    ref = np.where(t >= 2.0, 0.2, ref)
    pos = np.zeros(n)
    for k in range(1, n):
        pos[k] = pos[k - 1] + dt_s / 0.05 * (ref[k - 1] - pos[k - 1])
    pos += 1e-3 * np.sin(2 * np.pi * 50 * t)
    vel = np.gradient(pos, t)
    cmd = 2.0 * (ref - pos) + 0.1 * np.sign(np.sin(2 * np.pi * 30 * t))
    segs = [Segment(0.0, 1.0, "step", 0.5, 0.5), Segment(1.0, 2.0, "step", -0.3, 0.2),
            Segment(2.0, duration_s, "hold", 0.0, 0.2)]
    return SimResult(t_s=t, reference=ref[:, None], position=pos[:, None], velocity=vel[:, None],
                     command=cmd[:, None], sliding=100.0 * (pos - ref)[:, None], joint_names=("valve",),
                     input_names=("u",), command_unit="voltage", segments=segs, wall_s=0.0,
                     sim_s=float(t[-1] - t[0]))


def _time(t_ns: int) -> Any:
    return TS.types["builtin_interfaces/msg/Time"](sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


def _joint_state(t_ns: int, names: Sequence[str], pos: Sequence[float], vel: Sequence[float]) -> bytes:
    ty = TS.types
    msg = ty["sensor_msgs/msg/JointState"](
        header=ty["std_msgs/msg/Header"](stamp=_time(t_ns), frame_id=""), name=list(names),
        position=np.asarray(pos, float), velocity=np.asarray(vel, float), effort=np.zeros(0))
    return bytes(TS.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


def _float_array(dims: Sequence[tuple[str, int, int]], data: Sequence[float], offset: int = 0) -> bytes:
    ty = TS.types
    msg = ty["std_msgs/msg/Float64MultiArray"](
        layout=ty["std_msgs/msg/MultiArrayLayout"](
            dim=[ty["std_msgs/msg/MultiArrayDimension"](label=a, size=b, stride=c) for a, b, c in dims],
            data_offset=offset),
        data=np.asarray(data, float))
    return bytes(TS.serialize_cdr(msg, "std_msgs/msg/Float64MultiArray"))


def _param_value(value: Any) -> Any:
    fields: dict[str, Any] = {"type": 0, "bool_value": False, "integer_value": 0, "double_value": 0.0,
                              "string_value": "", "byte_array_value": np.zeros(0, np.uint8),
                              "bool_array_value": np.zeros(0, bool), "integer_array_value": np.zeros(0, np.int64),
                              "double_array_value": np.zeros(0), "string_array_value": []}
    if isinstance(value, str):
        fields.update(type=4, string_value=value)
    elif isinstance(value, bool):
        fields.update(type=1, bool_value=value)
    else:
        fields.update(type=3, double_value=float(value))
    return TS.types["rcl_interfaces/msg/ParameterValue"](**fields)


def _param_event(node: str, params: dict[str, Any], t_ns: int) -> bytes:
    ty = TS.types
    items = [ty["rcl_interfaces/msg/Parameter"](name=name, value=_param_value(v)) for name, v in params.items()]
    msg = ty["rcl_interfaces/msg/ParameterEvent"](stamp=_time(t_ns), node=node, new_parameters=items,
                                                  changed_parameters=[], deleted_parameters=[])
    return bytes(TS.serialize_cdr(msg, "rcl_interfaces/msg/ParameterEvent"))


def test_a_declaration_after_the_first_sample_is_a_start_up_value_not_a_change(tmp_path: Path) -> None:
    """Under ``ros2 launch`` the controller may come up after the plant's first sample: its declarations
    (``new_parameters``) state the run's values; only ``changed_parameters`` after the first sample are changes."""
    def event(node: str, t_ns: int, new: dict[str, Any], changed: dict[str, Any]) -> bytes:
        ty = TS.types
        items = [[ty["rcl_interfaces/msg/Parameter"](name=k, value=_param_value(v)) for k, v in d.items()]
                 for d in (new, changed)]
        msg = ty["rcl_interfaces/msg/ParameterEvent"](stamp=_time(t_ns), node=node, new_parameters=items[0],
                                                      changed_parameters=items[1], deleted_parameters=[])
        return bytes(TS.serialize_cdr(msg, "rcl_interfaces/msg/ParameterEvent"))

    t0 = ORIGIN_NS
    with Writer(tmp_path / "bag", version=9) as w:
        c = w.add_connection("/parameter_events", "rcl_interfaces/msg/ParameterEvent", typestore=TS)
        w.write(c, t0 - MS, event("/b/plant", t0 - MS, {"plant": "egr"}, {}))
        w.write(c, t0 + 5 * MS, event("/b/controller", t0 + 5 * MS, {"law": "twisting", "surface": "s2"}, {}))
        w.write(c, t0 + 9 * MS, event("/b/controller", t0 + 9 * MS, {}, {"twisting.r1": 1.0}))
        w.write(c, t0 + 12 * MS, event("/b/controller", t0 + 12 * MS, {"law": "smc"}, {}))  # a restart: not a change
    nodes, later = read_parameters(tmp_path / "bag", until_ns=t0)
    assert nodes == {"b/plant": {"plant": "egr"}, "b/controller": {"law": "twisting", "surface": "s2"}}
    assert later == [f"b/controller.twisting.r1 = 1.0 at log time {t0 + 9 * MS} ns"]
    assert scenario_from_parameters(nodes)["law"] == "twisting"


def write_run_bag(path: Path, result: SimResult, *, stamps_ns: np.ndarray | None = None,
                  js_delay_ns: int = 100_000, cmd_latency_ns: np.ndarray | None = None,
                  records: np.ndarray | None = None, preview: bool = True, commands: bool = True,
                  joint_states: bool = True, params: dict[str, dict[str, Any]] | None = None,
                  preroll: int = 0, storage: str = "mcap", extra_joint: bool = False) -> dict[str, np.ndarray]:
    """A bag of one run, as the nodes would record it (layouts of smc_msgs_py): sample k stamped
    ``stamps_ns[k]`` (default origin + t_k), received ``js_delay_ns`` later; its command received
    ``cmd_latency_ns[k]`` after the stamp (negative: never sent); ``records`` masks which samples
    get a /controller/state record. ``preroll`` samples at t < 0 come first (reference held).
    ``extra_joint`` adds an uncontrolled joint to /joint_states, ahead of the controlled ones."""
    n = result.t_s.size
    stamps = ORIGIN_NS + np.rint(result.t_s * 1e9).astype(np.int64) if stamps_ns is None else stamps_ns
    lat = np.full(n, 400_000, np.int64) if cmd_latency_ns is None else cmd_latency_ns
    rec_mask = np.ones(n, bool) if records is None else records
    t_s = result.t_s
    if preroll:
        pre_t = -np.arange(preroll, 0, -1) * 1e-3
        stamps = np.concatenate([ORIGIN_NS + np.rint(pre_t * 1e9).astype(np.int64), stamps])
        t_s = np.concatenate([pre_t, t_s])
        lat = np.concatenate([np.full(preroll, 400_000, np.int64), lat])
        rec_mask = np.concatenate([np.ones(preroll, bool), rec_mask])
    rows = np.arange(t_s.size) - preroll
    n_j, n_in = result.reference.shape[1], result.command.shape[1]
    layout = controller_state_layout(n_j, n_in)
    names = (["motor"] if extra_joint else []) + list(result.joint_names)
    unit = COMMAND_UNIT_LABELS[result.command_unit]
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    cmd_recv = []
    with Writer(path, version=9, storage_plugin=plugin) as w:
        c_js = (w.add_connection(topics.JOINT_STATES, "sensor_msgs/msg/JointState", typestore=TS)
                if joint_states else None)
        c_rec = w.add_connection(topics.CONTROLLER_STATE, "std_msgs/msg/Float64MultiArray", typestore=TS)
        c_cmd = w.add_connection(topics.CONTROLLER_COMMANDS, "std_msgs/msg/Float64MultiArray", typestore=TS)
        c_ref = w.add_connection(topics.REFERENCE, "std_msgs/msg/Float64MultiArray", typestore=TS)
        c_par = w.add_connection("/parameter_events", "rcl_interfaces/msg/ParameterEvent", typestore=TS)
        for node, values in (params or {}).items():
            w.write(c_par, int(stamps[0]) - 5 * MS, _param_event(node, values, int(stamps[0]) - 5 * MS))
        if preview:
            samples = [[[float(r), 0.0, 0.0, 0.0] for r in row] for row in result.reference]
            dims, data = preview_data(ORIGIN_NS, 0.0, 1e-3, samples)
            w.write(c_ref, int(stamps[0]) - MS, _float_array(dims, data, PREVIEW_HEADER_SIZE))
        for i, k in enumerate(rows):
            kk = max(k, 0)
            pos, vel = list(result.position[kk]), list(result.velocity[kk])
            if c_js is not None:
                extra = [2.0 * pos[0] + 1.0] if extra_joint else []
                w.write(c_js, int(stamps[i]) + js_delay_ns,
                        _joint_state(int(stamps[i]), names, extra + pos, extra + vel))
            u = [float(x) for x in result.command[kk]]
            if lat[i] >= 0 and rec_mask[i]:
                rec = pack_record(layout, {"stamp_s": stamps[i] / 1e9, "t_s": t_s[i], "position_rad": pos,
                                           "reference_rad": list(result.reference[kk]),
                                           "sliding": list(result.sliding[kk]), "command": u})
                w.write(c_rec, int(stamps[i] + lat[i]) - 1000, _float_array(layout.dims(), rec))
            if lat[i] >= 0 and commands:
                w.write(c_cmd, int(stamps[i] + lat[i]), _float_array([(unit, n_in, n_in)], u))
                cmd_recv.append(int(stamps[i] + lat[i]))
    return {"stamps_ns": stamps, "cmd_recv_ns": np.asarray(cmd_recv, np.int64)}


def _comparable(m: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in m.items() if k not in ("wall_s",)}


# -- the same metrics as offline ---------------------------------------------------------------------------------


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bag_metrics_equal_offline_metrics(tmp_path: Path, storage: str) -> None:
    result = synthetic_result()
    write_run_bag(tmp_path / "bag", result, storage=storage)
    run = load_run(tmp_path / "bag", segments=result.segments)
    assert np.array_equal(run.result.t_s, result.t_s)
    np.testing.assert_array_equal(run.result.reference, result.reference)
    np.testing.assert_array_equal(run.result.position, result.position)
    np.testing.assert_array_equal(run.result.command, result.command)
    offline = _comparable(result.metrics())
    recorded = _comparable(run.result.metrics())
    assert recorded == offline
    # the segments really are scored: two large steps and a hold
    assert offline["time_response_s"] is not None and offline["chattering_rad"] is not None


@pytest.mark.parametrize(("plant", "law", "trajectory", "surface"),
                         [("egr", "super_twisting", "egr_benchmark", "s2"), ("spherical", "smc", "step", "s2")])
def test_simulated_run_through_a_bag_gives_the_simulators_metrics(tmp_path: Path, plant: str, law: str,
                                                                  trajectory: str, surface: str) -> None:
    """A SimResult of the offline simulator, written as the nodes would record it; the trajectory (hence
    the segments) is found from the bag's /parameter_events, as for a real recording."""
    result = run(Scenario(plant=plant, law=law, trajectory=trajectory, duration_s=1.2, config={"surface": surface}))
    params = {"/plant": {"plant": plant}, "/controller": {"law": law, "surface": surface},
              "/reference": {"trajectory": trajectory}}
    write_run_bag(tmp_path / "bag", result, params=params, extra_joint=plant == "egr")
    bag_run = load_run(tmp_path / "bag")
    assert bag_run.result.segments == result.segments
    assert bag_run.result.joint_names == result.joint_names
    assert bag_run.result.command_unit == result.command_unit
    offline = _comparable(result.metrics())
    assert _comparable(bag_run.result.metrics()) == offline
    assert offline["time_response_s"] is not None or offline["rise_time_s"] is not None
    summary = analyze_cmd.run_summary(bag_run)
    assert (summary["plant"], summary["law"], summary["trajectory"]) == (plant, law, trajectory)
    if len(result.joint_names) > 1:
        assert set(summary["joints"]) == set(result.joint_names)


def test_metrics_are_compute_metrics_of_the_aligned_data(tmp_path: Path) -> None:
    result = synthetic_result(1.5)
    write_run_bag(tmp_path / "bag", result)
    run = load_run(tmp_path / "bag", segments=result.segments)
    r = run.result
    direct = compute_metrics(r.t_s, r.reference, r.position, r.command, result.segments, r.joint_names)
    m = run.metrics()
    for key, value in direct.items():
        assert m[key] == value, key
    assert m["plant_rate_hz"] == pytest.approx(1000.0)


def test_late_commands_are_held_as_the_plant_held_them(tmp_path: Path) -> None:
    """A command arriving after the next sample shows as the previous command held over that step;
    one overtaken by the next command is applied last, as the plant (commands act on arrival) applies it."""
    result = synthetic_result(0.5)
    n = result.t_s.size
    lat = np.full(n, 400_000, np.int64)
    lat[100] = 1_200_000  # after sample 101 arrived, before the command of sample 101
    lat[200] = 1_600_000  # after the command of sample 201 too
    write_run_bag(tmp_path / "bag", result, cmd_latency_ns=lat)
    run = load_run(tmp_path / "bag", segments=result.segments)
    u = result.command[:, 0]
    got = run.result.command[:, 0]
    assert (got[100], got[101]) == (u[99], u[101])
    assert (got[200], got[201]) == (u[199], u[200])
    np.testing.assert_array_equal(np.delete(got, [100, 200, 201]), np.delete(u, [100, 200, 201]))


def test_preview_fills_samples_without_controller_records(tmp_path: Path) -> None:
    result = synthetic_result(2.0)
    rec = np.ones(result.t_s.size, bool)
    rec[500:1500] = False  # the controller recorded nothing for a second
    write_run_bag(tmp_path / "bag", result, records=rec)
    run = load_run(tmp_path / "bag", segments=result.segments)
    np.testing.assert_allclose(run.result.reference, result.reference, atol=0.0, rtol=0.0)
    assert np.allclose(run.result.t_s, result.t_s, rtol=0.0, atol=1e-12)
    assert np.isnan(run.result.sliding[500:1500]).all()
    assert not np.isnan(run.result.sliding[:500]).any()


def test_preroll_samples_are_left_out(tmp_path: Path) -> None:
    result = synthetic_result(1.0)
    write_run_bag(tmp_path / "bag", result, preroll=300)
    run = load_run(tmp_path / "bag", segments=result.segments)
    assert run.result.t_s.size == result.t_s.size
    assert run.result.t_s[0] == 0.0
    assert any("pre-roll" in note for note in run.notes)
    cut = load_run(tmp_path / "bag", segments=result.segments, t_max_s=0.5)
    assert cut.result.t_s[-1] == 0.5 and cut.result.t_s.size == 501
    kept = load_run(tmp_path / "bag", segments=result.segments, keep_preroll=True)
    assert kept.result.t_s.size == result.t_s.size + 300
    assert kept.result.t_s[0] == pytest.approx(-0.3)


def test_scenario_is_read_from_parameter_events(tmp_path: Path) -> None:
    result = synthetic_result(0.3)
    params = {"/plant": {"plant": "egr", "temperature_c": 100.0}, "/reference": {"trajectory": "staircase"},
              "/controller": {"plant": "egr", "law": "twisting", "surface": "s1", "twisting.r1": 5.0,
                              "super_twisting.k1": 3.0}}
    write_run_bag(tmp_path / "bag", result, params=params)
    run = load_run(tmp_path / "bag", segments=result.segments)
    sc = run.scenario
    assert (sc["plant"], sc["law"], sc["surface"], sc["trajectory"]) == ("egr", "twisting", "s1", "staircase")
    assert sc["plant_params"]["temperature_c"] == 100.0
    assert sc["law_params"] == {"r1": 5.0}
    assert run.label.startswith("twisting/s1")


def test_scenario_from_the_params_file_of_smc_run(tmp_path: Path) -> None:
    result = synthetic_result(0.3)
    write_run_bag(tmp_path / "bag", result)
    (tmp_path / "bag_run").mkdir()
    (tmp_path / "bag_run" / "params.yaml").write_text(
        "/plant:\n  ros__parameters:\n    plant: 'sea'\n/controller:\n  ros__parameters:\n    law: 'pid'\n"
        "/reference:\n  ros__parameters:\n    trajectory: 'sea_case2'\n")
    sc = load_run(tmp_path / "bag", segments=result.segments).scenario
    assert (sc["plant"], sc["law"], sc["trajectory"]) == ("sea", "pid", "sea_case2")


def test_scenario_prefers_the_owning_node() -> None:
    nodes = {"controller": {"plant": "sea", "law": "pbsmc"}, "plant": {"plant": "egr"}}
    assert scenario_from_parameters(nodes)["plant"] == "egr"
    assert scenario_from_parameters({}) == {}


# -- timing ---------------------------------------------------------------------------------------------------


def _timed_stamps(n_periods: int = 1000, gaps: Sequence[int] = ()) -> np.ndarray:
    periods = np.full(n_periods, MS, np.int64)
    periods[list(gaps)] = 3 * MS
    return ORIGIN_NS + np.concatenate([[0], np.cumsum(periods)])


def test_period_statistics_on_known_stamps() -> None:
    gaps = list(range(37, 1000, 50))  # 20 periods of 3 ms among 1000
    stamps = _timed_stamps(1000, gaps)
    st = period_stats(stamps)
    assert st["plant_rate_hz"] == pytest.approx(1000 / (0.001 * 980 + 0.003 * 20))
    assert st["period_p50_ms"] == pytest.approx(1.0)
    assert st["period_p99_ms"] == pytest.approx(3.0)  # the top 2 % are the gaps
    assert st["period_max_ms"] == pytest.approx(3.0)


def test_period_statistics_refuse_unordered_or_short_input() -> None:
    with pytest.raises(TimingError, match="strictly increasing"):
        period_stats(np.array([0, MS, MS, 3 * MS]))
    with pytest.raises(TimingError, match="at least two"):
        period_stats(np.array([5]))


def _late_and_missing(n: int) -> tuple[np.ndarray, list[int], list[int]]:
    lat = np.full(n, 400_000, np.int64)
    late = list(range(11, 900, 30))  # 30 late commands: 1.6 ms, after the next sample arrived
    missing = list(range(25, 1000, 100))  # 10 samples never answered
    lat[late] = 1_600_000
    lat[missing] = -1
    return lat, late, missing


def test_latency_and_stale_fraction_on_a_bag_with_known_stamps(tmp_path: Path) -> None:
    result = synthetic_result(1.0)  # 1001 samples
    gaps = list(range(37, 1000, 50))
    stamps = _timed_stamps(1000, gaps)
    lat, late, missing = _late_and_missing(result.t_s.size)
    assert not set(late) & set(gaps) and not set(missing) & set(late)
    write_run_bag(tmp_path / "bag", result, stamps_ns=stamps, cmd_latency_ns=lat)
    run = load_run(tmp_path / "bag", segments=result.segments)
    tm = run.timing
    assert tm["period_p50_ms"] == pytest.approx(1.0)
    assert tm["period_p99_ms"] == pytest.approx(3.0)
    assert tm["latency_p50_ms"] == pytest.approx(0.4)
    assert tm["latency_p99_ms"] == pytest.approx(1.6)  # 30 of 991 answers are late: above the 99th rank
    assert tm["latency_max_ms"] == pytest.approx(1.6)
    assert tm["commands_answered"] == 1001 - 10
    assert tm["stale_command_fraction"] == pytest.approx((30 + 10) / 1000)
    assert tm["messages"][topics.JOINT_STATES] == 1001
    assert tm["messages"][topics.CONTROLLER_COMMANDS] == 991
    # per-sample columns agree with the summary
    assert np.isnan(run.extra["latency_ms"][missing]).all()
    assert run.extra["latency_ms"][late] == pytest.approx(1.6)
    assert np.nansum(run.extra["fresh_command"] == 0.0) == 40


def test_stale_fraction_without_controller_records(tmp_path: Path) -> None:
    """Without records a command answers the latest sample received before it: a late command is
    taken for an early answer of the next sample, but the step it missed is still stale."""
    result = synthetic_result(1.0)
    lat, _, _ = _late_and_missing(result.t_s.size)
    write_run_bag(tmp_path / "bag", result, cmd_latency_ns=lat, records=np.zeros(result.t_s.size, bool))
    run = load_run(tmp_path / "bag", segments=result.segments)
    assert run.timing["stale_command_fraction"] == pytest.approx(40 / 1000)
    assert run.timing["latency_p50_ms"] == pytest.approx(0.4)
    assert run.timing["latency_max_ms"] == pytest.approx(0.6)  # 1.6 ms after sample k = 0.6 ms after k+1


def test_latency_functions_pair_by_stamp() -> None:
    stamps = np.array([0, MS, 2 * MS, 3 * MS]) + ORIGIN_NS
    recv = stamps + 100_000
    cmd = np.array([stamps[0] + 300_000, stamps[2] + 1_500_000])
    lat, idx = command_latency_ns(stamps, recv, cmd, answered_stamp_ns=np.array([stamps[0], stamps[2]]))
    assert idx.tolist() == [0, 2]
    assert lat.tolist() == [300_000, 1_500_000]
    _, idx_unknown = command_latency_ns(stamps, recv, cmd, answered_stamp_ns=np.array([stamps[0] + 7, stamps[2]]))
    assert idx_unknown.tolist() == [-1, 2]
    stale = stale_steps(recv, cmd, idx)
    assert stale.tolist() == [False, True, True]  # step 2->3: its answer arrived after sample 3


def test_no_command_topic_counts_every_step_stale() -> None:
    stamps = _timed_stamps(10)
    tm = loop_timing(stamps, stamps + 10, None)
    assert tm["stale_command_fraction"] == 1.0
    assert tm["latency_p50_ms"] is None


def test_a_lockstep_run_reports_no_latency_between_simulated_stamps_and_wall_log_times() -> None:
    """Lockstep stamps simulated time (from 0) and the bag logs wall time: their difference (about 1.8e12 ms) is no
    latency; the run says so and gives none, while its stale share is still counted."""
    sim = np.arange(1000, dtype=np.int64) * MS
    wall = sim + ORIGIN_NS + 50_000
    tm = loop_timing(sim, wall, wall + 200_000)
    assert tm["latency_p50_ms"] is None and tm["latency_max_ms"] is None
    assert any("different clocks" in n for n in tm["timing_notes"]), tm
    assert tm["stale_command_fraction"] == pytest.approx(0.0)
    same = loop_timing(wall, wall, wall + 200_000)
    assert same["latency_p50_ms"] == pytest.approx(0.2) and "timing_notes" not in same


def test_match_and_pair_helpers() -> None:
    stamps = _timed_stamps(5)
    rec = np.array([stamps[3] / 1e9, stamps[1] / 1e9 + 1.5e-5, float("nan")])
    assert match_stamps(stamps, rec).tolist() == [3, -1, -1]
    rec_recv = np.array([10, 20, 30], np.int64)
    rec_cmd = np.array([[1.0], [2.0], [3.0]])
    pairs = pair_commands(np.array([21, 29], np.int64), np.array([[3.0], [2.0]]), rec_recv, rec_cmd)
    assert pairs.tolist() == [2, 1]
    # a lost record: its command pairs with nothing, the others are not shifted
    cmd_recv = np.array([11, 21, 31, 41], np.int64)
    cmd_vals = np.array([[1.0], [2.0], [3.0], [4.0]])
    lost = pair_commands(cmd_recv, cmd_vals, np.array([10, 30, 40], np.int64), np.array([[1.0], [3.0], [4.0]]))
    assert lost.tolist() == [0, -1, 1, 2]
    # two commands of equal value near one record: it pairs once
    twice = pair_commands(np.array([10, 12], np.int64), np.array([[5.0], [5.0]]), np.array([11], np.int64),
                          np.array([[5.0]]))
    assert sorted(twice.tolist()) == [-1, 0]


# -- the command line -------------------------------------------------------------------------------------------


def test_analyze_writes_plotjuggler_csv_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    result = synthetic_result(1.0)
    write_run_bag(tmp_path / "bag", result, params={"/reference": {"trajectory": "no_such_trajectory"}})
    rc = analyze_cmd.main([str(tmp_path / "bag"), "--json", "--csv", str(tmp_path / "csv")])
    out = capsys.readouterr()
    assert rc == 0, out.err
    data = json.loads(out.out)
    for key in ("rms_error_rad", "control_energy", "plant_rate_hz", "period_p99_ms", "latency_p50_ms",
                "stale_command_fraction", "messages", "segments"):
        assert key in data, key
    assert data["rms_error_rad"] == pytest.approx(math.sqrt(np.mean((result.position - result.reference) ** 2)))
    with (tmp_path / "csv" / "bag.csv").open() as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    assert header[0] == "t_s"
    for col in ("reference_rad", "position_rad", "velocity_rad_s", "sliding_variable", "command", "stamp_s",
                "latency_ms", "fresh_command"):
        assert col in header, col
    t = np.array([float(r[0]) for r in rows[1:]])
    assert t.size == result.t_s.size and np.all(np.diff(t) > 0)
    pos = np.array([float(r[header.index("position_rad")]) for r in rows[1:]])
    np.testing.assert_array_equal(pos, result.position[:, 0])
    stamp = np.array([float(r[header.index("stamp_s")]) for r in rows[1:]])
    assert np.all(np.diff(stamp) > 0)


def test_analyze_compares_several_bags(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a, b = synthetic_result(0.5), synthetic_result(0.5)
    b.position[:] -= 0.05
    write_run_bag(tmp_path / "a", a)
    write_run_bag(tmp_path / "b", b)
    rc = analyze_cmd.main([str(tmp_path / "a"), str(tmp_path / "b"), "--trajectory", "step"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    lines = out.out.splitlines()
    assert lines[0].split() == ["a", "b"]
    rms = next(line for line in lines if line.startswith("rms_error_rad")).split()[1:]
    assert float(rms[1]) > float(rms[0])
    rc = analyze_cmd.main([str(tmp_path / "a"), str(tmp_path / "b"), "--json"])
    assert rc == 0
    assert len(json.loads(capsys.readouterr().out)) == 2


def test_missing_topic_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_run_bag(tmp_path / "bag", synthetic_result(0.2), joint_states=False)
    with pytest.raises(BagError, match="no /joint_states"):
        load_run(tmp_path / "bag")
    assert analyze_cmd.main([str(tmp_path / "bag")]) == 1
    err = capsys.readouterr().err
    assert "no /joint_states" in err and "topics present" in err and "Traceback" not in err
    assert analyze_cmd.main([str(tmp_path / "nothing_here")]) == 1
    assert "does not exist" in capsys.readouterr().err


def test_bag_without_commands_or_reference(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    result = synthetic_result(0.2)
    write_run_bag(tmp_path / "nocmd", result, commands=False)
    run = load_run(tmp_path / "nocmd", segments=result.segments)
    assert run.timing["stale_command_fraction"] == 1.0
    assert np.all(run.result.command == 0.0)
    write_run_bag(tmp_path / "noref", result, records=np.zeros(result.t_s.size, bool), preview=False)
    assert analyze_cmd.main([str(tmp_path / "noref")]) == 1
    assert "no reference recorded" in capsys.readouterr().err


def test_analyze_refuses_bad_command_lines(capsys: pytest.CaptureFixture[str]) -> None:
    assert analyze_cmd.main([]) == 2
    assert analyze_cmd.main(["x", "--plot", "figure.pdf"]) == 2
    assert analyze_cmd.main(["x", "--trajectory-param", "a=1"]) == 2
    assert analyze_cmd.main(["x", "--duration", "-1"]) == 2
    capsys.readouterr()
