"""Under NUMBA_DISABLE_JIT=1 the example pair runs as plain Python, to the same numbers as compiled."""

from __future__ import annotations

import json
import os
import subprocess
import sys


def _rms(env: dict[str, str]) -> float:
    out = subprocess.run([sys.executable, "-m", "smc_control.cli", "sim", "--plant", "dc_motor", "--law",
                          "terminal_smc", "--trajectory", "step", "--duration", "1", "--json"],
                         env=env, capture_output=True, text=True, check=True).stdout
    return float(json.loads(out)["rms_error_rad"])


def test_the_pair_runs_as_plain_python_to_the_compiled_numbers() -> None:
    compiled = _rms(dict(os.environ))
    plain = _rms(dict(os.environ, NUMBA_DISABLE_JIT="1"))
    assert abs(plain - compiled) <= 1e-12 * compiled
