"""A foreign node on a bench's topics: what a stray ``ros2 topic pub`` or a second simulator does.

    .venv/bin/python bench/foreign_publisher.py joint_states [--rate HZ] [--elements N] [--name NODE] [--ns NS]
    .venv/bin/python bench/foreign_publisher.py clock --clock-from S [--clock-to S] [--rate HZ]

``joint_states``: ``sensor_msgs/JointState`` on ``/joint_states`` (in ``--ns``), the EGR plant's one joint
(``valve``) at 0.3 rad stamped with this process's wall clock, or with ``--elements N`` every array (names
included) N long. ``clock``: ``rosgraph_msgs/Clock`` on ``/clock``, sweeping ``--clock-from`` to ``--clock-to``
seconds and wrapping (a constant time when they are equal). Each message is serialized once and its bytes are
published again (a 10^5-element JointState at 2 kHz costs this process little). Publishes until SIGINT/SIGTERM,
``--count`` messages, or ``--seconds``; prints ``sent N`` at the end. ROS domain from ``ROS_DOMAIN_ID``.

Used by tests/test_foreign_sources.py and bench/fault_cases_lockstep.py.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("kind", choices=("joint_states", "clock"))
    p.add_argument("--rate", type=float, default=1000.0, help="messages per second (default 1000)")
    p.add_argument("--elements", type=int, default=0, help="joint_states: elements of every array (0: one joint)")
    p.add_argument("--clock-from", type=float, default=0.0, help="clock: first time (s)")
    p.add_argument("--clock-to", type=float, default=None, help="clock: last time before wrapping (s)")
    p.add_argument("--name", default="foreign_publisher", help="node name")
    p.add_argument("--ns", default="/", help="node namespace")
    p.add_argument("--count", type=int, default=0, help="stop after this many messages (0: never)")
    p.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0: never)")
    args = p.parse_args(argv)

    import rclpy
    from rclpy.node import Node
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    stop = False

    def on_signal(signum: int, frame: object) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = Node(args.name, namespace=args.ns)
    period = 1.0 / args.rate
    sent = 0
    if args.kind == "joint_states":
        pub = node.create_publisher(JointState, "joint_states", 10)
        msg = JointState()
        if args.elements:
            n = args.elements
            msg.name = [f"j{k}" for k in range(n)]
            msg.position = [0.1] * n
            msg.velocity = [0.0] * n
            msg.effort = [0.0] * n
        else:
            msg.name = ["valve"]
            msg.position = [0.3]
            msg.velocity = [0.0]
            msg.effort = [0.0]
        fixed = serialize_message(msg) if args.elements else None
    else:
        pub = node.create_publisher(Clock, "/clock", 10)
        lo = args.clock_from
        hi = lo if args.clock_to is None else args.clock_to
    t0 = time.monotonic()
    due = t0
    while not stop:
        if args.kind == "joint_states":
            if fixed is not None:
                pub.publish(fixed)
            else:
                msg.header.stamp = node.get_clock().now().to_msg()
                pub.publish(msg)
        else:
            span = hi - lo
            t = lo + ((sent * period) % span if span > 0 else 0.0)
            c = Clock()
            c.clock.sec = int(t)
            c.clock.nanosec = round((t - int(t)) * 1e9) % 1_000_000_000
            pub.publish(c)
        sent += 1
        if (args.count and sent >= args.count) or (args.seconds and time.monotonic() - t0 >= args.seconds):
            break
        due += period
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        elif delay < -0.1:
            due = time.monotonic()
    print(f"sent {sent}", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
