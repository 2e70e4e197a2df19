"""rclpy's internals the product relies on (:mod:`smc_msgs_py.rclpy_private`) still work with the installed rclpy.

Each test checks one function of that module against a real node in this process and fails with an assertion
naming the rclpy attribute if an upgrade removed or changed it: the product would otherwise go on silently wrong
(no warning for a misspelt parameter, a flood-prone subscription run by the executor, a node killed by a bad
/clock). A last test keeps those attribute names out of every other product module.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.context import Context  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from smc_msgs_py import rclpy_private  # noqa: E402
from smc_msgs_py.param_check import unknown_overrides  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
WAIT_S = 10.0
"""How long a test waits for a message this process sends itself (a bound on a failure, not a speed)."""


@pytest.fixture
def context(fresh_domain_id: int) -> Iterator[tuple[Context, list[str]]]:
    """A context of the test's own; the list is the command line arguments given to ``rclpy.init``."""
    args: list[str] = ["--ros-args", "-p", "k1:=2.0", "-p", "misspelt_k2:=3.0"]
    ctx = Context()
    rclpy.init(args=args, context=ctx, domain_id=fresh_domain_id)
    try:
        yield ctx, args
    finally:
        ctx.try_shutdown()


def _node(ctx: Context, name: str, **kwargs: Any) -> Node:
    return Node(name, context=ctx, start_parameter_services=False, enable_rosout=False, **kwargs)


def _spin_until(ctx: Context, node: Node, done: Callable[[], bool], act: Callable[[], None]) -> bool:
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    deadline = time.monotonic() + WAIT_S
    try:
        while not done() and time.monotonic() < deadline:
            act()
            ex.spin_once(timeout_sec=0.02)
    finally:
        ex.remove_node(node)
        ex.shutdown()
    return done()


def test_parameter_overrides_lists_what_the_node_never_declared(context: tuple[Context, list[str]]) -> None:
    ctx, _ = context
    node = _node(ctx, "probe")
    try:
        assert hasattr(node, "_parameter_overrides"), (
            "rclpy's Node._parameter_overrides is gone: smc_msgs_py.rclpy_private.parameter_overrides (the warning "
            "for a misspelt parameter at start-up) needs another source")
        node.declare_parameter("k1", 1.0)
        assert set(rclpy_private.parameter_overrides(node)) == {"k1", "misspelt_k2"}, (
            "Node._parameter_overrides no longer holds the start-up overrides by name")
        assert unknown_overrides(node) == ["misspelt_k2"]
        assert node.get_parameter("k1").value == 2.0  # the override reached the declared one
    finally:
        node.destroy_node()


def test_a_hidden_subscription_is_not_run_and_its_newest_message_is_taken_raw(
        context: tuple[Context, list[str]]) -> None:
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray

    from smc_msgs_py.spinning import LatestReader

    ctx, _ = context
    node = _node(ctx, "reader")
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
    try:
        assert isinstance(getattr(node, "_subscriptions", None), list), (
            "rclpy's Node._subscriptions (the list executors walk) is gone or not a list: "
            "smc_msgs_py.rclpy_private.hide_from_executor cannot keep LatestReader's subscription from the executor")
        reader = LatestReader(node, Float64MultiArray, "private_api_probe", qos)
        assert reader.sub not in list(node.subscriptions), "Node._subscriptions is not what node.subscriptions lists"
        assert callable(getattr(reader.sub.handle, "take_message", None)), (
            "rclpy's Subscription.handle.take_message (the C binding's take) is gone: "
            "smc_msgs_py.rclpy_private.take_raw cannot read LatestReader's messages")
        pub = node.create_publisher(Float64MultiArray, "private_api_probe", qos)
        msg = Float64MultiArray(data=[1.5, -2.0])
        got: list[tuple[bytes, dict[str, Any]]] = []

        def take() -> None:
            pub.publish(msg)
            taken = reader.take()
            if taken is not None:
                got.append(taken)

        # the executor spins the node: had it seen the subscription, its callback would raise AssertionError here
        assert _spin_until(ctx, node, lambda: bool(got), take), "no message taken through Subscription.handle"
        data, info = got[0]
        assert isinstance(data, bytes), f"take_message(msg_type, True) gives {type(data).__name__}, not CDR bytes"
        assert list(deserialize_message(data, Float64MultiArray).data) == [1.5, -2.0]
        assert {"received_timestamp", "publication_sequence_number"} <= set(info), (
            f"take_message's message info changed: {sorted(info)}")
        reader.destroy()
    finally:
        node.destroy_node()


def test_a_clock_rclpy_cannot_take_is_dropped_with_one_warning(context: tuple[Context, list[str]],
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    from rclpy.parameter import Parameter
    from rclpy.time_source import TimeSource
    from rosgraph_msgs.msg import Clock

    monkeypatch.setattr(TimeSource, "clock_callback", TimeSource.clock_callback)  # restored after the test
    rclpy_private.guard_clock_messages()
    assert getattr(TimeSource.clock_callback, "_smc_guarded", False)
    ctx, _ = context
    node = _node(ctx, "clocked", parameter_overrides=[Parameter("use_sim_time", value=True)])
    try:
        source = TimeSource(node=node)
        assert hasattr(source, "_node_weak_ref"), (
            "rclpy's TimeSource._node_weak_ref is gone: smc_msgs_py.rclpy_private.guard_clock_messages cannot find "
            "the node that warns")
        source.ros_time_is_active = True  # subscribes to /clock with source.clock_callback
        pub = node.create_publisher(Clock, "/clock", 10)
        bad = Clock()
        bad.clock.sec = -5  # a clock of 2^32 - 5 s as int32: rclpy's Time refuses it (ValueError)
        warned = _spin_until(ctx, node, lambda: getattr(source, "_smc_warned", False), lambda: pub.publish(bad))
        assert warned, ("the /clock subscription of a TimeSource no longer calls TimeSource.clock_callback: "
                        "smc_msgs_py.rclpy_private.guard_clock_messages does not reach it")
    finally:
        node.destroy_node()


PRIVATE_USES = re.compile(r"\.(_parameter_overrides|_subscriptions|_node_weak_ref|take_message)\b")


def test_rclpy_internals_are_named_in_one_module() -> None:
    users = sorted({str(f.relative_to(ROOT)) for pkg in ("smc_msgs_py", "smc_plant_sim", "smc_control")
                    for f in (ROOT / pkg / pkg).rglob("*.py") if PRIVATE_USES.search(f.read_text())})
    assert users == ["smc_msgs_py/smc_msgs_py/rclpy_private.py"]


def test_a_reader_destroyed_while_its_node_spins_leaves_no_handle_behind(context: tuple[Context, list[str]]) -> None:
    """A destroyed LatestReader takes its QoS event handlers out of the node's waitables (as
    ``Node.destroy_subscription`` does): an executor spinning the node would otherwise use destroyed handles."""
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Float64MultiArray

    from smc_msgs_py.spinning import LatestReader

    ctx, _ = context
    node = _node(ctx, "destroyed_reader")
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        reader = LatestReader(node, Float64MultiArray, "private_api_destroyed",
                              QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        handlers = list(reader.sub.event_handlers)
        assert handlers, "the subscription has no QoS event handler: nothing for destroy() to take out"
        ex.spin_once(timeout_sec=0.01)
        reader.destroy()
        left = [w for w in node.waitables if w in handlers]
        assert not left, f"{len(left)} event handler(s) of a destroyed reader still in the node's waitables"
        for _ in range(5):
            ex.spin_once(timeout_sec=0.01)  # raised InvalidHandle while the handlers stayed
    finally:
        ex.remove_node(node)
        ex.shutdown()
        node.destroy_node()
