"""``output_limit`` proven by its effect in the bag, through a real controller process.

The controller's ``output_limit`` bounds every command it sends, in the law's unit, whatever the law: at start-up
(``constant`` at 12 V with the limit at 3 V sends 3 V), after a change while running (the commands recorded after
the change's parameter event follow the new bound), and across a law switch (super-twisting, whose commands reach
12 V on the EGR benchmark without a limit, then never exceeds the bound and reaches it: the bound is active, not
vacuous). The commands are read from the bag's ``/controller/commands``, the changes' times from its
``/parameter_events``.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from smc_control import bags
from smc_control.runtime.experiment import Experiment
from smc_control.runtime.spec import ExperimentSpec, unavailable_reason
from smc_msgs_py import topics

_UNAVAILABLE = unavailable_reason()
pytestmark = pytest.mark.skipif(bool(_UNAVAILABLE), reason=f"EGR scenario not available: {_UNAVAILABLE}")

IN_FLIGHT_NS = 20_000_000
"""Commands logged this close to a change may have been computed under the bound before it."""


@pytest.fixture(scope="module")
def limited_run(tmp_path_factory: pytest.TempPathFactory, module_domain_id: int) -> Iterator[dict[str, Any]]:
    tmp = tmp_path_factory.mktemp("output_limit")
    spec = ExperimentSpec(law="constant", bag=tmp / "bag", run_dir=tmp / "run", duration_s=4.0,
                          domain_id=module_domain_id, start_delay_s=0.5,
                          params={"controller": {"constant.u": "12.0", "output_limit": "3.0"}})
    answers: dict[str, Any] = {}
    with Experiment(spec) as exp:
        exp.wait_for_origin()
        exp.wait_until(1.0)
        answers["limit 5"] = exp.set_parameters("controller", {"output_limit": 5.0})
        exp.wait_until(2.0)
        answers["super_twisting"] = exp.set_parameters("controller", {"law": "super_twisting"})
        exp.wait_until(3.5)
        answers["limit read back"] = exp.get_parameters("controller", ["output_limit"])
    events = [(t_ns, {str(p.name): p.value for p in msg.changed_parameters})
              for t_ns, msg in bags.read_messages(spec.bag, "/parameter_events")
              if str(msg.node).lstrip("/") == "controller" and msg.changed_parameters]
    commands = bags.read_float_arrays(spec.bag, topics.CONTROLLER_COMMANDS)
    yield {"answers": answers, "events": events, "t_ns": commands.t_recv_ns, "u": commands.data[:, 0]}


def _change_ns(run: dict[str, Any], name: str) -> int:
    times = [t for t, changed in run["events"] if name in changed]
    assert len(times) == 1, run["events"]
    return int(times[0])


def test_every_change_was_accepted(limited_run: dict[str, Any]) -> None:
    answers = limited_run["answers"]
    assert answers["limit 5"] == [(True, "")]
    assert answers["super_twisting"] == [(True, "")]
    assert answers["limit read back"] == {"output_limit": 5.0}


def test_the_limit_set_at_start_up_bounds_the_constant_law(limited_run: dict[str, Any]) -> None:
    t, u = limited_run["t_ns"], limited_run["u"]
    before = u[t < _change_ns(limited_run, "output_limit") - IN_FLIGHT_NS]
    print(f"constant 12 V under a 3 V limit: {before.size} commands, {np.unique(before)} V")
    assert before.size > 200
    assert np.all(before == 3.0)


def test_a_limit_changed_while_running_bounds_every_later_command(limited_run: dict[str, Any]) -> None:
    t, u = limited_run["t_ns"], limited_run["u"]
    t5, t_law = _change_ns(limited_run, "output_limit"), _change_ns(limited_run, "law")
    assert t5 < t_law
    # never above the larger of the two bounds, even in flight; the new bound once the change is in force
    assert np.all(np.abs(u) <= 5.0)
    constant_5 = u[(t > t5 + IN_FLIGHT_NS) & (t < t_law - IN_FLIGHT_NS)]
    assert constant_5.size > 200
    assert np.all(constant_5 == 5.0)


def test_the_limit_holds_across_a_law_switch_and_is_reached(limited_run: dict[str, Any]) -> None:
    t, u = limited_run["t_ns"], limited_run["u"]
    st = u[t > _change_ns(limited_run, "law") + IN_FLIGHT_NS]
    print(f"super-twisting under a 5 V limit: {st.size} commands, {st.min():.3f} to {st.max():.3f} V, "
          f"{np.mean(np.abs(st) >= 5.0) * 100:.1f} % at the bound")
    assert st.size > 200
    assert np.all(np.abs(st) <= 5.0)
    assert np.any(np.abs(st) == 5.0)  # the benchmark's steps drive it to the bound
    assert not np.all(st == 5.0)  # and it is a feedback law, not the constant still
