"""Microseconds per step on the scalar path: each plant, each law, and the message conversions of the 1 kHz loop.

    .venv/bin/python bench/step_cost.py [--steps 4000]

A benchmark (prints, asserts nothing). Each figure is the best of 3 repetitions of ``--steps`` calls, in us per
call, beside the machine's load average:

* plant: ``step(u, 1 ms)`` + ``measure()`` with the plant's safe input (what one plant tick costs);
* law: ``law.step(t, position, reference, 1 ms)`` on each plant it can run on (EGR benchmark or step reference);
* conversions: what the nodes do per sample around the core: fill a JointState (``set_joint_state``), parse it
  (``parse_joint_state``), fill and parse a command, pack a controller-state record, evaluate a preview at a
  stamp (``Preview.at``), and serialize a JointState and a controller record (rclpy's CDR, what DDS sends);
  and the nodes' fast path: the record and the command built as wire bytes (``FixedArrayWire.payload``: the
  same CDR bytes as serializing the message, which ``publish`` sends as they are).
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

from smc_control.laws import LAWS
from smc_control.simulator import make_law, make_plant, make_trajectory
from smc_plant_sim.registry import PLANTS


def best_us(fn: Callable[[], None], n: int, reps: int = 3) -> float:
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def plant_costs(n: int) -> dict[str, float]:
    out = {}
    for name in PLANTS:
        plant = make_plant(name)
        u = tuple(plant.safe_input())

        def tick(plant: object = plant, u: tuple[float, ...] = u) -> None:
            plant.step(u, 1e-3)  # type: ignore[attr-defined]
            plant.measure()  # type: ignore[attr-defined]

        out[name] = best_us(tick, n)
    return out


def law_costs(n: int) -> dict[tuple[str, str], float]:
    out = {}
    for plant_name in PLANTS:
        plant = make_plant(plant_name)
        traj_name = "egr_benchmark" if plant_name == "egr" else "step"
        traj = make_trajectory(traj_name, n_joints=len(plant.controlled_joints))
        pos = tuple(plant.measure().position)
        ref = traj.sample(0.7)
        for law_name in LAWS:
            try:
                law = make_law(law_name, plant=plant, config=dict(getattr(type(plant), "controller_defaults", {})))
                law.step(0.0, pos, ref, 1e-3)
            except Exception:  # a law that cannot run on this plant is left out
                continue
            state = {"t": 0.0}

            def step(law: object = law, state: dict[str, float] = state, pos: object = pos, ref: object = ref) -> None:
                state["t"] += 1e-3
                law.step(state["t"], pos, ref, 1e-3)  # type: ignore[attr-defined]

            out[(plant_name, law_name)] = best_us(step, n)
    return out


def conversion_costs(n: int) -> dict[str, float]:
    from rclpy.serialization import serialize_message

    from smc_msgs_py.conversions import (
        JointSelector,
        make_command_msg,
        make_joint_state_msg,
        make_record_msg,
        pack_record,
        parse_command,
        set_float_data,
        set_joint_state,
    )
    from smc_msgs_py.layouts import controller_state_layout
    from smc_msgs_py.preview import make_preview_msg, read_preview
    from smc_msgs_py.wire import FixedArrayWire, JointStateWire

    names = ("valve",)
    js = make_joint_state_msg(names)
    set_joint_state(js, 1_000_000_000, (0.1,), (0.2,), (0.3,))
    cmd = make_command_msg("voltage", 1)
    layout = controller_state_layout(1, 1, ("k1", "k2"))
    rec = make_record_msg(layout)
    values = {"stamp_s": 1.0, "t_s": 0.0, "dt_s": 1e-3, "law_index": 2.0, "law_switches": 0, "reference_ok": 1.0,
              "position_rad": [0.1], "reference_rad": [0.1], "reference_rate_rad_s": [0.0],
              "velocity_estimate_rad_s": [0.0], "sliding": [0.0], "sliding_rate": [0.0], "law_command": [1.0],
              "saturated": [0.0], "command": [1.0], "gain:k1": [1.0], "gain:k2": [2.0]}
    set_float_data(rec, pack_record(layout, values))
    flat = list(rec.data)  # the same record as one flat list in layout order (what the controller node builds)
    rec_wire = FixedArrayWire(make_record_msg(layout), layout.size)
    cmd_wire = FixedArrayWire(make_command_msg("voltage", 1), 1)
    js_wire = JointStateWire(names)
    samples = [((0.1 * i, 0.0, 0.0, 0.0),) for i in range(251)]
    preview = read_preview(make_preview_msg(0, -0.05, 1e-3, samples))
    selector = JointSelector(tuple(js.name))  # built once, as the controller does
    return {
        "set_joint_state": best_us(lambda: set_joint_state(js, 1_000_000_000, (0.1,), (0.2,), (0.3,)), n),
        "parse joint state (JointSelector.parse)": best_us(lambda: selector.parse(js), n),
        "set command (set_float_data)": best_us(lambda: set_float_data(cmd, (1.0,)), n),
        "parse_command": best_us(lambda: parse_command(cmd, "voltage", 1), n),
        "pack_record + set (controller state)": best_us(lambda: set_float_data(rec, pack_record(layout, values)), n),
        "Preview.at (between samples)": best_us(lambda: preview.at(0.1234567), n),
        "serialize JointState (CDR)": best_us(lambda: serialize_message(js), n),
        "serialize controller record (CDR)": best_us(lambda: serialize_message(rec), n),
        "controller record as wire bytes (FixedArrayWire)": best_us(lambda: rec_wire.payload(flat), n),
        "command as wire bytes (FixedArrayWire)": best_us(lambda: cmd_wire.payload((1.0,)), n),
        "JointState as wire bytes (JointStateWire)": best_us(
            lambda: js_wire.payload(1_000_000_000, (0.1,), (0.2,), (0.3,)), n),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=4000)
    a = ap.parse_args()
    print(f"load average before: {os.getloadavg()}, cores: {os.cpu_count()}; us per call, best of 3 x {a.steps}")
    print("plants (step 1 ms + measure):")
    for name, us in plant_costs(a.steps).items():
        print(f"  {name:12s} {us:8.2f} us")
    print("laws (one step):")
    for (plant, law), us in law_costs(a.steps).items():
        print(f"  {plant:10s} {law:26s} {us:8.2f} us")
    print("message conversion:")
    for name, us in conversion_costs(a.steps).items():
        print(f"  {name:50s} {us:8.2f} us")
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
