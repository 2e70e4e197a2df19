"""Bad plugins against the real commands and nodes: one figure each (a benchmark, it asserts nothing).

    .venv/bin/python bench/plugin_faults.py [--domain-id N] [--out DIR]

A throwaway plugin package is written to a temporary folder (a module and a ``.dist-info`` with its entry points)
and put on ``PYTHONPATH``, so that every process the commands start finds it, as an installed package. Cases:

1. each bad plugin (an import error, a unit that cannot be read, a number without its range, a kernel numba cannot
   compile, a law kernel returning five values, a name clashing with the built-in ``egr``) through ``smc sim``
   and ``smc run``: the exit code and the number of stderr lines (a refusal is exit 2 and one line; the clash is
   left out in one line and the built-in runs);
2. a plugin law whose kernel gives NaN once the reference steps up (``smc run --plant egr --law nan_after``
   through the nodes): the plant's watchdog trips (``smc run``'s summary) and the controller's
   ``steps:non_finite_command`` count (its log, rate-limited: the count at its last report).

Prints ``| case | what happened | figure |`` rows and the machine's load average.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

SMC = [sys.executable, "-m", "smc_control.cli"]

PLUGIN = '''
from dataclasses import dataclass
import math
from numba import njit
from smc_msgs_py.schema import ParamSet, param
from smc_control.laws.kernel_law import OWN_PARAMS, KernelLaw, estimate, finish, model
from smc_plant_sim.plants.egr import EgrParams


@dataclass(frozen=True)
class PdParams(ParamSet):
    kp: float = param(2500.0, lo=0.0, hi=1e7, unit="1/s^2", doc="stiffness")
    kd: float = param(100.0, lo=0.0, hi=1e5, unit="1/s", doc="damping")


@njit
def nan_after_step(st, p, q, r0, r1, r2, dt):
    e, de, dde, z0, z1 = estimate(st, p, q, r0, r1, r2, dt)
    f, g = model(p, z0, z1)
    cmd, sat = finish(st, p, (-f + r2 - p[OWN_PARAMS] * e - p[OWN_PARAMS + 1] * de) / g, dt)
    return (math.nan if r0 > 0.3 else cmd), e, de, sat, 0.0, 0.0


class NanAfter(KernelLaw):
    name = "nan_after"
    params_type = PdParams
    kernel = staticmethod(nan_after_step)

    def gains(self):
        return self.params.kp, self.params.kd


@dataclass(frozen=True)
class VoltParams(PdParams):
    supply: float = param(12.0, lo=0.0, hi=50.0, unit="volts", doc="a unit that cannot be read")


class BadUnit(NanAfter):
    name = "bad_unit"
    params_type = VoltParams


@dataclass(frozen=True)
class OpenParams(PdParams):
    limit: float = param(1.0, lo=0.0, unit="1", doc="no upper bound")


class OpenRange(NanAfter):
    name = "open_range"
    params_type = OpenParams


def helper(x):
    return x


@njit
def uncompilable(st, p, q, r0, r1, r2, dt):
    return helper(q), 0.0, 0.0, False, 0.0, 0.0


class Uncompilable(NanAfter):
    name = "uncompilable"
    kernel = staticmethod(uncompilable)


@njit
def five(st, p, q, r0, r1, r2, dt):
    return 0.0, 0.0, 0.0, False, 0.0


class Five(NanAfter):
    name = "five_values"
    kernel = staticmethod(five)
'''

ENTRIES = {
    "smc.laws": ["nan_after = throwaway_bench:NanAfter", "bad_unit = throwaway_bench:BadUnit",
                 "open_range = throwaway_bench:OpenRange", "uncompilable = throwaway_bench:Uncompilable",
                 "five_values = throwaway_bench:Five", "import_error = throwaway_missing_module:Nothing"],
}
CLASH = {"smc.plants": ["egr = throwaway_bench:NanAfter"]}


def install(root: Path, entries: dict[str, list[str]]) -> None:
    """The plugin module and a dist-info naming ``entries`` in ``root``."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "throwaway_bench.py").write_text(PLUGIN)
    info = root / "throwaway_bench-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: throwaway-bench\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("".join(f"[{g}]\n" + "\n".join(v) + "\n" for g, v in entries.items()))


def _env(root: Path) -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")]),
                ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")


def case_bad_plugins(domain: int, out: Path) -> list[tuple[str, str, str]]:
    """Bad plugins through ``smc sim`` and ``smc run``, a plugin clashing with a built-in, and a plugin law's NaN
    through the nodes; rows ``(case, what happened, figure)``, the runs under ``out``."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "bad"
        install(root, ENTRIES)
        install(Path(tmp) / "clash", CLASH)
        out.mkdir(parents=True, exist_ok=True)
        env = _env(root)
        rows: list[tuple[str, str, str]] = []
        for law in ("import_error", "bad_unit", "open_range", "uncompilable", "five_values"):
            for verb, extra in (("sim", ["--duration", "0.1"]),
                                ("run", ["--duration", "0.5", "--bag", str(out / f"bad_{law}"),
                                         "--domain-id", str(domain)])):
                done = subprocess.run([*SMC, verb, "--plant", "egr", "--law", law, *extra], env=env,
                                      capture_output=True, text=True, timeout=300, check=False)
                err = done.stderr.strip().splitlines()
                rows.append((f"`smc {verb} --law {law}`", err[-1] if err else "",
                             f"exit {done.returncode}, {len(err)} stderr line(s)"))
        done = subprocess.run([*SMC, "sim", "--plant", "egr", "--duration", "0.1", "--json"],
                              env=_env(Path(tmp) / "clash"), capture_output=True, text=True, timeout=300, check=False)
        err = done.stderr.strip().splitlines()
        rows.append(("a plugin named `egr`, `smc sim --plant egr`", err[0] if err else "",
                     f"exit {done.returncode}, plant {json.loads(done.stdout)['plant'] if done.stdout else '?'}"))
        bag = out / "nan_after"
        done = subprocess.run([*SMC, "run", "--plant", "egr", "--law", "nan_after", "--trajectory", "step",
                               "--duration", "2", "--bag", str(bag), "--domain-id", str(domain)],
                              env=env, capture_output=True, text=True, timeout=300, check=False)
        plant_line = next((ln for ln in done.stdout.splitlines() if ln.startswith("plant:")), "")
        trips = re.search(r"watchdog trips (\d+)", plant_line)
        log = (bag.parent / f"{bag.name}_run" / "logs" / "bench.log").read_text(errors="replace")
        pattern = r"steps:non_finite_command \(\d+ since the last report, (\d+) in all"
        counted = [int(n) for n in re.findall(pattern, log)]
        rows.append(("a plugin law's NaN after the step at 0.5 s, through the nodes (2 s)",
                     f"exit {done.returncode}; {plant_line[:150]}",
                     f"watchdog trips {trips.group(1) if trips else '?'}; controller's steps:non_finite_command "
                     f"logged {max(counted) if counted else 0} in all"))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "141")))
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    print(f"load average before: {os.getloadavg()}")
    out = args.out or Path(tempfile.mkdtemp(prefix="plugin_faults_"))
    rows = case_bad_plugins(args.domain_id, out)
    print("| case | what happened | figure |\n|---|---|---|")
    for row in rows:
        print("| " + " | ".join(x.replace("|", "/") for x in row) + " |")
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
