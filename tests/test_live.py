"""The live view's rules without ROS (smc_control/live.py): decimation, named channels, the bound on a client,
status messages, parameter names and types, and ``smc run --live``'s refusals."""

from __future__ import annotations

import json
import math
import socket
from pathlib import Path

import numpy as np
import pytest

from smc_control import live
from smc_msgs_py.layouts import (
    CONTROLLER_STATE_FIELDS,
    DIAGNOSTIC_EVENTS,
    PLANT_DIAGNOSTICS_FIELDS,
    controller_state_layout,
    plant_diagnostics_layout,
)
from smc_msgs_py.schema import ParameterError


def _arrivals(rate_hz: float, seconds: float, jitter_s: float, seed: int = 1) -> np.ndarray:
    """Arrival times (ns) of a stream at ``rate_hz`` with uniform jitter, in order."""
    rng = np.random.default_rng(seed)
    n = int(rate_hz * seconds)
    t = np.arange(n) / rate_hz + rng.uniform(-jitter_s, jitter_s, n)
    return np.sort((t * 1e9).astype(np.int64))


@pytest.mark.parametrize("rate_hz", [10.0, 100.0, 250.0])
def test_decimator_keeps_live_rate_hz_of_a_1khz_stream_by_taking_samples(rate_hz: float) -> None:
    arrivals = _arrivals(1000.0, 10.0, 0.3e-3)
    d = live.Decimator(rate_hz)
    kept = [i for i, t in enumerate(arrivals) if d.take(int(t))]
    assert abs(len(kept) - rate_hz * 10.0) <= d.capacity + 1  # the rate, give or take the first burst
    assert d.kept + d.dropped == len(arrivals)
    steady = np.diff(arrivals[kept]) * 1e-9
    assert np.median(steady) == pytest.approx(1.0 / rate_hz, rel=0.05)  # spread out, one a period


def test_decimator_at_or_above_the_streams_rate_keeps_every_sample_even_bunched() -> None:
    arrivals = _arrivals(1000.0, 5.0, 0.3e-3)
    d = live.Decimator(1000.0)
    assert all(d.take(int(t)) for t in arrivals)
    bunched = arrivals.copy()
    bunched[100:120] = bunched[120]  # 20 samples delayed to arrive at once (a descheduled process)
    d = live.Decimator(2000.0)
    assert all(d.take(int(t)) for t in bunched)
    d.set_rate(50.0)
    later = arrivals + arrivals[-1] + 1_000_000
    assert abs(sum(d.take(int(t)) for t in later) - 250) <= d.capacity + 1


def _record(layout, values):
    data = np.full(layout.size, math.nan)
    for name, v in values.items():
        data[layout.slice(name)] = v
    return {f.name: data[layout.slice(f.name)] for f in layout.fields}


def test_controller_state_message_names_every_field_with_the_law_error_unit_and_gains() -> None:
    layout = controller_state_layout(1, 1, ["k1", "k2"])
    fields = _record(layout, {"stamp_s": 12.5, "t_s": 0.25, "law_index": 2, "reference_ok": 1.0,
                              "position_rad": 0.1, "reference_rad": 0.4, "saturated": 0.0, "command": 3.0,
                              "gain:k1": 7.0, "gain:k2": 9.0})
    msg = live.controller_state_message(fields, "volts")
    wanted = {name for name, *_ in CONTROLLER_STATE_FIELDS} - {"law_index"}
    assert wanted <= set(msg)
    assert msg["law"] == "super_twisting"
    assert msg["error_rad"] == [pytest.approx(0.3)]
    assert msg["command"] == [3.0] and msg["command_unit"] == "volts"
    assert msg["gains"] == {"k1": [7.0], "k2": [9.0]}
    assert msg["reference_ok"] is True and msg["saturated"] == [False]
    assert msg["sliding"] == [None]  # NaN ("none yet") is null: JSON has no NaN
    data = live.encode(msg)
    assert data is not None
    json.loads(data, parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    schema = live.schemas()["state"]
    assert schema["title"] == "smc.ControllerState"
    assert set(msg) <= set(schema["properties"])
    assert "V or N m" in schema["properties"]["command"]["description"]


def test_plant_diagnostics_message_names_every_field_and_the_watchdog_state() -> None:
    layout = plant_diagnostics_layout(1)
    fields = _record(layout, {"event": DIAGNOSTIC_EVENTS["watchdog_tripped"], "watchdog_active": 1.0,
                              "command_age_s": 0.06, "window_rate_hz": 999.5, "command_sources": 1.0})
    msg = live.plant_diagnostics_message(fields)
    assert {name for name, *_ in PLANT_DIAGNOSTICS_FIELDS} <= set(msg)
    assert msg["event_name"] == "watchdog_tripped" and msg["watchdog"] == "tripped"
    assert set(msg) <= set(live.schemas()["plant_diagnostics"]["properties"])
    assert msg["window_rate_hz"] == 999.5


def test_every_channel_schema_is_an_object_schema_with_a_name() -> None:
    for key, schema in live.schemas().items():
        assert schema["type"] == "object" and schema["title"], key
        json.dumps(schema)


def test_diagnostics_are_laid_out_as_ros_diagnostic_arrays() -> None:
    msg = live.diagnostics_message(3_000_000_007, [("/plant", 1, "watchdog", "egr", {"rate_hz": "999.9"})])
    assert msg["header"]["stamp"] == {"sec": 3, "nanosec": 7}
    assert msg["status"] == [{"level": 1, "name": "/plant", "message": "watchdog", "hardware_id": "egr",
                              "values": [{"key": "rate_hz", "value": "999.9"}]}]
    assert live.schemas()["diagnostics"]["title"] == "diagnostic_msgs/msg/DiagnosticArray"


def test_an_oversized_message_is_not_sent_and_the_bound_on_a_client_is_fixed() -> None:
    assert live.encode({"text": "x" * live.MAX_MESSAGE_BYTES}) is None
    assert live.encode({"text": "x"}) == b'{"text":"x"}'
    assert live.QUEUED_BYTES_BOUND == live.BACKLOG_MESSAGES * live.MAX_MESSAGE_BYTES <= 8 * 2**20


def test_status_messages_warn_on_a_watchdog_trip_and_err_on_two_command_sources() -> None:
    s = live.StatusTracker()
    ok = {"watchdog": "ok", "command_sources": 1.0, "event_name": "periodic", "command_age_s": 0.001}
    assert s.plant(ok) == []
    [(key, level, text)] = s.plant({**ok, "watchdog": "tripped", "command_age_s": 0.06})
    assert (key, level) == ("plant:watchdog", live.WARNING) and "0.060 s" in text
    assert s.plant(ok) == [("plant:watchdog", None, "")]  # removed when the commands resume
    changes = s.plant({**ok, "command_sources": 2.0, "watchdog": "tripped"})
    assert ("plant:sources", live.ERROR) in [(k, lv) for k, lv, _ in changes]
    assert s.faults({"node": "plant", "total": 0.0, "counts": {}}) == (0, [])
    new, [(key, level, text)] = s.faults({"node": "plant", "total": 3.0, "counts": {"commands:wrong_unit": 3.0}})
    assert new == 3 and level == live.WARNING and "commands:wrong_unit 3" in text
    assert s.faults({"node": "plant", "total": 3.0, "counts": {}}) == (0, [])
    [(key, level, _)] = s.diagnostics([("/plant", 2, "two sources")])
    assert (key, level) == ("diagnostics:/plant", live.ERROR)
    assert s.diagnostics([("/plant", 0, "ok")]) == [("diagnostics:/plant", None, "")]


def test_parameter_names_are_node_dot_name_and_values_take_the_declared_type() -> None:
    assert live.split_parameter("controller.super_twisting.k1") == ("controller", "super_twisting.k1")
    for bad in ("super_twisting.k1", "recorder.bag_path", "controller."):
        with pytest.raises(ParameterError, match=r"NODE\.NAME"):
            live.split_parameter(bad)
    assert live.coerce("c.k1", 7, "double") == 7.0 and isinstance(live.coerce("c.k1", 7, "double"), float)
    assert live.coerce("c.n", 3.0, "integer") == 3
    assert live.coerce("c.a", [1, 2.5], "double array") == [1.0, 2.5]
    for value, kind in ((2.5, "integer"), (1, "bool"), ("7", "double"), (True, "double"), ([1], "string")):
        with pytest.raises(ParameterError, match=r"c\.x"):
            live.coerce("c.x", value, kind)


def test_parameter_sets_are_limited_per_second() -> None:
    now = [0.0]
    limit = live.RateLimit(3, clock=lambda: now[0])
    assert [limit.allow() for _ in range(5)] == [True, True, True, False, False]
    now[0] = 0.99
    assert not limit.allow()
    now[0] = 1.0
    assert limit.allow() and limit.refused == 3


def test_live_address_is_host_port_on_loopback_unless_named() -> None:
    assert live.parse_address("8765") == ("127.0.0.1", 8765)
    assert live.parse_address("0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert live.parse_address("[::1]:9001") == ("::1", 9001)
    for bad in ("x", "70000", ":80", "host:", "0"):
        with pytest.raises(ParameterError, match="HOST:"):
            live.parse_address(bad)


def test_smc_run_refuses_a_bad_or_busy_live_address_before_starting_anything(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from smc_control.commands.run import main

    assert main(["--live", "nowhere:port", "--bag", str(tmp_path / "a")]) == 2
    with socket.create_server(("127.0.0.1", 0)) as busy:
        port = busy.getsockname()[1]
        assert main(["--live", str(port), "--bag", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "expected [HOST:]PORT" in err[0]
    assert f"--live 127.0.0.1:{port}: cannot listen there" in err[-1]
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_the_shipped_layout_plots_fields_the_channels_have() -> None:
    layout = json.loads((Path(__file__).resolve().parents[1] / "docs" / "foxglove" / "bench.json").read_text())
    panels = layout["configById"]
    state = live.schemas()["state"]["properties"]
    paths = [p["value"] for k, v in panels.items() if k.startswith("Plot!") for p in v["paths"]]
    assert len(paths) >= 6
    for path in paths:
        topic, _, field = path.partition(".")
        assert topic == "/controller/state" and field.partition("[")[0] in state, path
    assert any(k.startswith("Parameters!") for k in panels)
    assert {v["topicPath"] for k, v in panels.items() if k.startswith("RawMessages!")} == {"/plant/diagnostics",
                                                                                          "/faults"}
