"""The colcon workspace builds the installed layout ``ros2 run`` / ``ros2 launch`` expect, and so does ``make venv``
(the launch file itself: ``tests/test_launch.py``)."""

from __future__ import annotations

import filecmp
import os
import runpy
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[1]
VENV = Path(sys.executable).parent.parent
LAUNCH_FILE = REPO / "smc_control" / "launch" / "egr_benchmark.launch.py"
EXECUTABLES = {
    "smc_plant_sim": ("plant", "reference"),
    "smc_control": ("controller", "recorder", "smc"),
}
PACKAGES = ("smc_msgs_py", "smc_plant_sim", "smc_control")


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
    for launch_file in (LAUNCH_FILE, LAUNCH_FILE.with_name("names.json")):  # the file and the names it reads
        installed = install / "smc_control" / "share" / "smc_control" / "launch" / launch_file.name
        assert filecmp.cmp(installed, launch_file, shallow=False), installed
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
