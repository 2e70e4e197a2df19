"""What writing the records by name costs the recorder per message: the conversion of each wire record
(``std_msgs/Float64MultiArray``) into its ``smc_msgs`` type, as the recorder's callback does it.

    .venv/bin/python bench/record_conversion.py [--repeat 5] [--number 20000]

A benchmark, not a test: it prints figures and the machine's load average. The messages are the EGR benchmark's
(one joint, one input, super-twisting's gains ``k1``, ``k2``): the controller's record and command at 1 kHz, the
plant's diagnostics (10 Hz). For each: the bytes on the wire and in the bag, and the time of one conversion
(best of ``--repeat`` runs of ``--number``), through the plan of bytes the recorder keeps per layout and through
``rosbags``' deserializer and serializer alone (what the plan saves); then the share of a core the 1 kHz
topics' conversions take.
"""

from __future__ import annotations

import argparse
import os
import sys
import timeit

import numpy as np

from smc_control.bag_records import FLOAT64_MULTI_ARRAY, converter_for
from smc_control.bags import jazzy_typestore
from smc_msgs_py.conversions import command_dims, pack_record
from smc_msgs_py.layouts import controller_state_layout, plant_diagnostics_layout

T0_NS = 1_798_113_929_781_568_932


def wire(dims: list[tuple[str, int, int]], values: list[float]) -> bytes:
    ts = jazzy_typestore()
    types = ts.types
    layout = types["std_msgs/msg/MultiArrayLayout"](
        dim=[types["std_msgs/msg/MultiArrayDimension"](label=lab, size=size, stride=stride)
             for lab, size, stride in dims], data_offset=0)
    return bytes(ts.serialize_cdr(types[FLOAT64_MULTI_ARRAY](layout=layout, data=np.asarray(values, np.float64)),
                                  FLOAT64_MULTI_ARRAY))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--number", type=int, default=20000)
    args = p.parse_args()
    ts = jazzy_typestore()
    state = controller_state_layout(1, 1, ("k1", "k2"))
    diag = plant_diagnostics_layout(1)
    messages = {
        "/controller/state": wire(state.dims(), pack_record(state, {"stamp_s": T0_NS * 1e-9, "t_s": 0.5})),
        "/controller/commands": wire(command_dims("voltage", 1, T0_NS), [4.6]),
        "/plant/diagnostics": wire(diag.dims(), pack_record(diag, {"stamp_s": T0_NS * 1e-9, "event": 0.0})),
    }
    load = os.getloadavg()[0]
    print(f"loadavg {load:.2f}; best of {args.repeat} x {args.number} conversions")
    print(f"{'topic':<22}{'wire B':>8}{'bag B':>7}{'us (plan)':>11}{'us (rosbags)':>14}")
    per_khz = 0.0
    for topic, raw in messages.items():
        convert = converter_for(topic, FLOAT64_MULTI_ARRAY, ts)
        assert convert is not None
        out = convert(raw)  # the first: the plan is made
        fast = min(timeit.repeat(lambda c=convert, r=raw: c(r), repeat=args.repeat, number=args.number))
        fast_us = fast / args.number * 1e6
        slow = getattr(convert, "_serialized", None)
        slow_us = (min(timeit.repeat(lambda s=slow, r=raw: s(r), repeat=args.repeat, number=args.number // 10))
                   / (args.number // 10) * 1e6) if slow is not None and topic != "/controller/commands" else None
        if topic != "/plant/diagnostics":
            per_khz += fast_us
        slow_text = "-" if slow_us is None else f"{slow_us:.1f}"
        print(f"{topic:<22}{len(raw):>8}{len(out):>7}{fast_us:>11.2f}{slow_text:>14}")
    print(f"the 1 kHz record and command: {per_khz:.1f} us a step, {per_khz * 1e-3:.4f} of a core at 1 kHz; "
          f"loadavg after {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
