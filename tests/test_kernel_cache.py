"""numba's cache follows the kernels' sources: an edit of any file that uses numba moves the cache to a new folder.

numba checks a cached kernel only against its own file, while the closed loop compiles in the plants' and laws'
kernels of other files; without this, an edited plant step could keep running as its old machine code inside the
cached loop (:mod:`smc_plant_sim.kernel_cache`).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from smc_plant_sim import kernel_cache


@pytest.fixture
def fake_packages(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    for name, text in (("pkg_a", "import numba\n"), ("pkg_b", "x = 1\n")):
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text("")
        (tmp_path / name / "mod.py").write_text(text)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(kernel_cache, "PACKAGES", ("pkg_a", "pkg_b"))
    return tmp_path


def test_the_stamp_moves_with_a_numba_source_and_only_with_one(fake_packages: Path) -> None:
    before = kernel_cache.source_stamp()
    (fake_packages / "pkg_b" / "mod.py").write_text("x = 2\n")  # no numba in it: the kernels are the same
    assert kernel_cache.source_stamp() == before
    (fake_packages / "pkg_a" / "mod.py").write_text("import numba\n# an edited kernel\n")
    assert kernel_cache.source_stamp() != before


def test_apply_nests_once_and_children_keep_the_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import numba

    monkeypatch.setattr(numba.config, "CACHE_DIR", numba.config.CACHE_DIR)  # apply() sets it: restored after
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    folder = kernel_cache.apply()
    assert folder == numba.config.CACHE_DIR
    assert Path(folder).parent == tmp_path / "cache" and Path(folder).name.startswith("src-")
    assert kernel_cache.apply() == folder  # again (a child inherits the applied folder): the same, not nested
    child = subprocess.run([sys.executable, "-c", "import smc_control, os; print(os.environ['NUMBA_CACHE_DIR'])"],
                           env=dict(os.environ), capture_output=True, text=True, check=True)
    assert child.stdout.strip() == folder


def test_the_project_kernels_are_in_the_stamp() -> None:
    import numba

    assert os.environ["NUMBA_CACHE_DIR"] == numba.config.CACHE_DIR
    assert Path(os.environ["NUMBA_CACHE_DIR"]).name == f"src-{kernel_cache.source_stamp()}"
