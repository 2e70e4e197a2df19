"""Start-up input a node refuses: exit code 2 and one line on stderr, no traceback, from every node.

``python -m <node> --ros-args --params-file /nonexistent.yaml`` (rclpy alone raises a traceback, exit code 1) for
the plant, the controller, the reference, the recorder and the composed bench; and, on the plant, a parameters
file that is a folder, one that is not YAML, and a remapping rcl refuses. None gets as far as joining a domain (in
the fast tier a node that did would fail on its unusable ROS_DOMAIN_ID, conftest.NO_DOMAIN).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

MODULES = ("smc_plant_sim.nodes.plant_node", "smc_control.nodes.controller_node", "smc_plant_sim.nodes.reference_node",
           "smc_control.nodes.recorder_node", "smc_control.nodes.bench_node")


def _run(module: str, *ros_args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", module, "--ros-args", *ros_args], capture_output=True, text=True,
                          timeout=180, check=False, cwd=cwd, env=dict(os.environ))


def _one_line(done: subprocess.CompletedProcess[str], *words: str) -> str:
    err = done.stderr.strip()
    what = f"exit {done.returncode}; stderr {err[-2000:]!r}"
    assert done.returncode == 2, what
    assert len(err.splitlines()) == 1 and "Traceback" not in err, what
    assert all(w in err for w in words), what
    return err


def test_params_files_are_found_among_the_ros_arguments() -> None:
    from smc_msgs_py.node_util import params_files

    assert params_files(["prog", "--params-file", "not_ros.yaml", "--ros-args", "-p", "a:=1", "--params-file",
                         "a.yaml", "-r", "x:=y", "--params-file", "b.yaml", "--", "--params-file", "c.yaml"]) == [
        "a.yaml", "b.yaml"]


@pytest.mark.parametrize("module", MODULES)
def test_a_missing_params_file_is_one_line_and_exit_2(module: str, tmp_path: Path) -> None:
    done = _run(module, "--params-file", "/nonexistent.yaml", cwd=tmp_path)
    line = _one_line(done, "/nonexistent.yaml", "cannot be read", "No such file")
    print(f"{module}: {line}")


def test_a_params_file_that_is_a_folder_or_not_yaml_is_one_line_and_exit_2(tmp_path: Path) -> None:
    folder = tmp_path / "folder.yaml"
    folder.mkdir()
    _one_line(_run("smc_plant_sim.nodes.plant_node", "--params-file", str(folder), cwd=tmp_path), str(folder))
    broken = tmp_path / "broken.yaml"
    broken.write_text("/plant:\n  ros__parameters: {rate_hz: [1, 2\n")
    line = _one_line(_run("smc_plant_sim.nodes.plant_node", "--params-file", str(broken), cwd=tmp_path),
                     str(broken), "not valid YAML")
    print(line)
    # what rcl refuses beyond that: its own log line, then one line and exit 2 (no traceback)
    done = _run("smc_plant_sim.nodes.plant_node", "-r", "no_separator", cwd=tmp_path)
    err = done.stderr.strip()
    assert done.returncode == 2 and "Traceback" not in err and err.splitlines()[-1].startswith(
        "ROS arguments refused:"), (done.returncode, err[-2000:])
