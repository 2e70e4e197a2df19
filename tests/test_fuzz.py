"""Bad input: property tests of the conversion functions (hypothesis) and a bounded fuzz run against live nodes.

Properties: the parsers of every subscribed message (commands, joint states, reference previews) either return
well-formed values or raise their documented error (a ValueError subclass with a reason), never anything else,
whatever the message holds; what they accept is finite and of the right size. The fuzz run publishes random
and hand-made malformed messages on every topic the plant and the controller subscribe to, and checks that both
stay alive, count the faults by reason on ``~/input_faults``, and log a bounded number of lines.
"""

from __future__ import annotations

import math
import random
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smc_msgs_py.conversions import (
    COMMAND_FAULTS,
    JOINT_STATE_FAULTS,
    CommandError,
    JointStateError,
    clamp_command,
    parse_command,
    parse_joint_state,
)
from smc_msgs_py.faults import InputFaults
from smc_msgs_py.layouts import COMMAND_UNIT_LABELS, PREVIEW_DIM_LABELS, PREVIEW_HEADER_SIZE
from smc_msgs_py.preview import PreviewError, preview_data, read_preview


@dataclass
class Dim:
    label: str
    size: int
    stride: int


@dataclass
class Layout:
    dim: list[Dim]
    data_offset: int = 0


@dataclass
class ArrayMsg:
    layout: Layout
    data: list[float]


@dataclass
class Stamp:
    sec: int
    nanosec: int


@dataclass
class Header:
    stamp: Stamp


@dataclass
class JsMsg:
    header: Header
    name: list[str]
    position: list[float]
    velocity: list[float] = field(default_factory=list)
    effort: list[float] = field(default_factory=list)


floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
labels = st.sampled_from([*COMMAND_UNIT_LABELS.values(), "", "volt", "samples", "joints", "derivatives",
                          "stamp_ns=0000000001000000000", "stamp_ns=12", "stamp_ns=-000000001000000000"]) | st.text(
    max_size=8)
dims = st.builds(Dim, labels, st.integers(0, 6), st.integers(0, 40))


@given(st.lists(dims, max_size=3), st.lists(floats, max_size=6), st.sampled_from(sorted(COMMAND_UNIT_LABELS)),
       st.integers(1, 3))
@settings(max_examples=300, deadline=None)
def test_parse_command_accepts_only_well_formed_finite_commands(dim: list[Dim], data: list[float], mode: str,
                                                                n: int) -> None:
    msg = ArrayMsg(Layout(dim), data)
    try:
        out = parse_command(msg, mode, n)
    except CommandError as err:
        assert err.reason in COMMAND_FAULTS
        return
    assert len(out) == n and all(math.isfinite(v) for v in out)
    # the project's form (with or without the stamp of the sample answered), or a plain array without layout
    # (one value per input in the plant's unit)
    assert not dim or (len(dim) in (1, 2) and dim[0].label == COMMAND_UNIT_LABELS[mode] and dim[0].size == n
                       and dim[0].stride == n)
    assert len(dim) < 2 or (dim[1].label == "stamp_ns=0000000001000000000" and dim[1].size == dim[1].stride == 1)


@given(st.lists(st.floats(allow_nan=False, width=64), min_size=1, max_size=4), st.floats(-100, 0), st.floats(0, 100))
def test_clamp_command_stays_in_the_limits_and_flags_exactly_the_outliers(values: list[float], lo: float,
                                                                          hi: float) -> None:
    out, clamped = clamp_command(values, lo, hi)
    assert all(lo <= v <= hi for v in out)
    assert clamped == any(v < lo or v > hi for v in values)
    assert [v for v, w in zip(values, out, strict=True) if lo <= v <= hi] == [
        w for v, w in zip(values, out, strict=True) if lo <= v <= hi]


names = st.lists(st.sampled_from(["valve", "joint1", "joint2", "", "x"]), max_size=3)


@given(names, st.lists(floats, max_size=3), st.lists(floats, max_size=3), st.lists(floats, max_size=3),
       st.integers(0, 2**31 - 1), st.integers(0, 999_999_999), st.sampled_from([("valve",), ("joint1", "joint2")]))
@settings(max_examples=300, deadline=None)
def test_parse_joint_state_accepts_only_samples_naming_the_joints_once_with_finite_positions(
        name: list[str], pos: list[float], vel: list[float], eff: list[float], sec: int, nsec: int,
        joints: tuple[str, ...]) -> None:
    msg = JsMsg(Header(Stamp(sec, nsec)), name, pos, vel, eff)
    try:
        t_ns, position = parse_joint_state(msg, joints)
    except JointStateError as err:
        assert err.reason in JOINT_STATE_FAULTS
        return
    assert all(name.count(j) == 1 for j in joints) and len(pos) == len(name) and len(position) == len(joints)
    assert position == tuple(pos[name.index(j)] for j in joints)  # each joint's own, by name
    assert all(math.isfinite(v) for v in position)
    assert t_ns == sec * 1_000_000_000 + nsec


preview_dims = st.lists(st.builds(Dim, st.sampled_from([*PREVIEW_DIM_LABELS, "x"]), st.integers(0, 4),
                                  st.integers(0, 20)), min_size=0, max_size=4)


@given(preview_dims, st.integers(0, 6), st.lists(floats, max_size=40))
@settings(max_examples=400, deadline=None)
def test_read_preview_raises_only_preview_error_and_returns_finite_previews(dim: list[Dim], offset: int,
                                                                           data: list[float]) -> None:
    msg = ArrayMsg(Layout(dim, offset), data)
    try:
        p = read_preview(msg)
    except PreviewError:
        return
    assert p.n_samples >= 1 and p.n_joints >= 1 and p.n_derivatives >= 1
    assert all(math.isfinite(v) for v in p.values) and p.dt_s > 0.0
    ref, _ = p.at(p.t_first_s)
    assert all(math.isfinite(v) for row in ref for v in row)


@given(st.integers(1, 5), st.integers(1, 2), st.integers(1, 4), st.floats(1e-4, 1.0),
       st.floats(-10.0, 10.0), st.integers(0, 2**40))
@settings(max_examples=100, deadline=None)
def test_a_well_formed_preview_round_trips(
        n: int, j: int, d: int, dt: float, t0: float, origin_ns: int) -> None:
    samples = [[[float(i + 10 * jj + 100 * k) for k in range(d)] for jj in range(j)] for i in range(n)]
    layout, data = preview_data(origin_ns, t0, dt, samples)
    msg = ArrayMsg(Layout([Dim(*x) for x in layout], PREVIEW_HEADER_SIZE), data)
    p = read_preview(msg)
    assert (p.origin_ns, p.n_samples, p.n_joints, p.n_derivatives) == (origin_ns, n, j, d)
    assert p.sample(n - 1) == tuple(tuple(r) for r in samples[-1])


def test_input_faults_counts_everything_and_logs_at_a_bounded_rate() -> None:
    now = [0.0]
    lines: list[str] = []
    faults = InputFaults(["a:x", "a:y"], lines.append, lambda: now[0], log_interval_s=5.0)
    for k in range(1000):  # 1000 faults of one kind over 10 s: 2 lines (t = 0 and t = 5), not 1000
        now[0] = k * 0.01
        faults.count("a:x", "bad")
    faults.count("a:y", "other")
    assert faults.counts == {"a:x": 1000, "a:y": 1} and faults.total == 1001
    assert len(lines) == 3
    assert "1 since" in lines[0] and "500 since" in lines[1]  # each line says how many it stands for
    rec = faults.record()
    assert rec[1:] == [1001.0, 1000.0, 1.0]
    with pytest.raises(KeyError):
        faults.count("a:z", "unknown key")


# -- live fuzz ------------------------------------------------------------------------------------------


def _random_array(rng: random.Random) -> Any:
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    msg = Float64MultiArray()
    n_dims = rng.randint(0, 3)
    msg.layout.dim = [MultiArrayDimension(label=rng.choice(["volts", "newton_metres", "samples", "joints",
                                                            "derivatives", "?"]),
                                          size=rng.randint(0, 5), stride=rng.randint(0, 30)) for _ in range(n_dims)]
    msg.layout.data_offset = rng.choice([0, PREVIEW_HEADER_SIZE, rng.randint(0, 10)])
    pool = [0.0, 1.0, -1.0, 1e300, -1e300, math.nan, math.inf, -math.inf, 5e9, 0.5]
    msg.data = [rng.choice(pool) if rng.random() < 0.5 else rng.uniform(-1e3, 1e3) for _ in range(rng.randint(0, 30))]
    return msg


def _random_js(rng: random.Random, now_ns: int) -> Any:
    from sensor_msgs.msg import JointState

    msg = JointState()
    msg.name = rng.choice([["valve"], [], ["valve", "valve"], ["joint1"], ["VALVE"]])
    n = rng.choice([0, 1, 1, 2])
    pool = [0.1, math.nan, math.inf, -math.inf, 1e308]
    msg.position = [rng.choice(pool) for _ in range(n)]
    msg.velocity = [0.0] * rng.choice([0, n, 3])
    offset = rng.choice([-3600e9, -5e9, 0.0, 5e9, 3600e9, -1e6])
    t = max(0, int(now_ns + offset))
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, 1_000_000_000)
    return msg


def _future_js(now_ns: int) -> Any:
    """A well-formed sample of the valve stamped 5 s ahead: past the name and size checks, refused by the stamp
    check. Random samples rarely get that far (most fail on their names first): this one is sent every round."""
    from sensor_msgs.msg import JointState

    msg = JointState(name=["valve"], position=[0.1], velocity=[0.0], effort=[0.0])
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now_ns + 5_000_000_000, 1_000_000_000)
    return msg


def _bad_commands() -> list[tuple[str, Any]]:
    from smc_msgs_py.conversions import make_command_msg, set_float_data

    out = []
    torque = make_command_msg("torque", 1)
    set_float_data(torque, [0.1])
    out.append(("commands:wrong_unit", torque))
    two = make_command_msg("voltage", 2)
    out.append(("commands:wrong_length", two))
    for v in (math.nan, math.inf):
        m = make_command_msg("voltage", 1)
        set_float_data(m, [v])
        out.append(("commands:non_finite", m))
    big = make_command_msg("voltage", 1)
    set_float_data(big, [1.0e6])
    out.append(("commands:beyond_limit", big))
    return out


def test_fuzzing_the_running_nodes_never_crashes_them_and_faults_are_counted(
        tmp_path: Path, fresh_domain_id: int) -> None:
    """Plant and controller (with a reference, no recorder) take 3 s of random and malformed messages."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from smc_control.runtime.experiment import Experiment
    from smc_control.runtime.spec import ExperimentSpec
    from smc_msgs_py import qos, topics
    from smc_msgs_py.conversions import read_record
    from smc_msgs_py.faults import INPUT_FAULT_TOPICS

    spec = ExperimentSpec(bag=tmp_path / "bag", run_dir=tmp_path / "run", domain_id=fresh_domain_id,
                          start_delay_s=0.3, record=False)
    faults: dict[str, dict[str, float]] = {}
    rng = random.Random(6)
    with Experiment(spec) as exp:
        exp.wait_for_origin()
        mon = exp.monitor
        assert mon is not None
        node = mon.node
        for who, topic in INPUT_FAULT_TOPICS.items():
            def keep(msg: Any, who: str = who) -> None:
                faults[who] = {k: float(v[0]) for k, v in read_record(msg).items()}
            node.create_subscription(Float64MultiArray, topic, keep, qos.RECORD)
        cmd_pub = node.create_publisher(Float64MultiArray, topics.CONTROLLER_COMMANDS, qos.PUBLISH)
        ref_pub = node.create_publisher(Float64MultiArray, topics.REFERENCE, qos.PUBLISH)
        js_pub = node.create_publisher(JointState, topics.JOINT_STATES, qos.PUBLISH)
        mon.spin(1.0)  # let the readers match (best effort on their side)
        bad = _bad_commands()
        t_end = time.monotonic() + 3.0
        sent = 0
        while time.monotonic() < t_end:
            for _, m in bad:
                cmd_pub.publish(m)
            cmd_pub.publish(_random_array(rng))
            ref_pub.publish(_random_array(rng))
            js_pub.publish(_random_js(rng, mon.now_ns()))
            js_pub.publish(_future_js(mon.now_ns()))
            sent += 1
            mon.spin(0.005)
            exp.check_alive()
        mon.spin(1.5)  # the last fault records
        exp.check_alive()
        logs = {name: p.log_path for name, p in exp.procs.items()}
    plant, ctrl = faults.get("plant", {}), faults.get("controller", {})
    print(f"fuzz: {sent} rounds; plant faults {plant}; controller faults {ctrl}")
    # the plant reads commands newest-first (depth 1), so not every message is taken, but each kind must be seen
    for key, _ in bad:
        assert plant.get(key, 0.0) >= 1.0, (key, plant)
    for key in ("joint_states:wrong_names", "joint_states:stamp_future", "reference:malformed"):
        assert ctrl.get(key, 0.0) >= 1.0, (key, ctrl)
    # bounded logging: at most one line per reason per 5 s, whatever the flood
    for name in ("plant", "controller"):
        text = logs[name].read_text(errors="replace")
        n_lines = text.count("input fault ")
        assert 1 <= n_lines <= 3 * 16, (name, n_lines)
