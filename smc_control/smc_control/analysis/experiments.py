"""The seed papers' experiments, as scenarios, with what each paper reports about them.

Each :class:`~smc_control.analysis.claims.Experiment` is a set of runs (by legend label), the figures to draw
(the paper's figure they correspond to), the metrics to tabulate, and the paper's claims checked against this
project's result (:mod:`smc_control.analysis.claims`).

The laws run with their default gains (the readings of the papers' tables made in
``smc_control.laws``, see ``docs/laws.md``); the trajectories are the project's
(the EGR benchmark is a documented reconstruction of the paper's Figure 4).
"""

from __future__ import annotations

from typing import Any

from smc_control.analysis.claims import Cause, Claim, Experiment, FigureSpec, Group, Sweep
from smc_control.simulator import Scenario

__all__ = ["EGR_BENCHMARK", "EGR_ROBUSTNESS", "EXPERIMENTS", "SEA_CASE1", "SEA_CASE2", "SPHERICAL", "ST_RULE_C",
           "ST_RULE_GAINS"]

_TR = ("the paper does not define its time response: it is read here as the 5 % settling time and as the "
       "10-90 % rise time, on the reconstructed benchmark (docs/metrics.md)")
_RT = ("rise_time_s",)
_BENCH = "the benchmark trajectory is reconstructed (the paper's Figure 4 is not in the text)"


EGR_SENSOR = "bench"
"""The plant parameter set of every seed-001 run: the default valve read through the paper's test-bench sensor
(a 12-bit encoder, smc_plant_sim.sensor.BENCH_COUNTS_PER_REV; docs/sensor.md). The paper measured its chattering
through it; the ideal sensor is the cause run of the chattering claim."""


EGR_DIFF_LIPSCHITZ = {"s1": 2.0e5, "s2": 1.0e5}
"""Levant's differentiator constant L of the seed-001 runs, by surface, retuned for the bench encoder (the EGR
plant's default is 1e5, tuned on the ideal sensor). Swept from 5e4 to 1e6 on the benchmark through the 12-bit
encoder, nominal and with one period of delay (docs/sensor.md). On S1 the laws need dS1/dt only and hold best at
2e5 (higher L differentiates the counts more, lower lags the steps). On S2 a lower L lowers the hold error (by
0.3 mrad for super-twisting, 2 mrad for quasi-continuous at 7e4) but takes super-twisting's margin: at 7e4 one
period of delay (a reply that misses its period, as through the nodes) puts it in a 0.2 rad limit cycle, at 5e4
it is there without delay; 1e5 keeps it, so S2 stays at 1e5."""


_GAINS_001 = ("the gains are this project's (docs/laws.md): the paper's Table 2 has no units and its values do not "
              "run on this model as rad/s^n (super-twisting's phi = 15 limit-cycles), and the time response scales "
              "with them (the sweep)")
_ST_GAINS = ("super-twisting's gains follow the standard rule k1 = 1.5 C^(1/2), k2 = 1.1 C (the coefficients of the "
             "paper's Table 2) at this project's C = 6400 rad/s^3 (docs/laws.md; the paper's phi = 15 has no unit "
             "and limit-cycles here): along the rule no C gives both readings within 1.5 x, settling within 150 ms "
             "needs C >= 1e4, where the rise is 59 ms or less (the sweep)")
_ST_SWEEP = Sweep("C of super-twisting's standard rule (k1 = 1.5 C^(1/2), k2 = 1.1 C; C = 6400 rad/s^3 at 1)",
                  "super-twisting S2", ("k1", "k2"), (0.5, 1.0, 1.5, 2.0, 4.0), exponents=(0.5, 1.0))
SLOW_DIFF_LIPSCHITZ = 5.0e3
"""The cause run of the S1 chattering claims: Levant's differentiator 40 x slower than the report's 2e5 on S1
(the paper's Table 2 gives L = 260 for a differentiator of its own, in no stated unit)."""


def _SLOW_DIFF(run: str) -> Cause:  # noqa: N802 - reads as the constant it stands for
    return Cause(f"a slow differentiator (L = {SLOW_DIFF_LIPSCHITZ:g} instead of {EGR_DIFF_LIPSCHITZ['s1']:g})", run,
                 (("controller.diff_lipschitz", SLOW_DIFF_LIPSCHITZ),))


ST_RULE_C = 6400.0
"""C (rad/s^3, the bound of |d/dt| of the disturbance on dS2/dt) of the super-twisting gains of every seed-001
run: k1 = 1.5 C^(1/2) = 120, k2 = 1.1 C = 7040 (:func:`smc_control.gains.super_twisting_gains`, rule
``standard``). The paper's Table 2 lists the rule's coefficients (1.1, 1.5) and phi = 15 in no unit (by the rule
C = 100; as rad/s^n k1 = 15, k2 = 110 limit-cycle on this model: 1000 ms, 330 mrad). C = 6400 is this project's
first design of the law (docs/laws.md), made before any run was compared with the paper; the law's own defaults
(k1 = 300, k2 = 2e4) were tuned later against the seed's figures and are not the rule's. The claim's sweep varies C
along the rule (docs/results.md has the grid off the rule)."""
ST_RULE_GAINS = {"k1": round(1.5 * ST_RULE_C**0.5, 9), "k2": round(1.1 * ST_RULE_C, 9)}  # 120, 7040 exactly


def _egr(law: str, surface: str, **plant: float) -> Scenario:
    gains = ST_RULE_GAINS if law == "super_twisting" else {}
    return Scenario(plant="egr", law=law, trajectory="egr_benchmark",
                    config={"surface": surface, "diff_lipschitz": EGR_DIFF_LIPSCHITZ[surface]},
                    plant_params={"param_set": EGR_SENSOR, **plant}, law_params=dict(gains))


EGR_BENCHMARK = Experiment(
    key="egr_benchmark",
    seed="001",
    title="EGR actuator: the three 2-SMC algorithms on S1 and S2 (seed 001, Figures 5-7)",
    description="Twisting and quasi-continuous on S1 = e and S2 = de/dt + 100 e, super-twisting on S2 "
                "(relative degree 1 only), on the EGR benchmark trajectory, nominal plant (20 degC, no load), "
                "measured through the bench's 12-bit encoder (plant param_set bench).",
    groups=(
        Group(_egr("twisting", "s1"), ("twisting S1",), surface="s1"),
        Group(_egr("twisting", "s2"), ("twisting S2",), surface="s2"),
        Group(_egr("quasi_continuous", "s1"), ("quasi-continuous S1",), surface="s1"),
        Group(_egr("quasi_continuous", "s2"), ("quasi-continuous S2",), surface="s2"),
        Group(_egr("super_twisting", "s2"), ("super-twisting S2",), surface="s2"),
    ),
    metrics=("time_response_s", "rise_time_s", "chattering_rad", "hold_error_mean_rad", "command_chattering",
             "command_chattering_hz", "rms_error_rad", "overshoot_pct", "control_tv_per_s"),
    figures=(
        FigureSpec("fig5_twisting.png", ("twisting S1", "twisting S2"), "Twisting on S1 and S2", "Figure 5"),
        FigureSpec("fig6_quasi_continuous.png", ("quasi-continuous S1", "quasi-continuous S2"),
                   "Quasi-continuous on S1 and S2", "Figure 6"),
        FigureSpec("fig7_super_twisting.png", ("super-twisting S2",), "Super-twisting on S2", "Figure 7"),
    ),
    claims=(
        Claim("twisting on S1: time response", "300 ms", "value", "time_response_s", ("twisting S1",), 0.300,
              why=_TR + "; " + _GAINS_001, readings=_RT,
              sweep=Sweep("twisting gain scale (r1, r2 = 300, 150 rad/s^2 at 1)", "twisting S1", ("r1", "r2"),
                          (0.75, 1.0, 2.0))),
        Claim("twisting on S2: time response", "600 ms", "value", "time_response_s", ("twisting S2",), 0.600,
              why=_TR + "; " + _GAINS_001, readings=_RT,
              sweep=Sweep("twisting gain scale (r1, r2 = 2e4, 1e4 rad/s^3 at 1)", "twisting S2", ("r1", "r2"),
                          (0.25, 0.5, 1.0, 2.0))),
        Claim("quasi-continuous on S2: time response", "120 ms", "value", "time_response_s",
              ("quasi-continuous S2",), 0.120, why=_TR, readings=_RT),
        Claim("super-twisting on S2: time response", "100 ms", "value", "time_response_s", ("super-twisting S2",),
              0.100, why=_TR + "; " + _ST_GAINS, readings=_RT,
              sweep=_ST_SWEEP),
        Claim("super-twisting on S2: chattering", "about 5 mrad", "value", "chattering_rad", ("super-twisting S2",),
              0.005, factor=2.0, why="the runs read the valve through the bench's 12-bit encoder (1.534 mrad a count, "
              "docs/sensor.md): the chattering measured is mostly the encoder's counts; " + _BENCH,
              cause=Cause("the ideal sensor (param_set recommended), the run otherwise the same", "super-twisting S2",
                          (("plant.param_set", "recommended"),))),
        Claim("twisting on S1: chattering", "a level as high as 0.1 rad", "value", "chattering_rad", ("twisting S1",),
              0.1, factor=2.0, why="an observed level, compared as a level (within a factor 2); S1 needs dS1/dt "
              "from the differentiator: with the report's L = 2e5 the loop holds within a few counts, with a slow "
              "one it limit-cycles at the paper's level (the cause run)",
              cause=_SLOW_DIFF("twisting S1")),
        Claim("quasi-continuous on S1: chattering", "a level as high as 0.1 rad", "value", "chattering_rad",
              ("quasi-continuous S1",), 0.1, factor=2.0, why="as for twisting on S1",
              cause=_SLOW_DIFF("quasi-continuous S1")),
        Claim("S2 reduces the twisting's chattering", "drastically", "order", "chattering_rad",
              ("twisting S2", "twisting S1"), why="S1's chattering is the differentiator's (as for the S1 levels)",
              cause=_SLOW_DIFF("twisting S1")),
        Claim("S2 slows the twisting down", "300 -> 600 ms", "order", "time_response_s",
              ("twisting S1", "twisting S2"), why=_TR, readings=_RT),
        Claim("S2 improves quasi-continuous chattering", "improved", "order", "chattering_rad",
              ("quasi-continuous S2", "quasi-continuous S1"),
              why="S1's chattering is the differentiator's (as for the S1 levels)",
              cause=_SLOW_DIFF("quasi-continuous S1")),
        Claim("S2 improves quasi-continuous time response", "improved", "order", "time_response_s",
              ("quasi-continuous S2", "quasi-continuous S1"), why=_TR, readings=_RT),
        Claim("best on S2: super-twisting, then quasi-continuous, then twisting", "100 < 120 < 600 ms", "order",
              "time_response_s", ("super-twisting S2", "quasi-continuous S2", "twisting S2"),
              why=_TR + "; super-twisting's place depends on its rule's C (the sweep), twisting's rise on S2 on its "
              "gains (the twisting S2 sweep)", readings=_RT, sweep=_ST_SWEEP),
    ),
)

_ROB_VALUES = {"plant.brake_torque_nm": (0.0, 0.025, 0.0), "plant.temperature_c": (20.0, 20.0, 100.0)}
"""The paper's load is its hysteresis brake: a friction of 25 mN m (opposing the motion, holding at rest), the
plant's ``brake_torque_nm``, not a constant torque."""


def _rob_labels(name: str) -> tuple[str, str, str]:
    return (f"{name} nominal", f"{name} 25 mN m load", f"{name} 100 degC")


EGR_ROBUSTNESS = Experiment(
    key="egr_robustness",
    seed="001",
    title="EGR actuator: quasi-continuous and super-twisting under load and heat (seed 001, Figures 8-9)",
    description="Both laws on S2: nominal, with the paper's 25 mN m hysteresis brake (a friction that opposes the "
                "motion and holds at rest) and "
                "at 100 degC (winding resistance +31 %, magnet flux weaker). The laws' model is the nominal plant "
                "(20 degC, no load) in every run: they are not told the load or the temperature. Each law's three "
                "runs are one batch, read through the bench's 12-bit encoder.",
    groups=(
        Group(_egr("quasi_continuous", "s2"), _rob_labels("quasi-continuous"), _ROB_VALUES, surface="s2"),
        Group(_egr("super_twisting", "s2"), _rob_labels("super-twisting"), _ROB_VALUES, surface="s2"),
    ),
    metrics=("time_response_s", "rise_time_s", "chattering_rad", "hold_error_mean_rad", "hold_error_peak_rad",
             "command_chattering", "rms_error_rad", "overshoot_pct", "control_tv_per_s"),
    figures=(
        FigureSpec("fig8_quasi_continuous_robustness.png", _rob_labels("quasi-continuous"),
                   "Quasi-continuous on S2: nominal, load, 100 degC", "Figure 8"),
        FigureSpec("fig9_super_twisting_robustness.png", _rob_labels("super-twisting"),
                   "Super-twisting on S2: nominal, load, 100 degC", "Figure 9"),
    ),
    claims=tuple(
        Claim(f"{name}: {cond} leaves the tracking as it was", "no noticeable deflection", "ratio_below",
              "rms_error_rad", (f"{name} {cond}", f"{name} nominal"), 1.25, also=("hold_error_mean_rad",),
              why="judged on the RMS error and on the steady hold error (the RMS is the steps' transients', "
                  "the hold error shows a deflection that stays); a law whose gain does not cover the extra "
                  "torque or the weaker motor loses accuracy")
        for name in ("quasi-continuous", "super-twisting") for cond in ("25 mN m load", "100 degC")
    ),
)


SEA_X0_RAD = 0.2
"""x_r(0) of both SEA references (seed 002 eqs. 23 and 25): the load starts there, at rest."""
PBSMC_NARROW = {"phi_l_rad": 0.05}
"""Remark 1 of seed 002 asks for a tanh "infinitely close to sign". The default width (4.8 rad) makes PBSMC a
linear cascade; 0.05 rad is the narrowest of 4.8, 0.05, 0.02, 0.01, 0.005 rad that stays stable at 1 kHz with
the other widths at their defaults (docs/sea_and_spherical.md)."""


def _sea(law: str, case: str, trajectory: str, **plant: Any) -> Scenario:
    gains = PBSMC_NARROW if law == "pbsmc" else {}
    return Scenario(plant="sea", law=law, trajectory=trajectory, law_params=dict(gains),
                    plant_params={"param_set": case, "theta_l0_rad": SEA_X0_RAD, **plant})


_DE = {"plant.de_amplitude_rad_s2": (0.0, 10.0)}


def _sea_labels(name: str) -> tuple[str, str]:
    return (f"{name}", f"{name} with dE")


_SEA_LAWS = (("pbsmc", "PBSMC"), ("pid", "PID"), ("backstepping", "backstepping"))
_SEA_SURFACE = {"pbsmc": "s1", "pid": "s2", "backstepping": "s2"}
"""The sliding variable each SEA law reports: PBSMC its own s1 = e1 (rad), the others the shared S2 (rad/s)."""
_AFTER = "max |e| over the whole run: the load starts on the reference, x(0) = x_r(0) = 0.2 rad"
_PID_GAINS = "the PID gains are not in the paper; ours are a reading (docs/laws.md)"
_PID_SWEEP = ("kp", "ki", "kd", "kv")
_BS_SWEEP = ("c1", "c2", "c3", "c4")

SEA_CASE1 = Experiment(
    key="sea_case1",
    seed="002",
    title="SEA Case 1: passivity-based twisting against PID and backstepping, with and without dE (seed 002, "
          "Figures 2-3)",
    description="Table 1 parameters, reference x_r'' = 10 sin(pi t) - 5 x_r - 2 x_r', torque limit 50 N m; "
                "each law without and with the external disturbance dE = 10 sin(2 pi t) on the load "
                "acceleration (one batch per law: dE amplitude 0 and 10 rad/s^2).",
    groups=tuple(Group(_sea(law, "case1", "sea_case1", enable_de=True), _sea_labels(name), _DE,
                       surface=_SEA_SURFACE[law])
                 for law, name in _SEA_LAWS),
    metrics=("max_abs_error_rad", "max_abs_error_after_1s_rad", "rms_error_rad", "control_tv_per_s",
             "command_chattering", "control_energy"),
    figures=(
        FigureSpec("fig2_sea_case1.png", tuple(name for _, name in _SEA_LAWS),
                   "SEA Case 1 without external disturbance", "Figure 2"),
        FigureSpec("fig3_sea_case1_de.png", tuple(f"{name} with dE" for _, name in _SEA_LAWS),
                   "SEA Case 1 with dE = 10 sin(2 pi t)", "Figure 3"),
    ),
    claims=(
        Claim("PBSMC error within +-0.05 rad", "0.05 rad", "below", "max_abs_error_rad", ("PBSMC",), 0.05,
              why=_AFTER),
        Claim("PBSMC error with dE within +-0.07 rad", "0.07 rad", "below", "max_abs_error_rad",
              ("PBSMC with dE",), 0.07, why=_AFTER),
        Claim("PID error exceeds 0.2 rad", "> 0.2 rad", "above", "max_abs_error_rad", ("PID",), 0.2,
              why=_PID_GAINS, sweep=Sweep("PID gain scale", "PID", _PID_SWEEP)),
        Claim("PID error with dE exceeds 0.2 rad", "> 0.2 rad", "above", "max_abs_error_rad",
              ("PID with dE",), 0.2, why=_PID_GAINS, sweep=Sweep("PID gain scale", "PID with dE", _PID_SWEEP)),
        Claim("backstepping with dE: error above 0.08 rad", "> 0.08 rad", "above", "max_abs_error_rad",
              ("backstepping with dE",), 0.08, why="the backstepping gains are not in the paper",
              sweep=Sweep("backstepping gain scale", "backstepping with dE", _BS_SWEEP, (0.5, 0.75, 1.0, 1.5, 2.0))),
        Claim("PBSMC < backstepping < PID (without dE)", "ordering of Figure 2b", "order",
              "max_abs_error_rad", ("PBSMC", "backstepping", "PID"), why=_PID_GAINS,
              sweep=Sweep("PID gain scale", "PID", _PID_SWEEP)),
        Claim("PBSMC < backstepping < PID (with dE)", "ordering of Figure 3b", "order", "max_abs_error_rad",
              ("PBSMC with dE", "backstepping with dE", "PID with dE"), why=_PID_GAINS,
              sweep=Sweep("PID gain scale", "PID with dE", _PID_SWEEP)),
        Claim("PBSMC's command varies most", "fluctuates significantly", "order", "control_tv_per_s",
              ("PID", "PBSMC"), why="the paper puts its fluctuations down to the signum functions of eqs. (5) and "
              "(9); this project's law smooths the outer one with tanh (outer_switch, docs/laws.md), and with the "
              "literal sign (the cause run) the command varies most but, a relay at the 50 N m limit, no longer "
              "tracks (docs/results.md); " + _PID_GAINS, sweep=Sweep("PID gain scale", "PID", _PID_SWEEP),
              cause=Cause("the outer law's literal sign (outer_switch sign)", "PBSMC",
                          (("controller.pbsmc.outer_switch", "sign"),))),
    ),
)

SEA_CASE2 = Experiment(
    key="sea_case2",
    seed="002",
    title="SEA Case 2: the same laws on the second parameter set (seed 002, Figure 4)",
    description="Table 2 parameters (damped), reference x_r'' = 8 sin(2 pi t) - 5 x_r - 2 x_r', no dE.",
    groups=tuple(Group(_sea(law, "case2", "sea_case2"), (name,), surface=_SEA_SURFACE[law]) for law, name in _SEA_LAWS),
    metrics=("max_abs_error_rad", "max_abs_error_after_1s_rad", "rms_error_rad", "control_tv_per_s",
             "control_energy"),
    figures=(FigureSpec("fig4_sea_case2.png", tuple(name for _, name in _SEA_LAWS), "SEA Case 2", "Figure 4"),),
    claims=(
        Claim("PBSMC tracks best on Case 2", "smallest error", "order", "max_abs_error_rad",
              ("PBSMC", "backstepping"), why="the backstepping gains are not in the paper",
              sweep=Sweep("backstepping gain scale", "backstepping", _BS_SWEEP, (0.5, 0.75, 1.0, 1.5, 2.0))),
        Claim("PBSMC better than PID on Case 2", "smallest error", "order", "max_abs_error_rad",
              ("PBSMC", "PID"), why=_PID_GAINS, sweep=Sweep("PID gain scale", "PID", _PID_SWEEP)),
    ),
)

_NO_NUMBERS = "the paper gives no inertias, gains or reference: ours are documented choices (docs/sea_and_spherical.md)"

_SMC_SWEEP = Sweep("SMC switching gain K scale (K = 400 rad/s^2 at 1)", "SMC", ("gain",), (0.125, 0.25, 0.5, 1.0, 2.0))
_ADAPTIVE_SWEEP = Sweep("adaptive gain scale (k_s = 10 1/s, gamma = 50 at 1)", "adaptive SMC", ("k_s_per_s", "gamma"),
                        (0.125, 0.25, 0.5, 1.0, 2.0))
SMC_PAPER = {"switching": "sign"}
"""Seed 000's classical SMC: u = u_eq + K sgn(S) with a fixed K (eqs. 13, 16, 17), no boundary layer. The paper
gives neither K nor lambda: K is the law's default, lambda the shared lambda_per_s = 100 1/s."""

SPHERICAL = Experiment(
    key="spherical",
    seed="000",
    title="Spherical motor: adaptive (gain-scheduled) SMC against classical SMC (seed 000, Figures 3-5)",
    description="3-DOF spherical motor, step references on the three angles; the classical law as the paper writes "
                "it (equivalent control plus K sgn(S), fixed K, eqs. 13-17; lambda = 100 1/s) and the adaptive law "
                "of eqs. 31-48.",
    groups=(
        Group(Scenario(plant="spherical", law="adaptive_smc", trajectory="step"), ("adaptive SMC",), surface="s2"),
        Group(Scenario(plant="spherical", law="smc", trajectory="step", law_params=dict(SMC_PAPER)), ("SMC",),
              surface="s2"),
    ),
    metrics=("rise_time_s", "time_response_s", "overshoot_pct", "hold_error_mean_rad", "command_chattering",
             "rms_error_rad", "control_tv_per_s", "control_energy"),
    figures=(FigureSpec("fig3_spherical.png", ("adaptive SMC", "SMC"), "Adaptive SMC and SMC", "Figures 3-5"),),
    claims=(
        Claim("adaptive SMC rise time", "0.4 s", "value", "rise_time_s", ("adaptive SMC",), 0.4, why=_NO_NUMBERS,
              sweep=_ADAPTIVE_SWEEP),
        Claim("SMC rise time", "0.6 s", "value", "rise_time_s", ("SMC",), 0.6, why=_NO_NUMBERS, sweep=_SMC_SWEEP),
        Claim("adaptive SMC overshoot", "1.3 %", "value", "overshoot_pct", ("adaptive SMC",), 1.3, factor=2.0,
              why=_NO_NUMBERS),
        Claim("SMC overshoot", "4.9 %", "value", "overshoot_pct", ("SMC",), 4.9, factor=2.0,
              why=_NO_NUMBERS + "; the overshoot is the sgn relay's at the 1 N m torque limit (the cause run: a limit "
                                "that does not bind)", sweep=_SMC_SWEEP,
              cause=Cause("a torque limit that does not bind (10 N m instead of 1)", "SMC",
                          (("plant.torque_limit_nm", 10.0),))),
        Claim("adaptive rises faster", "0.4 < 0.6 s", "order", "rise_time_s", ("adaptive SMC", "SMC"),
              why=_NO_NUMBERS, sweep=_SMC_SWEEP),
        Claim("adaptive overshoots less", "1.3 < 4.9 %", "order", "overshoot_pct", ("adaptive SMC", "SMC"),
              why=_NO_NUMBERS, sweep=_SMC_SWEEP),
        Claim("adaptive chatters less (total variation of the torque)", "less chattering", "order",
              "control_tv_per_s", ("adaptive SMC", "SMC"), why=_NO_NUMBERS, sweep=_SMC_SWEEP),
        Claim("adaptive chatters less (command chattering in the holds)", "less chattering", "order",
              "command_chattering", ("adaptive SMC", "SMC"), why=_NO_NUMBERS, sweep=_SMC_SWEEP),
        Claim("adaptive uses less energy", "less energy", "order", "control_energy", ("adaptive SMC", "SMC"),
              why=_NO_NUMBERS, sweep=_SMC_SWEEP),
    ),
)

EXPERIMENTS: tuple[Experiment, ...] = (EGR_BENCHMARK, EGR_ROBUSTNESS, SEA_CASE1, SEA_CASE2, SPHERICAL)
"""Every seed experiment, in the report's order (seed 001, 002, 000)."""

