"""The parameters-file reader: rcl's section rules (wildcards, nesting, file order) and one-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from smc_msgs_py.params_file import read_params_file
from smc_msgs_py.schema import ParameterError

TEXT = """
/**:
  ros__parameters:
    use_sim_time: false
    law: pid
controller:
  ros__parameters:
    law: super_twisting
    super_twisting:
      k1: 250.0
/bench1/*:
  ros__parameters:
    use_sim_time: true
/plnt:
  ros__parameters:
    temperature_c: 60.0
"""


def test_sections_apply_as_rcl_applies_them(tmp_path: Path) -> None:
    path = tmp_path / "p.yaml"
    path.write_text(TEXT)
    pf = read_params_file(path)
    assert pf.for_node("/controller") == {"use_sim_time": False, "law": "super_twisting", "super_twisting.k1": 250.0}
    assert pf.for_node("/bench1/controller") == {"use_sim_time": True, "law": "pid"}
    assert pf.for_node("/plant") == {"use_sim_time": False, "law": "pid"}
    assert pf.unmatched_sections(["/plant", "/controller", "/reference", "/recorder"]) == ["/bench1/*", "/plnt"]


@pytest.mark.parametrize(("text", "needle"), [
    ("a: [b", "not valid YAML at line"),
    ("- 1\n- 2\n", "want a mapping"),
    ("/plant:\n  temperature_c: 3\n", "ros__parameters"),
    ("/plant:\n  ros__parameters:\n    x: [[1]]\n", "nested list"),
])
def test_malformed_files_are_one_line_errors(tmp_path: Path, text: str, needle: str) -> None:
    path = tmp_path / "p.yaml"
    path.write_text(text)
    with pytest.raises(ParameterError, match=needle) as info:
        read_params_file(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_a_missing_file_is_a_one_line_error(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="cannot be read"):
        read_params_file(tmp_path / "absent.yaml")


def test_a_list_parameter_as_launch_ros_writes_it_is_read_as_a_list(tmp_path: Path) -> None:
    """``ros2 launch`` hands a node ``Node(parameters=[{"topics": [...]}])`` as a file that launch_ros writes with
    ``yaml.dump`` of the tuples it normalizes lists into (``!!python/tuple``); rcl reads the sequence and ignores
    the tag, and so must the nodes' own check of the file (it refused the recorder's ``topics`` as not YAML)."""
    import yaml

    path = tmp_path / "launch_params.yaml"
    path.write_text(yaml.dump({"/recorder": {"ros__parameters": {"bag_path": "/tmp/b",
                                                                 "topics": ("joint_states", "reference")}}}))
    assert "!!python/tuple" in path.read_text()
    values = read_params_file(path).for_node("/recorder")
    assert list(values["topics"]) == ["joint_states", "reference"] and values["bag_path"] == "/tmp/b"
    path.write_text("/recorder:\n  ros__parameters:\n    x: !!python/object/apply:os.system ['true']\n")
    with pytest.raises(ParameterError, match="not valid YAML"):  # still no other Python tag
        read_params_file(path)
