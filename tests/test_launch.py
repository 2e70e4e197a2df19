"""The launch file: it loads from the venv prefix alone, its arguments take the registered names only, a node's
failure fails the launch, and what it starts is sound.

There is no ``launch`` / ``launch_ros`` on PyPI, so the file runs here against a stand-in that records what it asks
for (``tests/launch_stand_in.py``); the names it uses are checked against the packages' entry points and
registries. With ``SMC_ROS2_CLI`` naming the ``ros2`` command of a ROS 2 install (one built from the Jazzy sources
in a scratch venv will do), :func:`test_the_real_ros2_launch_from_the_venv_prefix` runs the real ``ros2 launch``
too.

``smc_control/launch/names.json`` (the accepted names and the recorded topics, which the launch file reads instead
of importing the project) is written from the registries by ``.venv/bin/python tests/test_launch.py``.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import json
import os
import py_compile
import signal
import subprocess
import sys
import time
import types
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import launch_stand_in
import pytest
from conftest import reaped
from launch_stand_in import Recorded, actions, named

REPO = Path(__file__).resolve().parents[1]
VENV = Path(sys.executable).parent.parent
LAUNCH_FILE = REPO / "smc_control" / "launch" / "egr_benchmark.launch.py"
NAMES_FILE = LAUNCH_FILE.with_name("names.json")
CHOSEN = ("plant", "law", "surface", "trajectory")


def expected_names() -> dict[str, Any]:
    """What ``names.json`` holds: each argument's accepted names (the registries' built-ins: the launch files import
    nothing of the project, so a plugin's names run through ``smc run``), the recorder's topics and the live view's
    default address and port."""
    from smc_control import live
    from smc_control.laws import LAWS
    from smc_control.surfaces import SURFACES
    from smc_msgs_py import topics
    from smc_plant_sim.registry import PLANTS, TRAJECTORIES

    def builtins(table: Any) -> list[str]:
        return [name for name, entry in table.entries().items() if entry.builtin]

    return {"choices": {"plant": builtins(PLANTS), "law": builtins(LAWS), "surface": list(SURFACES),
                        "trajectory": builtins(TRAJECTORIES)},
            "recorder_topics": [topics.relative(t) for t in topics.EXPERIMENT_TOPICS],
            "live": {"address": live.DEFAULT_ADDRESS, "port": live.DEFAULT_PORT}}


def installed_launch_file() -> Path:
    """The launch file as ``ros2 launch smc_control egr_benchmark.launch.py`` finds it from the venv prefix: by
    ``os.walk`` of the package's share folder."""
    share = VENV / "share" / "smc_control"
    found = [Path(root, n) for root, _, names in os.walk(share) for n in names if n == LAUNCH_FILE.name]
    assert len(found) == 1, f"{LAUNCH_FILE.name} in {share}: {found}"
    return found[0]


@pytest.fixture
def launch_actions() -> Iterator[list[Recorded]]:
    launch_stand_in.install()
    try:
        yield actions(launch_stand_in.load_description(str(LAUNCH_FILE)))
    finally:
        launch_stand_in.uninstall()


def test_names_file_is_written_from_the_registries() -> None:
    assert NAMES_FILE.is_file(), f"{NAMES_FILE} is missing: write it with `.venv/bin/python tests/test_launch.py`"
    assert json.loads(NAMES_FILE.read_text()) == expected_names(), (
        f"{NAMES_FILE.name} is stale: write it again with `.venv/bin/python tests/test_launch.py`")


def test_launch_file_loads_from_the_venv_prefix_without_the_project(tmp_path: Path) -> None:
    """Stands for ``AMENT_PREFIX_PATH=.venv ros2 launch smc_control egr_benchmark.launch.py --show-args`` on a ROS
    install that has none of the project's modules on its path: the installed file, loaded as launch loads it in
    a Python process whose path is the standard library and the stand-in only, builds its description, and its
    arguments take the registered names (what ``--show-args`` lists as "Valid choices")."""
    probe = (
        "import importlib.util, json, sys\n"
        f"sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
        "import launch_stand_in\n"
        "present = [m for m in ('smc_msgs_py', 'smc_plant_sim', 'smc_control', 'numpy', 'rclpy')\n"
        "           if importlib.util.find_spec(m) is not None]\n"
        "assert not present, f'the probe can import {present}'\n"
        "launch_stand_in.install()\n"
        f"description = launch_stand_in.load_description({str(installed_launch_file())!r})\n"
        "print(json.dumps(launch_stand_in.arguments(description)))\n"
    )
    env = {"PATH": os.environ.get("PATH", ""), "AMENT_PREFIX_PATH": str(VENV)}
    done = subprocess.run([sys.executable, "-I", "-S", "-c", probe], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr[-3000:]
    arguments = json.loads(done.stdout)
    assert list(arguments) == ["namespace", "plant", "law", "surface", "trajectory", "bag_path", "live",
                               "live_address", "live_port"]
    choices = {**expected_names()["choices"], "live": ["false", "true"]}
    for name, argument in arguments.items():
        assert argument["choices"] == choices.get(name), name
        if name in CHOSEN:
            assert argument["default_value"] in argument["choices"], name
    assert "nonsense" not in arguments["law"]["choices"]


def test_a_node_exiting_non_zero_fails_the_launch(launch_actions: list[Recorded]) -> None:
    """Stands for ``ros2 launch smc_control egr_benchmark.launch.py bag_path:=EXISTING`` (the recorder refuses the
    parameter and exits 2): that node's exit handler raises, which launch logs as one line, shutting the launch down
    (every other node gets SIGINT, the recorder closes the bag) and exiting 1. A node that exits 0 shuts the launch
    down with exit 0. Every node has such a handler, registered in the description itself."""
    nodes = {n.kwargs["name"]: n for n in named(launch_actions, "Node") if n.kwargs["name"] != "live"}
    handlers = [h.args[0] for h in named(launch_actions, "RegisterEventHandler")]
    assert all(type(h).__name__ == "OnProcessExit" for h in handlers)
    assert sorted(id(h.kwargs["target_action"]) for h in handlers) == sorted(map(id, nodes.values()))
    for handler in handlers:
        name = handler.kwargs["target_action"].kwargs["name"]
        on_exit = handler.kwargs["on_exit"]
        assert callable(on_exit), f"{name}: on_exit {on_exit!r} cannot tell a failure from a clean exit"
        context = types.SimpleNamespace()
        with pytest.raises(RuntimeError, match=f"^node '{name}' exited with code 2: the experiment stops$"):
            on_exit(types.SimpleNamespace(returncode=2, action=nodes[name]), context)
        clean = on_exit(types.SimpleNamespace(returncode=0, action=nodes[name]), context)
        assert [type(a).__name__ for a in clean] == ["Shutdown"]
        assert name in clean[0].kwargs["reason"]


def test_launch_file_compiles(tmp_path: Path) -> None:
    py_compile.compile(str(LAUNCH_FILE), cfile=str(tmp_path / "launch.pyc"), doraise=True)


def test_launch_file_names_existing_executables(launch_actions: list[Recorded]) -> None:
    nodes = named(launch_actions, "Node")
    started = {(n.kwargs["package"], n.kwargs["executable"]) for n in nodes}
    assert started == {("smc_plant_sim", "plant"), ("smc_plant_sim", "reference"),
                       ("smc_control", "controller"), ("smc_control", "recorder"), ("smc_control", "live")}
    for package, executable in started:
        scripts = {ep.name: ep for ep in importlib.metadata.distribution(package).entry_points
                   if ep.group == "console_scripts"}
        assert executable in scripts, f"{package} has no executable {executable}"
        module, _, func = scripts[executable].value.partition(":")
        assert callable(getattr(importlib.import_module(module), func))


def test_launch_file_configures_the_benchmark(launch_actions: list[Recorded]) -> None:
    params = {n.kwargs["executable"]: n.kwargs["parameters"][0] for n in named(launch_actions, "Node")}
    defaults = {a.args[0]: a.kwargs["default_value"] for a in named(launch_actions, "DeclareLaunchArgument")}

    def value(v: Any) -> Any:  # a LaunchConfiguration stands for its argument's default
        return defaults[v.args[0]] if type(v).__name__ == "LaunchConfiguration" else v

    assert value(params["plant"]["plant"]) == "egr"
    assert value(params["reference"]["trajectory"]) == "egr_benchmark"
    assert value(params["controller"]["law"]) == "super_twisting"
    assert value(params["controller"]["surface"]) == "s2"
    assert str(value(params["recorder"]["bag_path"])).startswith("runs/")
    # the recorder records the bench's own topics (relative: resolved in its namespace), not every topic
    from smc_msgs_py import topics

    assert params["recorder"]["topics"] == [t.lstrip("/") for t in topics.EXPERIMENT_TOPICS]
    # discovery on localhost unless the variable is already set: set it to its own value, defaulting to LOCALHOST
    (env,) = named(launch_actions, "SetEnvironmentVariable")
    name, sub = env.args
    assert name == "ROS_AUTOMATIC_DISCOVERY_RANGE"
    assert type(sub).__name__ == "EnvironmentVariable" and sub.args == (name,)
    assert sub.kwargs == {"default_value": "LOCALHOST"}
    # the environment is set before any node starts
    kinds = [type(a).__name__ for a in launch_actions]
    assert kinds.index("SetEnvironmentVariable") < kinds.index("Node")


def test_launch_file_runs_every_node_in_the_namespace_argument(launch_actions: list[Recorded]) -> None:
    """Stands for ``ros2 launch smc_control egr_benchmark.launch.py namespace:=bench1``: every node gets the
    namespace argument (an empty default: the root), and every parameter it is given is one the node declares."""
    from smc_control.controller_schema import controller_parameter_specs
    from smc_control.live import live_parameter_specs
    from smc_plant_sim.plant_schema import plant_parameter_specs
    from smc_plant_sim.reference_schema import reference_parameter_specs

    declared = {"plant": set(plant_parameter_specs("egr")[0]), "controller": set(controller_parameter_specs()[0]),
                "reference": set(reference_parameter_specs("egr_benchmark")[0]),
                "recorder": {"bag_path", "topics", "discovery_period_s", "queue_depth", "storage", "flush_period_s"},
                "live": set(live_parameter_specs())}
    defaults = {a.args[0]: a.kwargs["default_value"] for a in named(launch_actions, "DeclareLaunchArgument")}
    assert defaults["namespace"] == ""
    for node in named(launch_actions, "Node"):
        ns = node.kwargs["namespace"]
        assert type(ns).__name__ == "LaunchConfiguration" and ns.args == ("namespace",)
        assert set(node.kwargs["parameters"][0]) <= declared[node.kwargs["name"]], node.kwargs["name"]


def test_live_argument_starts_the_live_node_on_its_address(launch_actions: list[Recorded]) -> None:
    """Stands for ``ros2 launch smc_control egr_benchmark.launch.py live:=true live_port:=9000``: the live node
    starts only when ``live`` is true (``false`` by default, the only other choice), in the bench's namespace,
    listening on ``live_address``:``live_port`` (the live node's own defaults, the port typed as an integer), and
    its exit ends nothing (no exit handler: it is no part of the loop)."""
    from smc_control import live

    args = {a.args[0]: a.kwargs for a in named(launch_actions, "DeclareLaunchArgument")}
    assert args["live"]["default_value"] == "false" and args["live"]["choices"] == ["false", "true"]
    assert args["live_address"]["default_value"] == live.DEFAULT_ADDRESS
    assert args["live_port"]["default_value"] == str(live.DEFAULT_PORT)
    [node] = [n for n in named(launch_actions, "Node") if n.kwargs["name"] == "live"]
    assert (node.kwargs["package"], node.kwargs["executable"]) == ("smc_control", "live")
    condition = node.kwargs["condition"]
    assert type(condition).__name__ == "IfCondition" and condition.args[0].args == ("live",)
    params = node.kwargs["parameters"][0]
    assert params["address"].args == ("live_address",)
    port = params["port"]
    assert type(port).__name__ == "ParameterValue" and port.args[0].args == ("live_port",)
    assert port.kwargs == {"value_type": int}
    targets = {id(h.args[0].kwargs["target_action"]) for h in named(launch_actions, "RegisterEventHandler")}
    assert id(node) not in targets


def _ros2_launch(ros2: str, *args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """``ros2 launch smc_control egr_benchmark.launch.py ARGS`` with the venv as the only prefix and no project
    module on the path (``PYTHONPATH`` unset)."""
    return subprocess.run([ros2, "launch", "smc_control", LAUNCH_FILE.name, *args], cwd=cwd, env=_launch_env(),
                          capture_output=True, text=True, timeout=180)


def _launch_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "AMENT_PREFIX_PATH", "VIRTUAL_ENV")}
    env["AMENT_PREFIX_PATH"] = str(VENV)
    return env


@pytest.mark.skipif(not os.environ.get("SMC_ROS2_CLI"), reason="SMC_ROS2_CLI (a ROS 2 install's ros2) not set")
def test_the_real_ros2_launch_from_the_venv_prefix(tmp_path: Path, fresh_domain_id: int) -> None:
    """The real ``ros2 launch`` (``SMC_ROS2_CLI``): ``--show-args`` lists the accepted names, ``law:=nonsense`` is
    refused before any node starts and the launch exits non-zero, and a node that refuses its parameter at
    start-up (the recorder, given a bag folder that exists) ends the launch with a non-zero exit."""
    ros2 = os.environ["SMC_ROS2_CLI"]
    shown = _ros2_launch(ros2, "--show-args", cwd=tmp_path)
    assert shown.returncode == 0, shown.stdout + shown.stderr
    assert "Valid choices are: ['smc', 'twisting', 'super_twisting'" in shown.stdout, shown.stdout
    refused = _ros2_launch(ros2, "law:=nonsense", cwd=tmp_path)
    assert refused.returncode != 0 and "nonsense" in refused.stdout + refused.stderr
    assert "process started" not in refused.stdout + refused.stderr
    (tmp_path / "taken").mkdir()
    failed = _ros2_launch(ros2, f"bag_path:={tmp_path / 'taken'}", cwd=tmp_path)
    out = failed.stdout + failed.stderr
    assert failed.returncode != 0, out[-3000:]
    assert "node 'recorder' exited with code 2: the experiment stops" in out, out[-3000:]
    assert "exists already" in out, out[-3000:]  # refused for that reason, not another
    # the bench itself: running for a few seconds, then Ctrl-C (SIGINT to the launch): every node ends cleanly and
    # the bag holds the loop (the recorder's topics list reached it as launch_ros writes a list)
    from smc_control import bags

    bag = tmp_path / "bag"
    with reaped(subprocess.Popen([ros2, "launch", "smc_control", LAUNCH_FILE.name, f"bag_path:={bag}"],
                                 cwd=tmp_path, env=_launch_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                 text=True)) as proc:
        time.sleep(12.0)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out[-3000:]
    assert "Traceback" not in out and "process has died" not in out, out[-3000:]
    counts = {t: info.count for t, info in bags.list_topics(bag).items()}
    assert counts["/joint_states"] > 1000 and counts["/controller/commands"] > 1000, counts


if __name__ == "__main__":
    NAMES_FILE.write_text(json.dumps(expected_names(), indent=2) + "\n")
    print(f"wrote {NAMES_FILE}")
