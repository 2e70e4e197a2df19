"""The nodes' pre-roll (``smc run --start-delay``) is the offline simulator's ``pre_roll_s`` (``smc sim --pre-roll``).

Issue 12, fourth round: through the nodes (``smc report --ros``, lockstep, the default 1 s start delay) PBSMC's
narrow layer lost SEA Case 2 (416 mrad against 0.32 offline) and every SEA Case 1 run used 13 to 19 % more
energy. The lockstep loop adds no period of delay (the command answering sample k acts from tick k, as offline);
what differs is the second before the origin, where the law runs on the first reference held. One short lockstep
run with a start delay, read back from its bag, is the offline loop with the same pre-roll sample for sample, and
differs from the run without it; the report's ROS runs start without a pre-roll.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from smc_control import bags, simulator
from smc_control.commands.report import ros_command
from smc_control.runtime.experiment import Experiment
from smc_control.runtime.spec import LOCKSTEP_START_NS, ExperimentSpec, unavailable_reason
from smc_msgs_py import topics

DURATION_S = 0.4
PRE_ROLL_S = 0.3
SEA = {"param_set": "case2", "theta_l0_rad": 0.2}
PBSMC = {"phi_l_rad": 0.05}

_SPEC = ExperimentSpec(plant="sea", law="pbsmc", trajectory="sea_case2", lockstep=True)
_UNAVAILABLE = unavailable_reason(_SPEC)


def _scenario(pre_roll_s: float, duration_s: float = DURATION_S) -> simulator.Scenario:
    return simulator.Scenario(plant="sea", law="pbsmc", trajectory="sea_case2", duration_s=duration_s,
                              plant_params=SEA, law_params=PBSMC, pre_roll_s=pre_roll_s)


def test_pre_roll_settles_on_the_first_reference() -> None:
    """The EGR valve starts closed, the benchmark at 33 mrad: 0.2 s of pre-roll bring it there before t = 0 (the
    objects' loop), and the hold then ends where the run without pre-roll (the compiled loop) ends it."""
    egr = simulator.Scenario(plant="egr", law="super_twisting", trajectory="egr_benchmark", duration_s=0.3)
    plain = simulator.run(egr)
    rolled = simulator.run(simulator.Scenario(**{**egr.__dict__, "pre_roll_s": 0.2}))
    assert rolled.t_s[0] == 0.0 and len(rolled.t_s) == len(plain.t_s)
    e_plain, e_rolled = (abs(r.position[0, 0] - r.reference[0, 0]) for r in (plain, rolled))
    assert e_plain > 0.03 and e_rolled < 3.0e-3, (e_plain, e_rolled)  # the 1.8 mrad of a hold (docs/sensor.md)
    assert abs(rolled.position[-1, 0] - plain.position[-1, 0]) < 1.0e-6


def test_pre_roll_is_refused_when_negative() -> None:
    with pytest.raises(ValueError, match="pre_roll_s"):
        simulator.run(_scenario(-0.1))


def test_report_ros_runs_start_without_pre_roll() -> None:
    cmd = ros_command(_scenario(0.0), Path("bag"))
    assert cmd[cmd.index("--start-delay") + 1] == "0"
    assert "--lockstep" in cmd


@pytest.mark.skipif(bool(_UNAVAILABLE), reason=f"SEA scenario not available: {_UNAVAILABLE}")
def test_lockstep_start_delay_is_the_offline_pre_roll(tmp_path: Path, fresh_domain_id: int) -> None:
    """Real processes: the bag of ``smc run --lockstep --start-delay 0.3`` (PBSMC, narrow layer, SEA Case 2) is
    ``simulator.run(pre_roll_s=0.3)``, sample for sample from the origin on, and not the run without pre-roll."""
    bag = tmp_path / "bag"
    spec = ExperimentSpec(plant="sea", law="pbsmc", trajectory="sea_case2", duration_s=DURATION_S, bag=bag,
                          lockstep=True, start_delay_s=PRE_ROLL_S, composed=True, domain_id=fresh_domain_id,
                          params={"plant": dict(SEA), "controller": {"pbsmc.phi_l_rad": 0.05}})
    with Experiment(spec) as exp:
        exp.wait_for_origin()
        exp.wait_until(DURATION_S + 0.05)
        exp.finish()
    js = bags.read_topic(bag, topics.JOINT_STATES)
    assert isinstance(js, bags.JointStateSeries)
    origin = LOCKSTEP_START_NS + round(PRE_ROLL_S * 1e9)
    k0 = int(np.searchsorted(js.t_stamp_ns, origin))
    assert js.t_stamp_ns[k0] == origin and k0 == round(PRE_ROLL_S * 1e3)
    off = simulator.run(_scenario(PRE_ROLL_S))
    n = len(off.t_s)
    ros = js.position[k0:k0 + n]
    assert len(ros) == n
    assert np.max(np.abs(ros[:, 0] - off.position[:, 0])) < 1e-9
    plain = simulator.run(_scenario(0.0))
    assert np.max(np.abs(ros[:, 0] - plain.position[:, 0])) > 1e-6  # the pre-roll changes the run
