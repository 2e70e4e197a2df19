"""The plant's safety parameters changed while running, proven by their effect in the bag (real processes).

One experiment (one process per node, EGR, super-twisting):

    t = 0.8 s  ``command_timeout_s`` 0.05 -> 0.02 s
    t = 1.5 s  the controller is stopped (SIGSTOP) for 0.3 s: the watchdog must trip at the first tick after the
               NEW timeout ran out, and the trip record must carry it
    t = 2.6 s  ``max_command_age_s`` 0.005 -> 0.0001 s (below the loop's round trip): the plant must refuse the
               commands as stale from then on, and the watchdog take over
    t = 3.4 s  ``max_command_age_s`` back to 0.005 s: commands are accepted again

Each change's time is read from the bag's ``/parameter_events``; every figure from ``/plant/diagnostics``.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from smc_control import bags
from smc_control.fault_plan import parse_fault
from smc_control.runtime import results
from smc_control.runtime.experiment import Experiment
from smc_control.runtime.spec import ExperimentSpec, unavailable_reason
from smc_msgs_py.layouts import DIAGNOSTIC_EVENTS

_UNAVAILABLE = unavailable_reason()
pytestmark = pytest.mark.skipif(bool(_UNAVAILABLE), reason=f"EGR scenario not available: {_UNAVAILABLE}")

NEW_TIMEOUT_S = 0.02


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory, module_domain_id: int) -> Iterator[dict[str, Any]]:
    tmp = tmp_path_factory.mktemp("safety_run_time")
    spec = ExperimentSpec(bag=tmp / "bag", run_dir=tmp / "run", duration_s=4.0, domain_id=module_domain_id,
                          start_delay_s=0.5, params={"plant": {"command_timeout_s": "0.05"}},
                          faults=(parse_fault("controller:stop:0.3@1.5"),))
    answers = {}
    with Experiment(spec) as exp:
        exp.wait_for_origin()
        exp.wait_until(0.8)
        answers["timeout"] = exp.set_parameters("plant", {"command_timeout_s": NEW_TIMEOUT_S})
        exp.wait_until(2.6)
        answers["age tight"] = exp.set_parameters("plant", {"max_command_age_s": 1.0e-4})
        exp.wait_until(3.4)
        answers["age back"] = exp.set_parameters("plant", {"max_command_age_s": 0.005})
        exp.wait_until(4.05)
    changes = [(t_ns, {str(p.name): p.value.double_value for p in msg.changed_parameters})
               for t_ns, msg in bags.read_messages(spec.bag, "/parameter_events")
               if str(msg.node).lstrip("/") == "plant" and msg.changed_parameters]
    diag = results.diagnostics(spec.bag)
    yield {"answers": answers, "changes": changes, "diag": diag,
           "stamp_ns": np.round(diag["stamp_s"][:, 0] * 1e9).astype(np.int64)}


def _when(run: dict[str, Any], name: str, value: float) -> int:
    times = [t for t, changed in run["changes"] if changed.get(name) == value]
    assert len(times) == 1, run["changes"]
    return int(times[0])


def test_each_change_was_accepted(run: dict[str, Any]) -> None:
    assert all(answer == [(True, "")] for answer in run["answers"].values()), run["answers"]


def test_a_watchdog_timeout_changed_while_running_is_the_one_that_trips(run: dict[str, Any]) -> None:
    diag, stamp_ns = run["diag"], run["stamp_ns"]
    t_change = _when(run, "command_timeout_s", NEW_TIMEOUT_S)
    trips = np.nonzero((diag["event"][:, 0] == DIAGNOSTIC_EVENTS["watchdog_tripped"]) & (stamp_ns > t_change))[0]
    assert trips.size >= 1, "no watchdog trip after the controller was stopped"
    i = int(trips[0])
    age_s = float(diag["command_age_s"][i, 0])
    print(f"tripped {age_s * 1e3:.2f} ms after the last command under a {NEW_TIMEOUT_S * 1e3:g} ms timeout")
    assert diag["command_timeout_s"][i, 0] == pytest.approx(NEW_TIMEOUT_S)
    # the first tick past the new timeout, far before the old 50 ms one
    assert NEW_TIMEOUT_S < age_s <= NEW_TIMEOUT_S + 0.005


def test_a_tighter_command_age_refuses_the_commands_and_the_watchdog_takes_over(run: dict[str, Any]) -> None:
    diag, stamp_ns = run["diag"], run["stamp_ns"]
    t_tight = _when(run, "max_command_age_s", 1.0e-4)
    t_back = _when(run, "max_command_age_s", 0.005)
    stale = diag["commands_stale"][:, 0]
    accepted = diag["commands_accepted"][:, 0]
    before = (stamp_ns > t_tight - int(0.5e9)) & (stamp_ns < t_tight)
    tight = (stamp_ns > t_tight + int(0.1e9)) & (stamp_ns < t_back)
    after = stamp_ns > t_back + int(0.2e9)

    def growth(counter: np.ndarray, window: np.ndarray) -> float:
        rows = np.nonzero(window)[0]
        return float(counter[rows[-1]] - counter[rows[0]])

    print(f"stale refusals: {growth(stale, before):.0f} in the 0.5 s before, {growth(stale, tight):.0f} under the "
          f"0.1 ms bound, accepted then {growth(accepted, tight):.0f}, {growth(accepted, after):.0f} after")
    # before: the commands read are accepted; under the bound: every command read is refused as stale (none
    # accepted) and the watchdog holds the safe input; after: accepted again
    assert growth(accepted, before) > 10 * growth(stale, before)
    assert growth(stale, tight) >= 50
    assert growth(accepted, tight) <= 1
    assert np.any(diag["watchdog_active"][tight, 0] == 1.0)
    assert growth(accepted, after) > 50
    assert diag["max_command_age_s"][np.nonzero(tight)[0][-1], 0] == pytest.approx(1.0e-4)
