"""The seed papers' experiments, as scenarios, with what each paper reports about them.

Each :class:`~smc_control.analysis.claims.Experiment` is a set of runs (by legend label), the figures to draw
(the paper's figure they correspond to), the metrics to tabulate, and the paper's claims, judged by the report's
rule (:mod:`smc_control.analysis.rule`, written out in ``docs/results.md``). Every value a run uses is declared
here with where it comes from (:class:`~smc_control.analysis.claims.Value`): the paper's own (clause 3.1), a
documented substitute for a paper's value that does not run on this model, with the run that shows it (3.2), or
the project's design value for one the paper does not give, with its sweep (3.3). The trajectories are the
project's (the EGR benchmark is a documented reconstruction of the paper's Figure 4).
"""

from __future__ import annotations

import math
from typing import Any

from smc_control.analysis.claims import Cause, Claim, Experiment, FigureSpec, Group, Sweep, Value
from smc_control.analysis.rule import HOLD_METRICS, SENSOR_COUNTS, TERMS
from smc_control.simulator import Scenario
from smc_plant_sim.plants.egr import EGR_PARAM_SETS, EgrNominalModel

__all__ = ["EGR_BENCHMARK", "EGR_ROBUSTNESS", "EXPERIMENTS", "LAYER_GRID", "PBSMC_LAYER", "SEA_CASE1", "SEA_CASE2",
           "SPHERICAL", "ST_RULE_C", "ST_RULE_GAINS", "TABLE2_SCALE"]


# -- seed 001: the values --------------------------------------------------------------------------------------

EGR_SENSOR = "bench"
"""The plant parameter set of every seed-001 run: the default valve read through a 12-bit encoder (4096 counts a
revolution, smc_plant_sim.sensor.BENCH_COUNTS_PER_REV; docs/sensor.md). The paper says only "high resolution
encoder": the resolution is a value it does not give (clause 3.3), swept under every claim on the holds."""

PAPER_MODEL_GAIN = float(EgrNominalModel(EGR_PARAM_SETS["table1_literal"]).gain)
"""The paper's model gain K w_n^2 = K_a / (R_a J) with Table 1 as printed (J = 9.65e-7 kg m^2): 1.18e5 rad/s^2
per V, the g of the paper's u = (v - f - ...) / g."""
MODEL_GAIN = float(EgrNominalModel(EGR_PARAM_SETS["recommended"]).gain)
"""This model's K w_n^2 (J_tot = J r^2): 155 rad/s^2 per V."""
TABLE2_SCALE = MODEL_GAIN / PAPER_MODEL_GAIN
"""Clause 3.1: a unit-less Table 2 gain in this model's units: the same command in volts (v / g_paper) made an
acceleration of this model (x g_model); 1 / r^2 = 1 / 756."""

def _table2(value: float) -> float:
    """Clause 3.1: a unit-less Table 2 gain in this model's units, to four digits."""
    return float(f"{value * TABLE2_SCALE:.4g}")


TWISTING_PAPER = {"r1": _table2(7.5e5), "r2": _table2(2.5e5)}
"""Table 2's twisting gains alpha_m = 1e6, alpha_M = 5e5, read swapped (the paper's own condition alpha_m <
alpha_M: r1 = 7.5e5, r2 = 2.5e5), through the paper's model gain: r1 = 992, r2 = 331 (rad/s^2 on S1, rad/s^3 on
S2; 6.4 V and 2.1 V of command, V/s on S2)."""
QC_PAPER = {"alpha": _table2(250.0), "beta": 1.0}
"""Table 2's quasi-continuous alpha = 250 through the paper's model gain (0.33), and the weight 1 of its equation
(the law as the paper writes it has no beta)."""
ST_PAPER = {"k1": _table2(15.0), "k2": _table2(5.0)}
"""Table 2's super-twisting phi = 15, alpha = 5 through the paper's model gain (k1 = 0.020, k2 = 0.0066)."""
PAPER_L = 260.0
"""Table 2's differentiator constant L = 260, in the unit of its signal's second derivative (rad/s^2 on S1)."""

EGR_DIFF_LIPSCHITZ = {"s1": 2.0e5, "s2": 1.0e5}
"""The substitute for L = 260 (clause 3.2), for every seed-001 run: Levant's differentiator constant by surface,
designed for the bench encoder by the sweep of docs/sensor.md (5e4 to 1e6 on the benchmark, nominal and with one
period of delay)."""

QC_DESIGN = {"s1": 400.0, "s2": 3.0e4}
"""The substitute for Table 2's quasi-continuous alpha (clause 3.2): the law's design alpha on each surface
(docs/laws.md), with the paper's weight beta = 1."""
QC_BETA_VARIANT = {"s1": 10.0, "s2": 150.0}
"""The documented variant of quasi-continuous: the law's default weight beta on each surface (not in the paper)."""

ST_RULE_C = 6400.0
"""The substitute for Table 2's super-twisting gains (clause 3.2): the standard rule k1 = 1.5 C^(1/2), k2 = 1.1 C
(:func:`smc_control.gains.super_twisting_gains`, rule ``standard``; the paper's Table 2 lists the rule's
coefficients 1.1 and 1.5) at C = 6400 rad/s^3, this project's first design of the law (docs/laws.md), made before
any run was compared with the paper: k1 = 120, k2 = 7040."""
ST_RULE_GAINS = {"k1": round(1.5 * ST_RULE_C**0.5, 9), "k2": round(1.1 * ST_RULE_C, 9)}  # 120, 7040 exactly

TWISTING_PAPER_RUNS = {"s1": True, "s2": False}
"""Whether Table 2's twisting gains (:data:`TWISTING_PAPER`) run on each surface (clause 3.2; the report checks it
on every run and says so where the check disagrees)."""
TWISTING_DESIGN = {"s1": {"r1": 300.0, "r2": 150.0}, "s2": {"r1": 2.0e4, "r2": 1.0e4}}
"""The substitute where Table 2's twisting gains do not run: the law's design gains (docs/laws.md)."""


def _set(law: str, gains: dict[str, float]) -> tuple[tuple[str, Any], ...]:
    return tuple((f"controller.{law}.{k}", v) for k, v in gains.items())


def _fmt(gains: dict[str, float]) -> str:
    return ", ".join(f"{k} = {v:.4g}" for k, v in gains.items())


SENSOR_SWEEP = Sweep("encoder resolution", None, settings=tuple(
    (f"{int(math.log2(n))} bits" if n else "ideal", (("plant.encoder_counts_per_rev", n),) if n != 4096 else ())
    for n in SENSOR_COUNTS))
SENSOR = Value("encoder resolution", None, "12 bits, 4096 counts a revolution (1.53 mrad a count; docs/sensor.md)",
               sweep=SENSOR_SWEEP)
DIFF_L = Value("differentiator constant L", f"L = {PAPER_L:g} (Table 2)",
               f"L = {EGR_DIFF_LIPSCHITZ['s1']:g} on S1, {EGR_DIFF_LIPSCHITZ['s2']:g} on S2 (docs/sensor.md)",
               runs_here=False,
               shown_by=tuple(Cause(f"L = {PAPER_L:g}", run, (("controller.diff_lipschitz", PAPER_L),))
                              for run in ("twisting S1", "twisting S2", "quasi-continuous S1")))


def _twisting(surface: str) -> Value:
    runs = TWISTING_PAPER_RUNS[surface]
    paper = f"alpha_m = 1e6, alpha_M = 5e5 (Table 2): {_fmt(TWISTING_PAPER)}"
    run = f"twisting {surface.upper()}"
    return Value(f"twisting gains on {surface.upper()}", paper,
                 paper if runs else f"the design gains {_fmt(TWISTING_DESIGN[surface])} (docs/laws.md)", runs,
                 () if runs else (Cause("Table 2's gains", run, _set("twisting", TWISTING_PAPER)),),
                 law="twisting", checked_on=(run,))


def _qc(surface: str) -> Value:
    run = f"quasi-continuous {surface.upper()}"
    return Value(f"quasi-continuous gains on {surface.upper()}", f"alpha = 250 (Table 2), beta = 1 (its equation): "
                 f"{_fmt(QC_PAPER)}", f"the design alpha = {QC_DESIGN[surface]:g} (docs/laws.md) with beta = 1",
                 False, (Cause("Table 2's alpha", run, _set("quasi_continuous", QC_PAPER)),), law="quasi_continuous")


ST_SWEEP = Sweep("C of super-twisting's standard rule (C = 6400 rad/s^3 at x1)", "super_twisting", ("k1", "k2"),
                 exponents=(0.5, 1.0))
ST_GAINS = Value("super-twisting gains", f"phi = 15, alpha = 5 (Table 2): {_fmt(ST_PAPER)}",
                 f"the standard rule at C = {ST_RULE_C:g} rad/s^3: {_fmt(ST_RULE_GAINS)} (docs/laws.md)", False,
                 (Cause("Table 2's gains", "super-twisting S2", _set("super_twisting", ST_PAPER)),), sweep=ST_SWEEP,
                 law="super_twisting")
TW = {s: _twisting(s) for s in ("s1", "s2")}
QC = {s: _qc(s) for s in ("s1", "s2")}


def _egr_gains(law: str, surface: str) -> dict[str, float]:
    if law == "super_twisting":
        return dict(ST_RULE_GAINS)
    if law == "quasi_continuous":
        return {"alpha": QC_DESIGN[surface], "beta": 1.0}
    return dict(TWISTING_PAPER if TWISTING_PAPER_RUNS[surface] else TWISTING_DESIGN[surface])


def _egr(law: str, surface: str, **plant: Any) -> Scenario:
    return Scenario(plant="egr", law=law, trajectory="egr_benchmark",
                    config={"surface": surface, "diff_lipschitz": EGR_DIFF_LIPSCHITZ[surface]},
                    plant_params={"param_set": EGR_SENSOR, **plant}, law_params=_egr_gains(law, surface))


def _values_001(term: str, *gains: Value) -> tuple[Value, ...]:
    """The values a seed-001 claim depends on: its laws' gains, the differentiator's L, and the encoder when the
    claim is on the holds (:data:`smc_control.analysis.rule.HOLD_METRICS`)."""
    sensor = (SENSOR,) if set(TERMS[term]) & set(HOLD_METRICS) else ()
    return (*gains, DIFF_L, *sensor)


def _qc_variant(surface: str) -> Cause:
    return Cause(f"the documented variant beta = {QC_BETA_VARIANT[surface]:g} (not in the paper)",
                 f"quasi-continuous {surface.upper()}",
                 (("controller.quasi_continuous.beta", QC_BETA_VARIANT[surface]),))


_BENCH = "the benchmark trajectory is a reconstruction (the paper's Figure 4 is not in its text)"
_L_WHY = ("S1 needs dS1/dt from the differentiator: the paper's L = 260 does not run here, the substitute holds S1 "
          "within a few counts (the claim at L = 260 is printed under it)")
_QC_WHY = "with the paper's beta = 1 the law slides slowly onto s' = -|s|^(1/2) sign s; the cause run is the variant"

EGR_BENCHMARK = Experiment(
    key="egr_benchmark",
    seed="001",
    title="EGR actuator: the three 2-SMC algorithms on S1 and S2 (seed 001, Figures 5-7)",
    description="Twisting and quasi-continuous on S1 = e and S2 = de/dt + 100 e, super-twisting on S2 "
                "(relative degree 1 only), on the EGR benchmark trajectory, nominal plant (20 degC, no load), "
                "measured through a 12-bit encoder (plant param_set bench).",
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
        Claim("twisting on S1: time response", "300 ms", "level", "time response", ("twisting S1",), 0.300,
              values=_values_001("time response", TW["s1"]), why=_BENCH),
        Claim("twisting on S2: time response", "600 ms", "level", "time response", ("twisting S2",), 0.600,
              values=_values_001("time response", TW["s2"]), why=_BENCH),
        Claim("quasi-continuous on S2: time response", "120 ms", "level", "time response",
              ("quasi-continuous S2",), 0.120, values=_values_001("time response", QC["s2"]), why=_QC_WHY,
              cause=_qc_variant("s2")),
        Claim("super-twisting on S2: time response", "100 ms", "level", "time response", ("super-twisting S2",),
              0.100, values=_values_001("time response", ST_GAINS),
              why="the substitute's C sets the time response (its sweep is printed: it shows the cause)"),
        Claim("super-twisting on S2: chattering", "about 5 mrad", "level", "chattering", ("super-twisting S2",),
              0.005, values=_values_001("chattering", ST_GAINS),
              why="through the encoder the chattering measured is mostly its counts (the sensor's sweep)"),
        Claim("twisting on S1: chattering", "a level as high as 0.1 rad", "level", "chattering", ("twisting S1",),
              0.1, values=_values_001("chattering", TW["s1"]), why=_L_WHY),
        Claim("quasi-continuous on S1: chattering", "a level as high as 0.1 rad", "level", "chattering",
              ("quasi-continuous S1",), 0.1, values=_values_001("chattering", QC["s1"]), why=_L_WHY),
        Claim("S2 reduces the twisting's chattering", "drastically", "order", "chattering",
              ("twisting S2", "twisting S1"), values=_values_001("chattering", TW["s1"], TW["s2"]), why=_L_WHY),
        Claim("S2 slows the twisting down", "300 -> 600 ms", "order", "time response",
              ("twisting S1", "twisting S2"), values=_values_001("time response", TW["s1"], TW["s2"])),
        Claim("S2 improves quasi-continuous chattering", "improved", "order", "chattering",
              ("quasi-continuous S2", "quasi-continuous S1"),
              values=_values_001("chattering", QC["s1"], QC["s2"]), why=_L_WHY),
        Claim("S2 improves quasi-continuous time response", "improved", "order", "time response",
              ("quasi-continuous S2", "quasi-continuous S1"),
              values=_values_001("time response", QC["s1"], QC["s2"]), why=_QC_WHY, cause=_qc_variant("s2")),
        Claim("best on S2: super-twisting, then quasi-continuous, then twisting", "100 < 120 < 600 ms", "order",
              "time response", ("super-twisting S2", "quasi-continuous S2", "twisting S2"),
              values=_values_001("time response", ST_GAINS, QC["s2"], TW["s2"]), why=_QC_WHY,
              cause=_qc_variant("s2")),
    ),
)

_ROB_VALUES = {"plant.brake_torque_nm": (0.0, 0.025, 0.0), "plant.temperature_c": (20.0, 20.0, 100.0)}
"""The paper's load is its hysteresis brake: a friction of 25 mN m (opposing the motion, holding at rest), the
plant's ``brake_torque_nm``, not a constant torque."""


def _rob_labels(name: str) -> tuple[str, str, str]:
    return (f"{name} nominal", f"{name} 25 mN m load", f"{name} 100 degC")


def _rob_claim(name: str, cond: str) -> Claim:
    gains = QC["s2"] if name == "quasi-continuous" else ST_GAINS
    return Claim(f"{name}: {cond} leaves the tracking as it was", "no noticeable deflection", "ratio",
                 "tracking as it was", (f"{name} {cond}", f"{name} nominal"), band="as it was",
                 values=_values_001("tracking as it was", gains),
                 why="judged on the RMS error and on the steady hold error (the RMS is the steps' transients', the "
                     "hold error shows a deflection that stays); through the encoder a hold error is a few counts")


EGR_ROBUSTNESS = Experiment(
    key="egr_robustness",
    seed="001",
    title="EGR actuator: quasi-continuous and super-twisting under load and heat (seed 001, Figures 8-9)",
    description="Both laws on S2: nominal, with the paper's 25 mN m hysteresis brake (a friction that opposes the "
                "motion and holds at rest) and "
                "at 100 degC (winding resistance +31 %, magnet flux weaker). The laws' model is the nominal plant "
                "(20 degC, no load) in every run: they are not told the load or the temperature. Each law's three "
                "runs are one batch, read through the 12-bit encoder.",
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
    claims=tuple(_rob_claim(name, cond) for name in ("quasi-continuous", "super-twisting")
                 for cond in ("25 mN m load", "100 degC")),
)


# -- seed 002 --------------------------------------------------------------------------------------------------

SEA_X0_RAD = 0.2
"""x_r(0) of both SEA references (seed 002 eqs. 23 and 25): the load starts there, at rest."""

_ZETA = 0.9
LAYER_GRID: tuple[tuple[float, float], ...] = (
    *((phi, round(0.5 * math.sqrt(3000.0 * phi) / (2.0 * _ZETA), 3)) for phi in (0.05, 0.2, 1.0, 4.8)),
    (0.05, 33.3), (0.2, 33.3), (1.0, 33.3))
"""PBSMC's layer grid (phi_l rad, phi_l_dot rad/s), fixed in advance: phi_l 0.05, 0.2, 1, 4.8 rad with phi_l_dot
at damping 0.9 inside the layer (phi_l_dot = r sqrt(alpha_l phi_l) / (2 zeta): 3.40, 6.80, 15.2, 33.3; the law's
default 4.8, 33.3 is the last), and with the default phi_l_dot 33.3. Remark 1 asks only that tanh make x3d
differentiable: every point does."""
PBSMC_LAYER = (0.05, 3.402)
"""The layer the report's PBSMC runs use (clause 3.3), by the layer rule: the narrowest phi_l of
:data:`LAYER_GRID` (closest to the sign the paper's eq. 5 has) whose runs keep the reference (clause 3.2) on Case 1
and Case 2, without and with one period of delay; the first such point in the grid's order. The report runs the
grid and says where its pick differs from this."""

LAYER_SWEEP = Sweep("PBSMC's layer (phi_l rad, phi_l_dot rad/s)", "pbsmc", settings=tuple(
    (f"{phi:g}, {dot:g}", () if (phi, dot) == PBSMC_LAYER else
     (("controller.pbsmc.phi_l_rad", phi), ("controller.pbsmc.phi_l_dot_rad_s", dot))) for phi, dot in LAYER_GRID))


def _gain_value(name: str, law: str, params: tuple[str, ...], used: str) -> Value:
    return Value(f"{name} gains", None, used, sweep=Sweep(f"{name} gains ({', '.join(params)})", law, params),
                 law=law)


PBSMC_GAINS = Value("PBSMC gains", "alpha_l = 3000, alpha_m = 2000, r2 = r1 / 2 (Table 1)",
                    "alpha_l = 3000, alpha_m = 2000 rad/s^2, r2/r1 = 0.5", law="pbsmc")
PBSMC_OUTER = Value("PBSMC's outer switching", "sign (eqs. 8, 9)",
                    "tanh with the law's widths phi_m = 0.2 rad, phi_m_dot = 5.56 rad/s (docs/laws.md)", False,
                    tuple(Cause("the outer law's sign", run, (("controller.pbsmc.outer_switch", "sign"),))
                          for run in ("PBSMC", "PBSMC with dE")), law="pbsmc")
PBSMC_WIDTH = Value("PBSMC's layer", None, f"phi_l = {PBSMC_LAYER[0]:g} rad, phi_l_dot = {PBSMC_LAYER[1]:g} rad/s "
                    "by the layer rule (docs/results.md)", sweep=LAYER_SWEEP, law="pbsmc")
PID_GAINS = _gain_value("PID", "pid", ("kp", "ki", "kd", "kv"), "ours (docs/laws.md)")
BS_GAINS = _gain_value("backstepping", "backstepping", ("c1", "c2", "c3", "c4"),
                       "c1..c4 = 25 1/s (docs/sea_and_spherical.md)")
_PBSMC = (PBSMC_GAINS, PBSMC_OUTER, PBSMC_WIDTH)


def _sea(law: str, case: str, trajectory: str, **plant: Any) -> Scenario:
    gains = {"phi_l_rad": PBSMC_LAYER[0], "phi_l_dot_rad_s": PBSMC_LAYER[1]} if law == "pbsmc" else {}
    return Scenario(plant="sea", law=law, trajectory=trajectory, law_params=gains,
                    plant_params={"param_set": case, "theta_l0_rad": SEA_X0_RAD, **plant})


_DE = {"plant.de_amplitude_rad_s2": (0.0, 10.0)}


def _sea_labels(name: str) -> tuple[str, str]:
    return (f"{name}", f"{name} with dE")


_SEA_LAWS = (("pbsmc", "PBSMC"), ("pid", "PID"), ("backstepping", "backstepping"))
_SEA_SURFACE = {"pbsmc": "s1", "pid": "s2", "backstepping": "s2"}
"""The sliding variable each SEA law reports: PBSMC its own s1 = e1 (rad), the others the shared S2 (rad/s)."""
_AFTER = "max |e| over the whole run: the load starts on the reference, x(0) = x_r(0) = 0.2 rad"
_OUTER = ("the paper puts its fluctuations down to the signum functions of eqs. (5) and (9); the outer sign does "
          "not run here, the substitute tanh varies less")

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
        Claim("PBSMC errors ranging between -0.05 and 0.05 rad", "0.05 rad", "level", "tracking error", ("PBSMC",),
              0.05, values=_PBSMC, why=_AFTER + "; an observed range, compared as a level"),
        Claim("PBSMC errors with dE ranging between -0.07 and 0.06 rad", "0.07 rad", "level", "tracking error",
              ("PBSMC with dE",), 0.07, values=_PBSMC, why=_AFTER + "; an observed range, compared as a level"),
        Claim("maximum PID error exceeding 0.2 rad", "> 0.2 rad", "above", "tracking error", ("PID",), 0.2,
              values=(PID_GAINS,)),
        Claim("PID steady-state error with dE exceeds 0.2 rad", "> 0.2 rad", "above", "steady-state error",
              ("PID with dE",), 0.2, values=(PID_GAINS,)),
        Claim("backstepping steady-state error with dE exceeds 0.08 rad", "> 0.08 rad", "above",
              "steady-state error", ("backstepping with dE",), 0.08, values=(BS_GAINS,)),
        Claim("PBSMC < backstepping < PID (without dE)", "ordering of Figure 2b", "order", "tracking error",
              ("PBSMC", "backstepping", "PID"), values=(*_PBSMC, BS_GAINS, PID_GAINS)),
        Claim("PBSMC with dE slightly better than backstepping", "slightly better", "ratio", "tracking error",
              ("PBSMC with dE", "backstepping with dE"), band="slightly better", values=(*_PBSMC, BS_GAINS)),
        Claim("PBSMC with dE significantly better than PID", "significantly better", "order", "tracking error",
              ("PBSMC with dE", "PID with dE"), values=(*_PBSMC, PID_GAINS)),
        Claim("PBSMC's command varies most", "fluctuates; the others show less variation", "most",
              "control variation", ("PBSMC", "PID", "backstepping"), values=(*_PBSMC, PID_GAINS, BS_GAINS),
              why=_OUTER),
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
        Claim("PBSMC tracks better than backstepping on Case 2", "superior tracking accuracy", "order",
              "tracking error", ("PBSMC", "backstepping"), values=(*_PBSMC, BS_GAINS)),
        Claim("PBSMC tracks better than PID on Case 2", "superior tracking accuracy", "order", "tracking error",
              ("PBSMC", "PID"), values=(*_PBSMC, PID_GAINS)),
    ),
)


# -- seed 000 --------------------------------------------------------------------------------------------------

SMC_PAPER = {"switching": "sign"}
"""Seed 000's classical SMC: u = u_eq + K sgn(S) with a fixed K (eqs. 13, 16, 17), no boundary layer. The paper
gives neither K nor lambda: K is the law's default, lambda the shared lambda_per_s = 100 1/s."""
SMC_GAIN = _gain_value("SMC", "smc", ("gain",), "K = 400 rad/s^2, the law's default (docs/laws.md)")
ADAPTIVE_GAINS = _gain_value("adaptive SMC", "adaptive_smc", ("k_s_per_s", "gamma"),
                             "k_s = 10 1/s, gamma = 50, the law's defaults (docs/sea_and_spherical.md)")
_BOTH = (ADAPTIVE_GAINS, SMC_GAIN)
_NO_NUMBERS = "the paper gives no inertias, gains or reference: ours are documented choices (docs/sea_and_spherical.md)"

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
        Claim("adaptive SMC rise time", "0.4 s", "level", "rise time", ("adaptive SMC",), 0.4,
              values=(ADAPTIVE_GAINS,), why=_NO_NUMBERS),
        Claim("SMC rise time", "0.6 s", "level", "rise time", ("SMC",), 0.6, values=(SMC_GAIN,), why=_NO_NUMBERS),
        Claim("adaptive SMC overshoot", "1.3 %", "level", "overshoot", ("adaptive SMC",), 1.3,
              values=(ADAPTIVE_GAINS,), why=_NO_NUMBERS),
        Claim("SMC overshoot", "4.9 %", "level", "overshoot", ("SMC",), 4.9, values=(SMC_GAIN,),
              why=_NO_NUMBERS + "; the overshoot is the sgn relay's at the 1 N m torque limit (the cause run)",
              cause=Cause("a torque limit that does not bind (10 N m instead of 1)", "SMC",
                          (("plant.torque_limit_nm", 10.0),))),
        Claim("adaptive rises faster", "0.4 < 0.6 s", "order", "rise time", ("adaptive SMC", "SMC"), values=_BOTH,
              why=_NO_NUMBERS),
        Claim("adaptive overshoots less", "1.3 < 4.9 %", "order", "overshoot", ("adaptive SMC", "SMC"),
              values=_BOTH, why=_NO_NUMBERS),
        Claim("adaptive chatters less (total variation of the torque)", "less chattering", "order",
              "control variation", ("adaptive SMC", "SMC"), values=_BOTH, why=_NO_NUMBERS),
        Claim("adaptive chatters less (command chattering in the holds)", "less chattering", "order",
              "command chattering", ("adaptive SMC", "SMC"), values=_BOTH, why=_NO_NUMBERS),
        Claim("adaptive uses less energy", "less energy", "order", "energy", ("adaptive SMC", "SMC"), values=_BOTH,
              why=_NO_NUMBERS),
    ),
)

EXPERIMENTS: tuple[Experiment, ...] = (EGR_BENCHMARK, EGR_ROBUSTNESS, SEA_CASE1, SEA_CASE2, SPHERICAL)
"""Every seed experiment, in the report's order (seed 001, 002, 000)."""
