"""Each ROS package says what a ROS tool needs to set a machine up for it: every dependency its code imports, by its
rosdep key (so ``rosdep install --from-paths ros2_ws/src`` resolves them), its license with the license text, and
its maintainer. package.xml is read with catkin_pkg, the parser rosdep and colcon use."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import yaml
from catkin_pkg.package import Package, parse_package
from test_core_boundaries import _imports

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("smc_msgs_py", "smc_plant_sim", "smc_control")
LOCAL_RULES = ROOT / "ros2_ws" / "rosdep.yaml"

ROSDEP_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "numba": "python3-numba",
    "matplotlib": "python3-matplotlib",
    "ruamel": "python3-ruamel.yaml",
    "rosbags": "python3-rosbags-pip",
    "mcap": "python3-mcap-pip",
    "optuna": "python3-optuna-pip",
    "distributed": "python3-distributed-pip",
    "foxglove": "python3-foxglove-sdk-pip",
}
"""A third-party Python module -> its rosdep key. A new import fails the test until it is here and in package.xml."""

ROSDISTRO_KEYS = {"python3-numpy", "python3-scipy", "python3-yaml", "python3-numba", "python3-matplotlib",
                  "python3-ruamel.yaml", "python3-rosbags-pip", "python3-pytest"}
"""The keys above that rosdistro's ``rosdep/python.yaml`` defines; each other one has its rule in
``ros2_ws/rosdep.yaml``."""

ROS_PACKAGES = {"rclpy", "std_msgs", "sensor_msgs", "rcl_interfaces", "diagnostic_msgs", "rosgraph_msgs",
                "builtin_interfaces", "lifecycle_msgs", "launch", "launch_ros", "ament_index_python"}
"""ROS packages the code may import: the module is the package, its name the rosdep key."""

NOT_IMPORTED = {
    "smc_msgs_py": {"rmw_fastrtps_cpp": "the RMW implementation smc_msgs_py/environment.py selects"},
    "smc_control": {"ros2launch": "`ros2 launch` runs the package's launch file"},
}
"""Dependencies no module imports, each with why the package needs it."""


def _package(name: str) -> Package:
    return parse_package(str(ROOT / name / "package.xml"))


def _imported(package: str) -> dict[str, list[str]]:
    """Each third-party top-level module the package's code (its modules and launch files) imports -> where."""
    files = [*(ROOT / package / package).rglob("*.py"), *(ROOT / package / "launch").glob("*.py")]
    found: dict[str, list[str]] = {}
    for f in files:
        for module in _imports(f) - set(sys.stdlib_module_names) - {"__future__", package}:
            found.setdefault(module, []).append(str(f.relative_to(ROOT)))
    return found


def _run_depends(pkg: Package) -> set[str]:
    return {d.name for d in (*pkg.exec_depends, *pkg.build_export_depends, *pkg.buildtool_export_depends)}


@pytest.mark.parametrize("package", PACKAGES)
def test_package_xml_lists_every_import_by_its_rosdep_key(package: str) -> None:
    listed = _run_depends(_package(package))
    wanted: dict[str, str] = {}
    unknown = []
    for module, where in sorted(_imported(package).items()):
        key = module if module in ROS_PACKAGES or module in PACKAGES else ROSDEP_KEYS.get(module)
        if key is None:
            unknown.append(f"{module} ({where[0]}): no rosdep key known; add it to ROSDEP_KEYS and package.xml")
        else:
            wanted[key] = f"{module} ({where[0]})"
    assert not unknown, "\n".join(unknown)
    missing = [f"{key}, for {why}" for key, why in sorted(wanted.items()) if key not in listed]
    assert not missing, f"{package}/package.xml lacks " + "; ".join(missing)
    unused = listed - set(wanted) - set(NOT_IMPORTED.get(package, {}))
    assert not unused, f"{package}/package.xml lists {sorted(unused)}, which no module imports"


def test_every_rosdep_key_is_known() -> None:
    """Each key a package.xml names is a ROS package, a key rosdistro defines, or one of the rules in
    ros2_ws/rosdep.yaml (pip rules, each used)."""
    rules = yaml.safe_load(LOCAL_RULES.read_text())
    used = set()
    for name in PACKAGES:
        pkg = _package(name)
        used |= _run_depends(pkg) | {d.name for d in pkg.test_depends}
    ros = ROS_PACKAGES | set(PACKAGES) | {k for deps in NOT_IMPORTED.values() for k in deps}
    unknown = used - ros - ROSDISTRO_KEYS - set(rules)
    assert not unknown, f"no rosdep rule for {sorted(unknown)}: add one to {LOCAL_RULES.relative_to(ROOT)}"
    assert set(rules) <= used, f"{LOCAL_RULES.name}: rules {sorted(set(rules) - used)} no package uses"
    assert not set(rules) & ROSDISTRO_KEYS, "a rule rosdistro already has"
    for key, rule in rules.items():
        assert key.startswith("python3-") and key.endswith("-pip"), key
        assert rule == {"*": {"pip": {"packages": [key.removeprefix("python3-").removesuffix("-pip")]}}}, key


@pytest.mark.parametrize("package", PACKAGES)
def test_license_file_matches_package_xml(package: str) -> None:
    (license_,) = _package(package).licenses
    assert license_ == "Apache-2.0" and license_.file == "LICENSE"
    text = (ROOT / package / license_.file).read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text
    assert "TERMS AND CONDITIONS FOR USE, REPRODUCTION, AND DISTRIBUTION" in text
    assert text == (ROOT / "LICENSE").read_text()


@pytest.mark.parametrize("package", PACKAGES)
def test_maintainer_address_is_real_or_says_it_is_a_placeholder(package: str) -> None:
    (maintainer,) = _package(package).maintainers
    assert maintainer.email
    if maintainer.email.endswith((".invalid", ".example", ".test")):
        text = (ROOT / package / "package.xml").read_text()
        line = next(i for i, t in enumerate(text.splitlines()) if maintainer.email in t)
        comment = text.splitlines()[line - 1]
        assert comment.strip().startswith("<!--") and "placeholder" in comment, (
            f"{package}: {maintainer.email} is not a real address; the line before it must say it is a placeholder")
