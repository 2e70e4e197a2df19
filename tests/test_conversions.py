"""The shared vocabulary: message layouts, conversions, ROS parameter generation, process helpers.

Expectations are independent of the code under test: closed forms (a cubic reference is reproduced exactly
between preview samples), round trips through real message objects, the ROS parameter parser itself reading
back what we write, and file locks held by this process.
"""

from __future__ import annotations

import array
import fcntl
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from smc_control.runtime.processes import clean_dead_dds_segments, write_params_file
from smc_control.runtime.spec import ExperimentSpec, parse_overrides, unavailable_reason, validate_overrides
from smc_msgs_py import topics
from smc_msgs_py.conversions import (
    NS_PER_S,
    CommandError,
    join_ns,
    make_command_msg,
    make_joint_state_msg,
    make_record_msg,
    pack_record,
    parse_command,
    read_joint_state,
    read_record,
    record_layout_of,
    set_float_data,
    set_joint_state,
    split_ns,
)
from smc_msgs_py.layouts import (
    CONTROLLER_STATE_FIELDS,
    GAIN_PREFIX,
    PREVIEW_HEADER_SIZE,
    Field,
    RecordLayout,
    controller_state_layout,
    plant_diagnostics_layout,
)
from smc_msgs_py.param_specs import check_value, format_value, node_spec, parse_text, schema_specs
from smc_msgs_py.preview import PreviewError, make_preview_msg, read_preview
from smc_msgs_py.ros_params import descriptor
from smc_msgs_py.schema import ParameterError, ParamSet, param

finite = st.floats(min_value=-1.0e6, max_value=1.0e6, allow_nan=False, allow_infinity=False)


# -- time ---------------------------------------------------------------------------------------------------------


@given(st.integers(min_value=0, max_value=2**62))
def test_stamp_split_and_join_round_trip(t_ns: int) -> None:
    sec, nanosec = split_ns(t_ns)
    assert 0 <= nanosec < NS_PER_S
    assert join_ns(sec, nanosec) == t_ns
    # a preview header carries both as float64: exact for any realistic stamp
    assert join_ns(float(sec), float(nanosec)) == t_ns


# -- records ------------------------------------------------------------------------------------------------------


@st.composite
def records(draw: st.DrawFn) -> tuple[RecordLayout, dict[str, list[float]]]:
    sizes = draw(st.lists(st.integers(min_value=1, max_value=4), min_size=1, max_size=8))
    fields = [Field(f"f{i}", n) for i, n in enumerate(sizes)]
    values = {f.name: draw(st.lists(finite, min_size=f.size, max_size=f.size)) for f in fields}
    return RecordLayout(fields), values


@given(records())
@settings(max_examples=50, deadline=None)
def test_record_round_trip_through_a_message(case: tuple[RecordLayout, dict[str, list[float]]]) -> None:
    layout, values = case
    msg = make_record_msg(layout)
    set_float_data(msg, pack_record(layout, values))
    out = read_record(msg)
    assert list(out) == list(values)
    for name, vals in values.items():
        np.testing.assert_array_equal(out[name], np.asarray(vals))
    # offsets are the running sum of sizes
    assert [d.stride for d in msg.layout.dim] == list(np.cumsum([0] + [f.size for f in layout.fields])[:-1])


def test_record_missing_fields_are_nan_and_wrong_sizes_refused() -> None:
    layout = RecordLayout([Field("a", 1), Field("b", 2)])
    data = pack_record(layout, {"b": (1.0, 2.0)})
    assert math.isnan(data[0]) and data[1:] == [1.0, 2.0]
    with pytest.raises(ValueError, match="b takes 2"):
        pack_record(layout, {"b": (1.0,)})
    with pytest.raises(KeyError, match="no field 'c'"):
        pack_record(layout, {"c": 1.0})


def test_record_layout_with_inconsistent_strides_is_refused() -> None:
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label="a", size=1, stride=0),
                      MultiArrayDimension(label="b", size=2, stride=5)]
    msg.data = [0.0, 1.0, 2.0]
    with pytest.raises(ValueError, match="stride 5"):
        record_layout_of(msg)


def test_controller_state_layout_fixed_prefix_then_gains() -> None:
    j, m = 3, 2
    plain = controller_state_layout(j, m)
    with_gains = controller_state_layout(j, m, ("k1", "k2"))
    n_fixed = len(CONTROLLER_STATE_FIELDS)
    assert plain.names() == with_gains.names()[:n_fixed]
    assert all(with_gains.offsets[n] == plain.offsets[n] for n in plain.names())
    assert with_gains.names()[n_fixed:] == (GAIN_PREFIX + "k1", GAIN_PREFIX + "k2")
    assert plain.field("position_rad").size == j and plain.field("command").size == m
    assert with_gains.size == plain.size + 2 * j
    assert plant_diagnostics_layout(m).field("applied_input").size == m


# -- commands -----------------------------------------------------------------------------------------------------


@given(st.lists(finite, min_size=1, max_size=3))
def test_command_accepted_in_the_plants_unit(values: list[float]) -> None:
    msg = make_command_msg("voltage", len(values))
    set_float_data(msg, values)
    assert msg.layout.dim[0].label == "volts"
    assert parse_command(msg, "voltage", len(values)) == tuple(values)


def test_a_stamped_command_names_the_sample_it_answers_and_its_wire_bytes_are_rclpys() -> None:
    from rclpy.serialization import deserialize_message

    from smc_msgs_py.conversions import parse_stamped_command
    from smc_msgs_py.wire import CommandWire

    msg = make_command_msg("voltage", 1, 1_734_567_890_123_456_789)
    set_float_data(msg, [3.5])
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [
        ("volts", 1, 1), ("stamp_ns=1734567890123456789", 1, 1)]
    assert parse_stamped_command(msg, "voltage", 1) == ((3.5,), 1_734_567_890_123_456_789)
    assert parse_stamped_command(make_command_msg("voltage", 1), "voltage", 1) == ((0.0,), None)
    for mode, n, t_ns in (("voltage", 1, 1_000_000_000), ("torque", 3, 1_765_000_000_000_000_001)):
        wire = CommandWire(mode, n)
        assert wire.raw
        values = [0.5 * (i + 1) for i in range(n)]
        expected = make_command_msg(mode, n, t_ns)
        set_float_data(expected, values)
        # what a subscriber reads (field by field: CDR's alignment padding bytes need not be zero)
        back = deserialize_message(wire.payload(t_ns, values), Float64MultiArray)
        assert [(d.label, d.size, d.stride) for d in back.layout.dim] == [
            (d.label, d.size, d.stride) for d in expected.layout.dim]
        assert back.layout.data_offset == 0 and list(back.data) == values
    for label, size in (("stamp_ns=12", 1), ("stamp_ns=00000000010000000001", 1), ("stamp_ns=1734567890123456789", 2),
                        ("stamp_ns=+734567890123456789", 1), ("time", 1)):
        bad = make_command_msg("voltage", 1, 1_734_567_890_123_456_789)
        bad.layout.dim[1].label, bad.layout.dim[1].size = label, size
        with pytest.raises(CommandError, match="is not a stamp") as err:
            parse_stamped_command(bad, "voltage", 1)
        assert err.value.reason == "layout"


def test_a_plain_array_without_layout_is_a_command_in_the_plants_unit() -> None:
    """What ``ros2 topic pub /controller/commands std_msgs/msg/Float64MultiArray '{data: [6.0]}'`` and a
    ros2_control forward command controller send: no layout, one value per input."""
    plain = Float64MultiArray()
    plain.data = [6.0]
    assert parse_command(plain, "voltage", 1) == (6.0,)
    assert parse_command(plain, "torque", 1) == (6.0,)
    three = Float64MultiArray()
    three.data = [0.1, -0.2, 0.3]
    assert parse_command(three, "torque", 3) == (0.1, -0.2, 0.3)
    plain.data = [math.inf]
    with pytest.raises(CommandError, match="not finite"):
        parse_command(plain, "voltage", 1)


def test_commands_refused_with_the_reason() -> None:
    torque = make_command_msg("torque", 1)
    assert torque.layout.dim[0].label == "newton_metres"
    with pytest.raises(CommandError, match=r"torque command refused: this plant takes voltage \('volts'\)"):
        parse_command(torque, "voltage", 1)
    two = make_command_msg("voltage", 2)
    with pytest.raises(CommandError, match=r"2 values .* 1 input"):
        parse_command(two, "voltage", 1)
    bad = make_command_msg("voltage", 1)
    set_float_data(bad, [math.nan])
    with pytest.raises(CommandError, match="not finite"):
        parse_command(bad, "voltage", 1)
    bare = Float64MultiArray()
    bare.data = [1.0, 2.0]
    with pytest.raises(CommandError, match=r"2 values \(more than inputs\); this plant has 1 input") as err:
        parse_command(bare, "voltage", 1)
    assert err.value.reason == "wrong_length"
    huge = Float64MultiArray()
    huge.data = array.array("d", bytes(8 * 10**6))
    with pytest.raises(CommandError, match=r"1000000 values \(more"):
        parse_command(huge, "voltage", 1)
    shifted = make_command_msg("voltage", 1)
    shifted.layout.data_offset = 7
    with pytest.raises(CommandError, match="data_offset 7") as err:
        parse_command(shifted, "voltage", 1)
    assert err.value.reason == "layout"
    strided = make_command_msg("voltage", 1)
    strided.layout.dim[0].stride = 999
    with pytest.raises(CommandError, match="stride 999") as err:
        parse_command(strided, "voltage", 1)
    assert err.value.reason == "layout"
    odd = make_command_msg("voltage", 1)
    odd.layout.dim[0].label = "amperes"
    with pytest.raises(CommandError, match="'amperes'"):
        parse_command(odd, "voltage", 1)


# -- joint states -------------------------------------------------------------------------------------------------


@given(st.integers(min_value=0, max_value=2**62), st.lists(finite, min_size=1, max_size=3))
@settings(max_examples=30, deadline=None)
def test_joint_state_round_trip(t_ns: int, pos: list[float]) -> None:
    msg = make_joint_state_msg([f"j{i}" for i in range(len(pos))])
    vel = [2.0 * p for p in pos]
    eff = [-p for p in pos]
    set_joint_state(msg, t_ns, pos, vel, eff)
    assert read_joint_state(msg) == (t_ns, tuple(pos), tuple(vel), tuple(eff))


# -- reference preview --------------------------------------------------------------------------------------------


def _cubic(coef: tuple[float, float, float, float], t: float) -> tuple[float, float, float, float]:
    a0, a1, a2, a3 = coef
    return (a0 + a1 * t + a2 * t**2 + a3 * t**3, a1 + 2 * a2 * t + 3 * a3 * t**2, 2 * a2 + 6 * a3 * t, 6 * a3)


@given(
    st.tuples(finite, finite, finite, finite).map(lambda c: tuple(x * 1e-3 for x in c)),
    st.floats(min_value=0.0, max_value=1.0),
    st.integers(min_value=-50, max_value=50),
)
@settings(max_examples=100, deadline=None)
def test_preview_reproduces_a_cubic_between_samples(coef: tuple[float, float, float, float], frac: float,
                                                   k0: int) -> None:
    dt, n = 1.0e-3, 40
    t_first = k0 * dt
    samples = [[_cubic(coef, t_first + i * dt)] for i in range(n)]
    pv = read_preview(make_preview_msg(1_797_000_000_123_456_789, t_first, dt, samples))
    assert pv.origin_ns == 1_797_000_000_123_456_789
    t = t_first + frac * (n - 1) * dt
    (got,), ok = pv.at(t)
    assert ok
    want = _cubic(coef, t)
    scale = 1.0 + sum(abs(c) for c in coef) * 1e3
    for g, w in zip(got, want, strict=True):
        assert g == pytest.approx(w, abs=1e-9 * scale)


def test_preview_outside_its_window_holds_and_says_so() -> None:
    dt = 1.0e-3
    samples = [[(float(i), 1.0, 0.5, 0.25), (10.0 + i, 0.0, 0.0, 0.0)] for i in range(5)]
    pv = read_preview(make_preview_msg(0, 1.0, dt, samples))
    assert pv.n_joints == 2 and pv.n_derivatives == 4
    before, ok = pv.at(0.5)
    assert not ok and before == ((0.0, 0.0, 0.0, 0.0), (10.0, 0.0, 0.0, 0.0))
    after, ok = pv.at(2.0)
    assert not ok and after == ((4.0, 0.0, 0.0, 0.0), (14.0, 0.0, 0.0, 0.0))
    exact, ok = pv.at(1.0 + 3 * dt)
    assert ok and exact == ((3.0, 1.0, 0.5, 0.25), (13.0, 0.0, 0.0, 0.0))


def test_malformed_previews_are_refused() -> None:
    msg = make_preview_msg(0, 0.0, 1e-3, [[(0.0, 0.0)]] * 3)
    assert msg.layout.data_offset == PREVIEW_HEADER_SIZE
    msg.data = list(msg.data)[:-1]
    with pytest.raises(PreviewError, match="carries"):
        read_preview(msg)
    record = make_record_msg(RecordLayout([Field("a", 1)]))
    with pytest.raises(PreviewError, match="dimensions"):
        read_preview(record)
    with pytest.raises(PreviewError, match="positive"):
        make_preview_msg(0, 0.0, 0.0, [[(0.0,)]])


# -- ROS parameters from the schema -------------------------------------------------------------------------------


@dataclass(frozen=True)
class DemoParams(ParamSet):
    gain: float = param(2.0, lo=0.5, hi=10.0, unit="V/rad", doc="a gain")
    count: int = param(3, lo=1, hi=9, doc="a count")
    mode: str = param("a", choices=("a", "b"), doc="a mode")
    flag: bool = param(False, doc="a flag")
    open_ended: float = param(1.0, lo=0.0, unit="s", doc="no upper bound")


def test_descriptors_carry_type_range_unit_and_read_only() -> None:
    from rcl_interfaces.msg import ParameterType

    specs = schema_specs(DemoParams, prefix="demo", read_only=["count"])
    assert list(specs) == ["demo.gain", "demo.count", "demo.mode", "demo.flag", "demo.open_ended"]
    gain = descriptor(specs["demo.gain"], "demo.gain")
    assert gain.type == ParameterType.PARAMETER_DOUBLE
    assert (gain.floating_point_range[0].from_value, gain.floating_point_range[0].to_value) == (0.5, 10.0)
    assert "V/rad" in gain.description and not gain.read_only
    count = descriptor(specs["demo.count"])
    assert count.type == ParameterType.PARAMETER_INTEGER and count.read_only
    assert (count.integer_range[0].from_value, count.integer_range[0].to_value) == (1, 9)
    mode = descriptor(specs["demo.mode"])
    assert mode.type == ParameterType.PARAMETER_STRING and "a, b" in mode.additional_constraints
    assert descriptor(specs["demo.flag"]).type == ParameterType.PARAMETER_BOOL
    open_ended = descriptor(specs["demo.open_ended"]).floating_point_range[0]
    assert open_ended.from_value == 0.0 and open_ended.to_value > 1e300


def test_check_value_names_the_parameter_and_its_range() -> None:
    specs = schema_specs(DemoParams, prefix="demo")
    assert check_value(specs["demo.gain"], 3, "controller.demo.gain") == 3.0
    with pytest.raises(ParameterError, match=r"controller\.demo\.gain = 20\.0 is outside its range \[0\.5, 10\]"):
        check_value(specs["demo.gain"], 20.0, "controller.demo.gain")
    with pytest.raises(ParameterError, match=r"controller\.demo\.mode = 'c': accepted values are a, b"):
        check_value(specs["demo.mode"], "c", "controller.demo.mode")
    with pytest.raises(ParameterError, match=r"demo\.count = 'x': cannot be read as int"):
        parse_text(specs["demo.count"], "x", "demo.count")


@given(st.floats(min_value=-1e12, max_value=1e12, allow_nan=False))
def test_formatted_doubles_stay_doubles(value: float) -> None:
    spec = node_spec("x", 0.0)
    text = format_value(spec, value)
    assert any(c in text for c in ".eE")  # ROS's parser would read "5" as an integer
    assert float(text) == value


def test_params_file_is_read_back_by_ros_with_its_types(tmp_path: Path, fresh_domain_id: int) -> None:
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    path = write_params_file(tmp_path / "params.yaml", {
        "probe": {"gain": 5.0, "tiny": 1.0e-5, "count": 3, "name": "egr", "empty": "", "flag": True,
                  "num_text": "12", "demo.k1": 150.0, "topics": ["/joint_states", "/reference"]},
    })
    ctx = Context()
    rclpy.init(args=["--ros-args", "--params-file", str(path)], context=ctx, domain_id=fresh_domain_id)
    try:
        node = Node("probe", context=ctx, automatically_declare_parameters_from_overrides=True,
                    start_parameter_services=False, enable_rosout=False)
        got = {name: node.get_parameter(name).value for name in
               ("gain", "tiny", "count", "name", "empty", "flag", "num_text", "demo.k1", "topics")}
        node.destroy_node()
    finally:
        ctx.try_shutdown()
    assert got == {"gain": 5.0, "tiny": 1.0e-5, "count": 3, "name": "egr", "empty": "", "flag": True,
                   "num_text": "12", "demo.k1": 150.0, "topics": ["/joint_states", "/reference"]}
    assert isinstance(got["gain"], float) and isinstance(got["count"], int)


# -- command line of smc run --------------------------------------------------------------------------------------


def test_param_overrides_are_split_by_node() -> None:
    assert parse_overrides(["controller.super_twisting.k1=150", "plant.temperature_c = 100"]) == {
        "controller": {"super_twisting.k1": "150"},
        "plant": {"temperature_c": "100"},
    }
    assert parse_overrides(["lambda_per_s=50"]) == {"": {"lambda_per_s": "50"}}  # its node found later
    for bad in ("controller", "controller.=3", ".x=1"):
        with pytest.raises(ParameterError, match=r"NODE\.NAME=VALUE"):
            parse_overrides([bad])


@pytest.mark.skipif(bool(unavailable_reason()), reason="the EGR benchmark scenario is not importable in this build")
def test_overrides_are_typed_and_checked_before_anything_starts() -> None:
    typed = validate_overrides(ExperimentSpec(params={"controller": {"super_twisting.k1": "200",
                                                                      "lambda_per_s": "50"},
                                                      "plant": {"temperature_c": "100"}}))
    assert typed[topics.CONTROLLER_NODE]["super_twisting.k1"] == 200.0
    assert typed[topics.CONTROLLER_NODE]["lambda_per_s"] == 50.0
    assert typed[topics.PLANT_NODE]["temperature_c"] == 100.0
    assert typed[topics.REFERENCE_NODE]["auto_start"] is False
    cases = [
        (ExperimentSpec(law="nope"), "unknown law 'nope'; accepted: .*super_twisting"),
        (ExperimentSpec(plant="nope"), "unknown plant 'nope'; accepted: egr"),
        (ExperimentSpec(params={"controller": {"nope": "1"}}), "controller has no parameter 'nope'"),
        (ExperimentSpec(params={"controller": {"lambda_per_s": "-1"}}), r"lambda_per_s = -1\.0 is outside"),
        (ExperimentSpec(params={"plant": {"temperature_c": "hot"}}), "temperature_c = 'hot': cannot be read"),
        (ExperimentSpec(params={"robot": {"x": "1"}}), "unknown node 'robot'; accepted: plant, controller"),
        (ExperimentSpec(params={"": {"k1": "3"}}), "write controller.super_twisting.k1"),
        (ExperimentSpec(surface="s3"), "surface = 's3': accepted values are s1, s2"),
    ]
    for spec, pattern in cases:
        with pytest.raises(ParameterError, match=pattern):
            validate_overrides(spec)


# -- shared-memory clean-up ---------------------------------------------------------------------------------------


def test_only_segments_of_dead_owners_are_removed(tmp_path: Path) -> None:
    live, dead = "fastrtps_0123456789abcdef", "fastrtps_fedcba9876543210"
    for base in (live, dead, "fastrtps_port7411", "fastrtps_port7413"):
        (tmp_path / base).write_bytes(b"x")
        (tmp_path / f"{base}_el").write_bytes(b"")
    (tmp_path / "sem.fastrtps_port7413_mutex").write_bytes(b"")
    (tmp_path / "unrelated_el").write_bytes(b"")
    held = [os.open(tmp_path / f"{b}_el", os.O_RDONLY) for b in (live, "fastrtps_port7411")]
    for fd in held:
        fcntl.flock(fd, fcntl.LOCK_SH)  # what a live participant does
    try:
        removed = {p.name for p in clean_dead_dds_segments(tmp_path)}
    finally:
        for fd in held:
            os.close(fd)
    assert removed == {dead, f"{dead}_el", "fastrtps_port7413", "fastrtps_port7413_el", "sem.fastrtps_port7413_mutex"}
    left = {p.name for p in tmp_path.iterdir()}
    assert {live, f"{live}_el", "fastrtps_port7411", "fastrtps_port7411_el", "unrelated_el"} <= left


# -- the reference node's sample cache ----------------------------------------------------------------------------


class _Counting:
    """A trajectory r(t) = 1 + t (one joint, r and r' only) that counts the times it is evaluated at."""

    def __init__(self) -> None:
        self.calls = 0

    def sample_array(self, t_s: np.ndarray) -> np.ndarray:
        self.calls += len(t_s)
        return np.stack([1.0 + t_s, np.ones_like(t_s)], axis=1)[:, None, :]


def test_preview_cache_holds_r0_before_the_origin_and_computes_each_sample_once() -> None:
    from smc_plant_sim.preview_cache import PreviewCache

    traj = _Counting()
    cache = PreviewCache(traj, 1.0e-3)  # type: ignore[arg-type]
    window = cache.window(-3, 2)
    assert window[:3] == [((1.0, 0.0, 0.0, 0.0),)] * 3  # pre-roll: r(0), zero derivatives
    assert window[3:] == [((1.0, 1.0, 0.0, 0.0),), ((1.001, 1.0, 0.0, 0.0),), ((1.002, 1.0, 0.0, 0.0),)]
    calls = traj.calls
    assert cache.window(1, 2) == window[4:]  # already known: not evaluated again
    assert traj.calls == calls
    cache.window(5, 5)
    assert traj.calls == calls + 1
