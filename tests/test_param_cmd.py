"""``smc param`` against a real node in another process: typed parsing, refusals with reasons, exit codes."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st
from rcl_interfaces.msg import ParameterType

from smc_control.commands.param import format_value, from_parameter_value, main, parse_value, to_parameter_value

TARGET = "param_target"
NODE_SCRIPT = r'''
import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.experimental import EventsExecutor
from rclpy.node import Node

rclpy.init()
node = Node("param_target")
node.declare_parameter("gain", 2.5, ParameterDescriptor(
    description="loop gain (1/s)", floating_point_range=[FloatingPointRange(from_value=0.0, to_value=10.0)]))
node.declare_parameter("count", 3, ParameterDescriptor(
    integer_range=[IntegerRange(from_value=1, to_value=100, step=1)]))
node.declare_parameter("enabled", True)
node.declare_parameter("mode", "fast", ParameterDescriptor(description="fast or slow"))
node.declare_parameter("weights", [1.0, 2.0])
node.declare_parameter("frozen", 7, ParameterDescriptor(read_only=True))

def validate(params):
    for p in params:
        if p.name == "mode" and p.value not in ("fast", "slow"):
            return SetParametersResult(successful=False, reason=f"mode must be fast or slow, got {p.value!r}")
    return SetParametersResult(successful=True)

node.add_on_set_parameters_callback(validate)
executor = EventsExecutor()
executor.add_node(node)
print("READY", flush=True)
while rclpy.ok():
    executor.spin_once(timeout_sec=0.1)
'''


# Fast DDS announces a running participant every 3 s; a newcomer (each `smc param` call) is found at the target's
# next announcement, up to ~3 s. The target announces every 0.2 s here so the test's ~20 calls stay short.
FAST_ANNOUNCE_XML = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="fast_announce" is_default_profile="true">
    <rtps><builtin><discovery_config>
      <leaseAnnouncement><sec>0</sec><nanosec>200000000</nanosec></leaseAnnouncement>
    </discovery_config></builtin></rtps>
  </participant>
</profiles>
"""


@pytest.fixture(scope="module")
def target(tmp_path_factory: pytest.TempPathFactory, module_domain_id: int) -> Iterator[dict[str, str]]:
    """The node under test in its own process; this process's environment points at its domain (conftest's
    allocation, so that no earlier test's lingering participant shares it)."""
    tmp = tmp_path_factory.mktemp("param")
    env = {
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_DOMAIN_ID": str(module_domain_id),
        "ROS_LOG_DIR": str(tmp / "ros_log"),
    }
    script = tmp / "node.py"
    script.write_text(NODE_SCRIPT)
    profile = tmp / "fast_announce.xml"
    profile.write_text(FAST_ANNOUNCE_XML)
    with pytest.MonkeyPatch.context() as mp:
        for key, value in env.items():
            mp.setenv(key, value)
        proc_env = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=str(profile))
        proc = subprocess.Popen([sys.executable, str(script)], env=proc_env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "READY"
        try:
            yield dict(os.environ)
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
                subprocess.run([str(Path(sys.executable).parent / "fastdds"), "shm", "clean"], check=False,
                               capture_output=True)


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_list_shows_types_values_and_flags(target: dict[str, str], capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "list", TARGET)
    assert code == 0
    lines = {line.split()[0]: line for line in out.splitlines()}
    assert {"gain", "count", "enabled", "mode", "weights", "frozen", "use_sim_time"} <= set(lines)
    assert "double" in lines["gain"] and "2.5" in lines["gain"] and "loop gain (1/s)" in lines["gain"]
    assert "double array" in lines["weights"] and "[1.0, 2.0]" in lines["weights"]
    assert "(read-only)" in lines["frozen"] and "(read-only)" not in lines["count"]


def test_get_prints_bare_values(target: dict[str, str], capsys: pytest.CaptureFixture[str]) -> None:
    assert run(capsys, "get", TARGET, "enabled")[:2] == (0, "true\n")
    assert run(capsys, "get", "/" + TARGET, "frozen")[:2] == (0, "7\n")
    code, out, _ = run(capsys, "describe", TARGET, "gain")
    assert code == 0 and "double" in out and "range [0, 10]" in out


def test_set_parses_by_declared_type(target: dict[str, str], capsys: pytest.CaptureFixture[str]) -> None:
    # "4" would be an integer by its look; the declared type (double) decides
    assert run(capsys, "set", TARGET, "gain", "4")[0] == 0
    assert run(capsys, "get", TARGET, "gain")[1] == "4.0\n"
    assert run(capsys, "set", TARGET, "weights", "[3, 4.5, -1e-3]")[0] == 0
    assert run(capsys, "get", TARGET, "weights")[1] == "[3.0, 4.5, -0.001]\n"
    assert run(capsys, "set", TARGET, "enabled", "off")[0] == 0
    assert run(capsys, "get", TARGET, "enabled")[1] == "false\n"
    assert run(capsys, "set", TARGET, "mode", "slow")[0] == 0
    assert run(capsys, "get", TARGET, "mode")[1] == "slow\n"


def test_refusals_print_the_reason_and_change_nothing(target: dict[str, str],
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    before = run(capsys, "get", TARGET, "mode")[1]
    code, _, err = run(capsys, "set", TARGET, "mode", "medium")
    assert code == 1 and "mode must be fast or slow, got 'medium'" in err
    assert run(capsys, "get", TARGET, "mode")[1] == before
    code, _, err = run(capsys, "set", TARGET, "count", "500")  # outside the declared IntegerRange
    assert code == 1 and "refused count = 500" in err
    code, _, err = run(capsys, "set", TARGET, "frozen", "8")
    assert code == 1 and "read-only" in err
    assert run(capsys, "get", TARGET, "frozen")[1] == "7\n"


def test_bad_values_and_names_exit_2(target: dict[str, str], capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(capsys, "set", TARGET, "count", "2.5")
    assert code == 2 and "count is integer" in err and "not an integer" in err
    code, _, err = run(capsys, "set", TARGET, "enabled", "maybe")
    assert code == 2 and "not a bool" in err
    code, _, err = run(capsys, "get", TARGET, "nonexistent")
    assert code == 2 and "has no parameter nonexistent" in err and "gain" in err
    assert run(capsys, "get", TARGET)[0] == 2  # argparse: NAME missing
    assert run(capsys, "fetch", TARGET)[0] == 2


def test_unknown_node_exits_2_after_a_bounded_wait(target: dict[str, str],
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(capsys, "--timeout", "1", "list", "nobody")
    assert code == 2
    assert "no node /nobody" in err and "within 1 s" in err and "nodes seen: " in err


def test_through_the_smc_command(target: dict[str, str]) -> None:
    done = subprocess.run([sys.executable, "-m", "smc_control.cli", "param", "get", TARGET, "count"], check=False,
                          env=target, capture_output=True, text=True, timeout=60)
    assert (done.returncode, done.stdout) == (0, "3\n"), done.stderr


# ---- pure value handling ----------------------------------------------------------------------------------------

finite = st.floats(allow_nan=False)
words = st.text(alphabet=st.characters(whitelist_categories=("L", "N"), whitelist_characters="_-./"), min_size=1)
CASES: list[tuple[int, Any]] = [
    (ParameterType.PARAMETER_BOOL, st.booleans()),
    (ParameterType.PARAMETER_INTEGER, st.integers(-(2**63), 2**63 - 1)),
    (ParameterType.PARAMETER_DOUBLE, finite),
    (ParameterType.PARAMETER_STRING, st.text()),
    (ParameterType.PARAMETER_BOOL_ARRAY, st.lists(st.booleans())),
    (ParameterType.PARAMETER_INTEGER_ARRAY, st.lists(st.integers(-(2**63), 2**63 - 1))),
    (ParameterType.PARAMETER_DOUBLE_ARRAY, st.lists(finite)),
    (ParameterType.PARAMETER_STRING_ARRAY, st.lists(words)),
    (ParameterType.PARAMETER_BYTE_ARRAY, st.binary()),
]


@pytest.mark.parametrize(("kind", "values"), CASES)
@given(data=st.data())
def test_format_then_parse_is_identity(kind: int, values: Any, data: st.DataObject) -> None:
    value = data.draw(values)
    assert parse_value(format_value(value), kind) == value
    # through the message as well (the service carries ParameterValue)
    back = from_parameter_value(to_parameter_value(value, kind))
    assert back == value or (kind == ParameterType.PARAMETER_DOUBLE_ARRAY and list(back) == list(value))


def test_untyped_values_are_inferred() -> None:
    unset = ParameterType.PARAMETER_NOT_SET
    assert parse_value("3", unset) == 3 and isinstance(parse_value("3", unset), int)
    assert parse_value("-3.5e2", unset) == -350.0
    assert parse_value("True", unset) is True
    assert parse_value("fast", unset) == "fast"
    assert parse_value("[1, 2.5]", unset) == [1.0, 2.5]
    assert parse_value("[a, 'b c']", unset) == ["a", "b c"]
    assert parse_value("[]", ParameterType.PARAMETER_DOUBLE_ARRAY) == []
    assert math.isinf(parse_value("inf", ParameterType.PARAMETER_DOUBLE))
    with pytest.raises(ValueError, match=r"0\.\.255"):
        parse_value("[256]", ParameterType.PARAMETER_BYTE_ARRAY)
