"""The repository stays clean under its own ruff and mypy configuration (pyproject.toml)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def _run(*cmd: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(list(cmd), cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_ruff_clean() -> None:
    out = _run(str(BIN / "ruff"), "check", ".", "--output-format", "concise")
    assert out.returncode == 0, out.stdout + out.stderr


def test_mypy_clean() -> None:
    out = _run(sys.executable, "-m", "mypy", "--no-error-summary")
    assert out.returncode == 0, out.stdout + out.stderr


def test_every_module_run_on_two_workers_is_a_ros_test_module() -> None:
    """``NOT_REAL_TIME`` (tests/conftest.py) names test modules that exist and start ROS processes: a renamed or
    mistyped name would send its module to the serial step unnoticed, or name a module that is not a ROS one."""
    from conftest import NOT_REAL_TIME, ROS_FIXTURES

    for name in sorted(NOT_REAL_TIME):
        path = ROOT / "tests" / f"{name}.py"
        assert path.is_file(), name
        assert any(f in path.read_text() for f in ROS_FIXTURES), name
