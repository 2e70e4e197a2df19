"""The numerical core never imports rclpy or message packages; dependencies point one way."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CORE_DIRS = [
    ROOT / "smc_msgs_py" / "smc_msgs_py",
    ROOT / "smc_plant_sim" / "smc_plant_sim",
    ROOT / "smc_control" / "smc_control",
]
# Modules allowed to talk to ROS: the node adapters, the runtime tools, the commands, the ROS-facing vocabulary.
ADAPTER_PARTS = {"nodes", "runtime", "commands"}
ADAPTER_FILES = {"conversions.py", "preview.py", "wire.py", "ros_params.py", "node_util.py", "spinning.py",
                 "rclpy_private.py", "qos.py", "diagnostics.py", "launch"}
ROS_MODULES = ("rclpy", "sensor_msgs", "std_msgs", "rcl_interfaces", "rosgraph_msgs", "builtin_interfaces",
               "diagnostic_msgs")
# Package layering: smc_msgs_py <- smc_plant_sim <- smc_control.
LAYER = {"smc_msgs_py": 0, "smc_plant_sim": 1, "smc_control": 2}


def _core_files() -> list[Path]:
    out = []
    for d in CORE_DIRS:
        for f in d.rglob("*.py"):
            rel = f.relative_to(d)
            if ADAPTER_PARTS & set(rel.parts[:-1]) or f.name in ADAPTER_FILES:
                continue
            out.append(f)
    return out


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("path", _core_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_core_module_imports_no_ros(path: Path) -> None:
    bad = _imports(path) & set(ROS_MODULES)
    assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_dependencies_point_one_way() -> None:
    for d in CORE_DIRS:
        own = d.name
        for f in d.rglob("*.py"):
            for name in _imports(f) & set(LAYER):
                assert LAYER[name] <= LAYER[own], f"{f.relative_to(ROOT)} ({own}) imports {name}"


def test_simulator_runs_without_loading_rclpy() -> None:
    code = (
        "import sys\n"
        "from smc_control.simulator import Scenario, run\n"
        "r = run(Scenario(duration_s=0.05))\n"
        "assert 'rclpy' not in sys.modules, 'rclpy was imported'\n"
        "print(r.t_s.size)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "51"


# Folders inside a package, lowest first: a module may import its own folder and those before it, never one after.
# Siblings above the core (rank 0) do not import each other: runtime, analysis and the nodes are independent.
FOLDER_RANKS = {
    "smc_plant_sim": {"": 0, "plants": 0, "kernels": 0, "nodes": 1},
    "smc_control": {"": 0, "laws": 0, "study": 0, "analysis": 1, "runtime": 1, "nodes": 1, "commands": 2},
}
MODULE_FOLDER = {"cli.py": "commands"}  # the entry point sits with the commands it dispatches to


def _folder(package: str, rel: Path) -> str:
    return MODULE_FOLDER.get(str(rel), rel.parts[0] if len(rel.parts) > 1 else "")


def _project_imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
    return out


@pytest.mark.parametrize("package", sorted(FOLDER_RANKS))
def test_no_import_points_back_up_between_folders(package: str) -> None:
    ranks = FOLDER_RANKS[package]
    root = ROOT / package / package
    folders = {p.name for p in root.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert folders <= set(ranks), f"{package}: folders {sorted(folders - set(ranks))} have no rank"
    bad = []
    for f in root.rglob("*.py"):
        rel = f.relative_to(root)
        own = _folder(package, rel)
        for name in _project_imports(f):
            parts = name.split(".")
            if parts[0] != package or len(parts) < 2:
                continue
            target = parts[1] if parts[1] in folders else ""
            if target == own:
                continue
            if ranks[target] > ranks[own] or (ranks[target] == ranks[own] > 0):
                bad.append(f"{rel} ({own or 'top'}) imports {name} ({target or 'top'})")
    assert not bad, "\n".join(sorted(set(bad)))


def test_every_project_exception_derives_from_the_one_root() -> None:
    from smc_msgs_py.errors import SmcError

    found = []
    for d in CORE_DIRS:
        for f in d.rglob("*.py"):
            for node in ast.parse(f.read_text()).body:
                if isinstance(node, ast.ClassDef) and node.name.endswith("Error"):
                    rel = f.relative_to(d.parent)
                    module = ".".join(rel.with_suffix("").parts)
                    found.append((module, node.name))
    import importlib

    assert len(found) >= 15
    strays = [f"{m}.{n}" for m, n in found if not issubclass(getattr(importlib.import_module(m), n), SmcError)]
    assert not strays, f"not derived from smc_msgs_py.errors.SmcError: {strays}"
