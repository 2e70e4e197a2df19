"""The colcon workspace builds the installed layout ``ros2 run`` / ``ros2 launch`` expect; the launch file is sound.

There is no ``launch`` / ``launch_ros`` on PyPI, so the launch file runs here against stand-ins that record what
it asks for; the names it uses are checked against the packages' real entry points and registries.
"""

from __future__ import annotations

import filecmp
import importlib
import importlib.metadata
import os
import py_compile
import runpy
import shutil
import subprocess
import sys
import types
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from smc_control.laws import LAWS
from smc_control.surfaces import SURFACES
from smc_plant_sim.registry import PLANTS, TRAJECTORIES

REPO = Path(__file__).resolve().parents[1]
VENV = Path(sys.executable).parent.parent
LAUNCH_FILE = REPO / "smc_control" / "launch" / "egr_benchmark.launch.py"
EXECUTABLES = {
    "smc_plant_sim": ("plant", "reference"),
    "smc_control": ("controller", "recorder", "smc"),
}
PACKAGES = ("smc_msgs_py", "smc_plant_sim", "smc_control")


# ---- launch file -----------------------------------------------------------------------------------------------


class Recorded:
    """Stand-in for a launch action or substitution: keeps its arguments."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.args = args
        self.kwargs = kwargs


def _stand_ins() -> dict[str, types.ModuleType]:
    mods = {name: types.ModuleType(name) for name in
            ("launch", "launch.actions", "launch.substitutions", "launch.event_handlers", "launch_ros",
             "launch_ros.actions")}
    kinds = {
        "launch": ["LaunchDescription"],
        "launch.actions": ["DeclareLaunchArgument", "SetEnvironmentVariable", "RegisterEventHandler", "Shutdown"],
        "launch.event_handlers": ["OnProcessExit"],
        "launch.substitutions": ["EnvironmentVariable", "LaunchConfiguration"],
        "launch_ros.actions": ["Node"],
    }
    for module, names in kinds.items():
        for name in names:
            setattr(mods[module], name, type(name, (Recorded,), {}))
    return mods


@pytest.fixture
def launch_actions(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[Recorded]]:
    for name, module in _stand_ins().items():
        monkeypatch.setitem(sys.modules, name, module)
    description = runpy.run_path(str(LAUNCH_FILE))["generate_launch_description"]()
    (actions,) = description.args
    yield actions


def _named(actions: list[Recorded], kind: str) -> list[Recorded]:
    return [a for a in actions if type(a).__name__ == kind]


def test_launch_file_compiles(tmp_path: Path) -> None:
    py_compile.compile(str(LAUNCH_FILE), cfile=str(tmp_path / "launch.pyc"), doraise=True)


def test_launch_file_names_existing_executables(launch_actions: list[Recorded]) -> None:
    nodes = _named(launch_actions, "Node")
    started = {(n.kwargs["package"], n.kwargs["executable"]) for n in nodes}
    assert started == {("smc_plant_sim", "plant"), ("smc_plant_sim", "reference"),
                       ("smc_control", "controller"), ("smc_control", "recorder")}
    for package, executable in started:
        scripts = {ep.name: ep for ep in importlib.metadata.distribution(package).entry_points
                   if ep.group == "console_scripts"}
        assert executable in scripts, f"{package} has no executable {executable}"
        module, _, func = scripts[executable].value.partition(":")
        assert callable(getattr(importlib.import_module(module), func))


def test_launch_file_configures_the_benchmark(launch_actions: list[Recorded]) -> None:
    params = {n.kwargs["executable"]: n.kwargs["parameters"][0] for n in _named(launch_actions, "Node")}
    defaults = {a.args[0]: a.kwargs["default_value"] for a in _named(launch_actions, "DeclareLaunchArgument")}

    def value(v: Any) -> Any:  # a LaunchConfiguration stands for its argument's default
        return defaults[v.args[0]] if type(v).__name__ == "LaunchConfiguration" else v

    assert set(defaults) == {"namespace", "plant", "law", "surface", "trajectory", "bag_path"}
    assert value(params["plant"]["plant"]) == "egr" and "egr" in PLANTS
    assert value(params["reference"]["trajectory"]) == "egr_benchmark" and "egr_benchmark" in TRAJECTORIES
    assert value(params["controller"]["law"]) == "super_twisting" and "super_twisting" in LAWS
    assert value(params["controller"]["surface"]) == "s2" and "s2" in SURFACES
    assert str(value(params["recorder"]["bag_path"])).startswith("runs/")
    # the recorder records the bench's own topics (relative: resolved in its namespace), not every topic
    from smc_msgs_py import topics

    assert params["recorder"]["topics"] == [t.lstrip("/") for t in topics.EXPERIMENT_TOPICS]
    # discovery on localhost unless the variable is already set: set it to its own value, defaulting to LOCALHOST
    (env,) = _named(launch_actions, "SetEnvironmentVariable")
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
    from smc_plant_sim.plant_schema import plant_parameter_specs
    from smc_plant_sim.reference_schema import reference_parameter_specs

    declared = {"plant": set(plant_parameter_specs("egr")[0]), "controller": set(controller_parameter_specs()[0]),
                "reference": set(reference_parameter_specs("egr_benchmark")[0]),
                "recorder": {"bag_path", "topics", "discovery_period_s", "queue_depth", "storage", "flush_period_s"}}
    defaults = {a.args[0]: a.kwargs["default_value"] for a in _named(launch_actions, "DeclareLaunchArgument")}
    assert defaults["namespace"] == ""
    for node in _named(launch_actions, "Node"):
        ns = node.kwargs["namespace"]
        assert type(ns).__name__ == "LaunchConfiguration" and ns.args == ("namespace",)
        assert set(node.kwargs["parameters"][0]) <= declared[node.kwargs["name"]], node.kwargs["name"]


def test_launch_file_stops_the_whole_experiment_when_any_node_exits(launch_actions: list[Recorded]) -> None:
    """Stands for ``ros2 launch smc_control egr_benchmark.launch.py law:=nonsense``: the controller exits 2 at
    start-up, and launch's on-exit handler of that node shuts the launch down (the other nodes get SIGINT, the
    recorder closes the bag). Every node has such a handler."""
    nodes = _named(launch_actions, "Node")
    handlers = [h.args[0] for h in _named(launch_actions, "RegisterEventHandler")]
    assert all(type(h).__name__ == "OnProcessExit" for h in handlers)
    watched = [h.kwargs["target_action"] for h in handlers]
    assert sorted(map(id, watched)) == sorted(map(id, nodes))
    for h in handlers:
        actions = h.kwargs["on_exit"]
        assert [type(a).__name__ for a in actions] == ["Shutdown"]
    # the handlers are registered in the description itself (active from the start)
    kinds = [type(a).__name__ for a in launch_actions]
    assert kinds.count("RegisterEventHandler") == len(nodes)


# ---- the venv is a ROS prefix ------------------------------------------------------------------------------------


def _data_files(pkg: str, monkeypatch: pytest.MonkeyPatch) -> list[tuple[str, list[str]]]:
    """The ``data_files`` of a package's setup.py (read by running it with ``setup`` captured)."""
    import setuptools

    seen: dict[str, Any] = {}
    monkeypatch.setattr(setuptools, "setup", lambda **kw: seen.update(kw))
    monkeypatch.chdir(REPO / pkg)
    runpy.run_path(str(REPO / pkg / "setup.py"))
    return list(seen["data_files"])


def test_the_venv_is_a_ros_prefix_for_ament_index_and_ros2_run(monkeypatch: pytest.MonkeyPatch,
                                                               fresh_domain_id: int) -> None:
    """Stands for ``AMENT_PREFIX_PATH=.venv ros2 pkg prefix <pkg>``, ``ros2 pkg executables`` and
    ``ros2 run smc_plant_sim plant``: ament_index_python finds every package in the venv (its resource index
    entry, ``share/<pkg>/package.xml``, every data file setup.py installs) and the executables in
    ``lib/<pkg>``; the plant started from there runs and stops on SIGINT. ``ros2 launch smc_control
    egr_benchmark.launch.py`` finds the file as ros2launch does: by ``os.walk`` of the share folder, which does not
    enter a linked folder (a linked ``share/smc_control/launch`` made it answer "file ... was not found")."""
    import signal

    for pkg in PACKAGES:
        walked = {str(Path(root, name).relative_to(VENV)) for root, _, names in os.walk(VENV / "share" / pkg)
                  for name in names}
        for folder, files in _data_files(pkg, monkeypatch):
            for f in files:
                assert (VENV / folder / Path(f).name).is_file(), (pkg, folder, f)
                if folder.startswith(f"share/{pkg}"):
                    assert f"{folder}/{Path(f).name}" in walked, (pkg, folder, f, sorted(walked))
    probe = ("import json, os\n"
             "from ament_index_python.packages import get_package_prefix, get_package_share_directory\n"
             f"pkgs = {list(PACKAGES)!r}\n"
             "print(json.dumps({p: [get_package_prefix(p), get_package_share_directory(p),\n"
             "    sorted(os.listdir(os.path.join(get_package_prefix(p), 'lib', p)))\n"
             "    if os.path.isdir(os.path.join(get_package_prefix(p), 'lib', p)) else []] for p in pkgs}))\n")
    env = dict(os.environ, AMENT_PREFIX_PATH=str(VENV))
    done = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=60,
                          check=True)
    import json

    found = json.loads(done.stdout)
    for pkg in PACKAGES:
        prefix, share, executables = found[pkg]
        assert Path(prefix) == VENV and Path(share) == VENV / "share" / pkg
        assert (Path(share) / "package.xml").is_file()
        assert set(executables) >= set(EXECUTABLES.get(pkg, ())), (pkg, executables)
    # `ros2 run smc_plant_sim plant` runs <prefix>/lib/smc_plant_sim/plant
    plant = VENV / "lib" / "smc_plant_sim" / "plant"
    assert os.access(plant, os.X_OK)
    proc = subprocess.Popen([str(plant)], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            if "plant egr at" in line:
                break
        else:
            pytest.fail("the plant never started")
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()


# ---- colcon build ----------------------------------------------------------------------------------------------


def _build_artifacts() -> set[str]:
    """Paths git reports (untracked or ignored) that a build could leave in the sources."""
    out = subprocess.run(["git", "status", "--porcelain", "--ignored", "--untracked-files=all"], cwd=REPO,
                         check=True, capture_output=True, text=True).stdout
    names = ("build/", "install/", "log/", ".egg-info/", ".egg-link")
    return {line[3:] for line in out.splitlines() if any(n in line[3:] for n in names)}


def _stat_tree(root: Path) -> dict[str, float]:
    return {str(p): p.stat().st_mtime for p in root.rglob("*")} if root.exists() else {}


@pytest.mark.skipif(shutil.which("colcon", path=str(VENV / "bin")) is None, reason="colcon not in the venv")
def test_colcon_build_installs_every_executable_and_the_launch_file(tmp_path: Path) -> None:
    egg_infos = {pkg: REPO / pkg / f"{pkg}.egg-info" for pkg in PACKAGES}
    before_eggs = {pkg: _stat_tree(p) for pkg, p in egg_infos.items()}
    before = _build_artifacts()
    env = dict(os.environ, AMENT_PREFIX_PATH=str(VENV), PATH=f"{VENV / 'bin'}:{os.environ.get('PATH', '')}")
    install = tmp_path / "install"
    done = subprocess.run(
        [str(VENV / "bin" / "colcon"), "--log-base", str(tmp_path / "log"), "build",
         "--base-paths", str(REPO / "ros2_ws" / "src"), "--build-base", str(tmp_path / "build"),
         "--install-base", str(install)],
        cwd=tmp_path, env=env, check=False, capture_output=True, text=True, timeout=300,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert all(f"Finished <<< {pkg}" in done.stdout for pkg in PACKAGES), done.stdout[-3000:]
    for pkg, exes in EXECUTABLES.items():
        for exe in exes:
            path = install / pkg / "lib" / pkg / exe
            assert path.is_file() and os.access(path, os.X_OK), f"{path} missing"
    for pkg in PACKAGES:
        assert (install / pkg / "share" / "ament_index" / "resource_index" / "packages" / pkg).is_file()
        assert (install / pkg / "share" / pkg / "package.xml").is_file()
    installed_launch = install / "smc_control" / "share" / "smc_control" / "launch" / LAUNCH_FILE.name
    assert filecmp.cmp(installed_launch, LAUNCH_FILE, shallow=False)
    # an installed executable starts, importing the installed copy (setup.bash puts it first on PYTHONPATH)
    smc = install / "smc_control" / "lib" / "smc_control" / "smc"
    probe = "import smc_control, sys; print(smc_control.__file__)"
    script = f'source "{install}/setup.bash" && "{smc}" --help && "{sys.executable}" -c "{probe}"'
    run = subprocess.run(["bash", "-c", script], env=env, check=False, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert "usage: smc COMMAND" in run.stdout
    assert run.stdout.strip().splitlines()[-1].startswith(str(install / "smc_control"))
    # the sources are as they were: nothing new next to them, the editable installs' egg-info untouched
    assert _build_artifacts() == before
    assert {pkg: _stat_tree(p) for pkg, p in egg_infos.items()} == before_eggs
