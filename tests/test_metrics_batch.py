"""compute_metrics_batch gives, scenario by scenario, what compute_metrics gives (without the segment list)."""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import pytest

from smc_control.metrics import BAND_FRACTION, METRICS_REL_TOL, compute_metrics, compute_metrics_batch
from smc_plant_sim.trajectory_base import Segment


def _assert_same(batch: dict[str, Any], scalar: dict[str, Any], where: str) -> None:
    """Key by key: floats to METRICS_REL_TOL relative (NaN == NaN), None and ints exactly, dicts recursively."""
    assert set(batch) == set(scalar), f"{where}: keys {sorted(batch)} != {sorted(scalar)}"
    for key, want in scalar.items():
        got = batch[key]
        at = f"{where}[{key!r}]"
        if isinstance(want, dict):
            assert isinstance(got, dict), at
            _assert_same(got, want, at)
        elif want is None:
            assert got is None, f"{at}: {got!r} where compute_metrics gives None"
        elif isinstance(want, int) and not isinstance(want, bool):
            assert type(got) is int and got == want, f"{at}: {got!r} != {want!r}"
        else:
            assert type(got) is float, f"{at}: {type(got).__name__}, not a Python float"
            if math.isnan(want):
                assert math.isnan(got), f"{at}: {got!r} != nan"
            else:
                assert got == pytest.approx(want, rel=METRICS_REL_TOL, abs=1e-300), f"{at}: {got!r} != {want!r}"


def _check(t_s: np.ndarray, reference: np.ndarray, position: np.ndarray, command: np.ndarray,
           segments: list[Segment], joint_names: list[str] | tuple[str, ...] | None = None) -> list[dict[str, Any]]:
    """Compare every scenario of the batch with compute_metrics; returns the batch result."""
    batch = compute_metrics_batch(t_s, reference, position, command, segments, joint_names)
    n_batch = position.shape[-1]
    assert isinstance(batch, list) and len(batch) == n_batch
    for b in range(n_batch):
        ref = reference[..., b] if reference.ndim == 3 else reference
        want = compute_metrics(t_s, ref, position[..., b], command[..., b], segments, joint_names)
        assert "segments" in want
        del want["segments"]
        assert "segments" not in batch[b]
        _assert_same(batch[b], want, f"scenario {b}")
    return batch


def _step_run(n_batch: int, rng: np.random.Generator, dt: float = 0.001, hold_s: float = 1.0,
              step: float = 0.4) -> tuple[np.ndarray, np.ndarray, list[Segment]]:
    """A hold, an up-step and a down-step (one joint): t_s, reference (N, 1), segments."""
    t_s = np.arange(0.0, 3 * hold_s, dt)
    reference = np.where(t_s < hold_s, 0.1, np.where(t_s < 2 * hold_s, 0.1 + step, 0.1)).reshape(-1, 1)
    segments = [Segment(0.0, hold_s, "hold", target_rad=0.1),
                Segment(hold_s, 2 * hold_s, "step", step_rad=step, target_rad=0.1 + step),
                Segment(2 * hold_s, 3 * hold_s, "step", step_rad=-step, target_rad=0.1)]
    return t_s, reference, segments


def _first_order(t_s: np.ndarray, reference: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Position (N, 1, B): the reference through a first-order lag of time constant tau (B,) per scenario."""
    alpha = np.exp(-np.diff(t_s, prepend=t_s[0])[:, None] / tau[None, :])
    pos = np.empty((t_s.size, tau.size))
    pos[0] = reference[0, 0]
    for k in range(1, t_s.size):
        pos[k] = alpha[k] * pos[k - 1] + (1.0 - alpha[k]) * reference[k, 0]
    return pos[:, None, :]


def test_batch_matches_scalar_on_a_simulated_batch() -> None:
    from smc_control.batch import grid
    from smc_control.simulator import Scenario, run

    values = grid({"plant.temperature_c": [20.0, 100.0], "plant.load_torque_nm": [0.0, 0.025]})
    sc = Scenario(duration_s=3.0, plant_params={"temperature_c": values["plant.temperature_c"],
                                                "load_torque_nm": values["plant.load_torque_nm"]})
    r = run(sc, batch=4)
    assert r.position.ndim == 3 and r.position.shape[-1] == 4
    batch = _check(r.t_s, r.reference, r.position, r.command, r.segments, r.joint_names)
    # The scenarios differ, and the step metrics exist: the comparison is not between empty dicts.
    assert len({m["rms_error_rad"] for m in batch}) == 4
    assert all(m["time_response_s"] is not None and m["chattering_rad"] is not None for m in batch)
    # _check compared every scenario with its compute_metrics within METRICS_REL_TOL


def test_steps_that_never_settle_or_never_reach_90_percent() -> None:
    rng = np.random.default_rng(1)
    t_s, reference, segments = _step_run(6, rng)
    tau = np.array([0.01, 0.02, 0.05, 0.2, 0.6, 1.5])  # 0.6 s settles late (past mid-hold), 1.5 s never settles
    position = _first_order(t_s, reference, tau)
    # Scenario 5: a steady offset of 30 % of the step, so the 90 % crossing never happens on the up-step.
    position[:, 0, 5] -= np.where((t_s >= 1.0) & (t_s < 2.0), 0.3 * 0.4, 0.0)
    # Scenario 0: chattering of 2 % of the step after settling.
    position[:, 0, 0] += 0.02 * 0.4 * np.sign(np.sin(2 * np.pi * 50 * t_s))
    command = rng.normal(size=(t_s.size, 1, 6))
    batch = _check(t_s, reference, position, command, segments)
    assert batch[4]["time_response_s"] is not None and batch[4]["time_response_s"] > 0.5
    assert batch[5]["time_response_s"] == pytest.approx(1.0)  # never settles: the hold's length
    assert batch[3]["rise_time_s"] is not None
    # Scenario 5 still has a rise time from the down-step, but tau = 1.5 s never reaches 90 % anywhere.
    never = _first_order(t_s, reference, np.array([5.0]))
    assert compute_metrics_batch(t_s, reference, never, command[..., :1], segments)[0]["rise_time_s"] is None


def test_step_settling_on_its_last_sample_and_short_holds_have_no_chattering() -> None:
    t_s = np.linspace(0.0, 0.2, 21)  # dt = 0.01
    reference = np.where(t_s < 0.1, 0.0, 1.0).reshape(-1, 1)
    # Hold [0, 0.025): 3 samples, 1 after the middle. Step [0.1, 0.2): 10 samples.
    segments = [Segment(0.0, 0.025, "hold"), Segment(0.1, 0.2, "step", step_rad=1.0, target_rad=1.0),
                Segment(0.2, 0.3, "hold", target_rad=1.0)]  # 1 sample: no metrics at all
    n_batch = 4
    position = np.repeat(reference[:, :, None], n_batch, axis=2).copy()
    step = (t_s >= 0.1) & (t_s < 0.2)
    position[step, 0, 0] = 0.5  # outside the band until the last sample of the step
    position[np.nonzero(step)[0][-1], 0, 0] = 1.0
    position[step, 0, 1] = 0.5  # never inside: no settling, no chattering
    position[step, 0, 2] = 1.0 + 0.9 * BAND_FRACTION * np.cos(np.arange(step.sum()))  # settled at once
    position[:, 0, 3] += np.linspace(0.0, 0.01, t_s.size)
    command = np.linspace(-1.0, 1.0, t_s.size * n_batch).reshape(t_s.size, 1, n_batch)
    batch = _check(t_s, reference, position, command, segments)
    assert batch[0]["time_response_s"] == pytest.approx(0.09)
    assert batch[0]["chattering_rad"] is None  # settled on the last sample: one settled sample
    # Never settled: compute_metrics measures from the middle of the hold (the constant 0.5 here).
    assert batch[1]["chattering_rad"] == 0.0 and batch[1]["time_response_s"] == pytest.approx(0.1)
    assert batch[2]["chattering_rad"] is not None
    assert batch[0]["max_abs_error_after_1s_rad"] is None  # a 0.2 s run has no samples after 1 s


def test_multi_joint_with_a_per_scenario_reference() -> None:
    rng = np.random.default_rng(2)
    n_batch = 5
    t_s = np.arange(0.0, 4.0, 0.002)
    base = np.stack([np.where(t_s < 1.0, 0.0, np.where(t_s < 2.5, 0.8, 0.3)),
                     np.where(t_s < 2.0, 0.2, -0.4)], axis=1)
    segments = [Segment(0.0, 1.0, "hold", joint=0), Segment(1.0, 2.5, "step", step_rad=0.8, joint=0),
                Segment(2.5, 4.0, "step", step_rad=-0.5, joint=0),
                Segment(0.0, 2.0, "hold", joint=1), Segment(2.0, 4.0, "step", step_rad=-0.6, joint=1),
                Segment(0.0, 4.0, "smooth", joint=1)]
    reference = np.repeat(base[:, :, None], n_batch, axis=2)
    # Scenario 3: a spike on joint 0's reference widens its range, so its steps are no longer large (the step
    # scores then come from joint 1); scenario 4: a constant reference on joint 1 (range 0, counted as 1).
    reference[100, 0, 3] = 20.0
    reference[:, 1, 4] = 0.2
    tau = rng.uniform(0.005, 0.3, size=(2, n_batch))
    position = np.empty_like(reference)
    for j in range(2):
        position[:, j, :] = _first_order(t_s, reference[:, j:j + 1, 0], tau[j])[:, 0, :]
    position += rng.normal(scale=1e-3, size=position.shape)
    command = rng.normal(size=(t_s.size, 3, n_batch))
    batch = _check(t_s, reference, position, command, segments, ("hip", "knee"))
    assert set(batch[0]["joints"]) == {"hip", "knee"}
    assert batch[3]["joints"]["hip"]["time_response_s"] is None
    assert batch[0]["joints"]["hip"]["time_response_s"] is not None
    # A shared (N, J) reference and the default joint names.
    batch = _check(t_s, base, position, command, segments)
    assert set(batch[0]["joints"]) == {"joint0", "joint1"}


@pytest.mark.parametrize("seed", range(6))
def test_random_data(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = [5, 9, 130, 777, 3001, 255][seed]
    n_joints = int(rng.integers(1, 3))
    n_inputs = int(rng.choice([1, 2, 9]))
    n_batch = int(rng.integers(1, 9))
    t_s = np.sort(rng.uniform(0.0, rng.uniform(0.5, 6.0), n)) if seed % 2 else np.arange(n) * 0.004
    duration = float(t_s[-1])
    segments: list[Segment] = []
    for j in range(n_joints):
        edges = np.sort(rng.uniform(-0.2, duration * 1.2, 7))
        for a, b in itertools.pairwise(edges.tolist()):
            kind = str(rng.choice(["step", "hold", "ramp", "smooth"]))
            step = float(rng.choice([0.0, rng.normal(scale=0.5)])) if kind in ("step", "hold") else 0.0
            segments.append(Segment(a, b, kind, step_rad=step, joint=j))  # type: ignore[arg-type]
        if rng.random() < 0.5:
            at = float(t_s[int(rng.integers(n))])  # boundaries exactly on samples
            segments.append(Segment(at, at + 0.3, "step", step_rad=0.3, joint=j))
    shape = (n, n_joints, n_batch)
    reference = np.cumsum(rng.normal(scale=0.05, size=(n, n_joints)), axis=0)
    if seed % 3 == 0:
        reference = reference[:, :, None] + rng.normal(scale=0.2, size=(1, 1, n_batch))
    position = (reference if reference.ndim == 3 else reference[:, :, None]) + rng.normal(
        scale=rng.uniform(0.001, 0.2, size=n_batch), size=shape)
    command = rng.normal(scale=3.0, size=(n, n_inputs, n_batch))
    _check(t_s, reference, position, command, segments)


def test_non_finite_values_are_handled_as_compute_metrics_does() -> None:
    rng = np.random.default_rng(7)
    t_s, reference, segments = _step_run(4, rng, dt=0.01)
    position = _first_order(t_s, reference, np.array([0.01, 0.05, 0.1, 0.3]))
    position[150, 0, 1] = np.nan  # in the up-step, before it settles
    position[170:, 0, 2] = np.nan
    position[50, 0, 3] = np.inf
    command = rng.normal(size=(t_s.size, 1, 4))
    command[10, 0, 3] = np.nan
    segments.append(Segment(0.5, float("nan"), "hold"))  # no samples, as in compute_metrics's mask
    batch = _check(t_s, reference, position, command, segments)
    assert batch[2]["rms_error_rad"] is None  # NaN for the joint: _worst drops it
    assert compute_metrics_batch(t_s, reference, position[..., :0], command[..., :0], segments) == []
    # A 1-D reference is one joint, as in compute_metrics.
    _check(t_s, reference[:, 0], position, command, segments)


def test_bad_shapes_are_rejected() -> None:
    t_s = np.arange(10.0)
    with pytest.raises(ValueError, match="position"):
        compute_metrics_batch(t_s, np.zeros((10, 1)), np.zeros((10, 1)), np.zeros((10, 1, 1)), [])
    with pytest.raises(ValueError, match="reference"):
        compute_metrics_batch(t_s, np.zeros((10, 2)), np.zeros((10, 1, 3)), np.zeros((10, 1, 3)), [])
    with pytest.raises(ValueError, match="command"):
        compute_metrics_batch(t_s, np.zeros((10, 1)), np.zeros((10, 1, 3)), np.zeros((10, 1, 2)), [])
    with pytest.raises(ValueError, match="t_s"):
        compute_metrics_batch(np.zeros((10, 1)), np.zeros((10, 1)), np.zeros((10, 1, 3)), np.zeros((10, 1, 3)), [])
    with pytest.raises(ValueError, match="sorted"):
        compute_metrics_batch(t_s[::-1], np.zeros((10, 1)), np.zeros((10, 1, 3)), np.zeros((10, 1, 3)), [])
    with pytest.raises(ValueError, match="two samples"):
        compute_metrics_batch(t_s[:1], np.zeros((1, 1)), np.zeros((1, 1, 3)), np.zeros((1, 1, 3)), [])
