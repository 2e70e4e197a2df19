"""The live view's parameters panel: the bench nodes' parameters read and set through their parameter services
(:class:`ParameterBridge`), and the Foxglove server's callbacks that serve them (:class:`PanelListener`).

Names are ``NODE.NAME`` (:func:`smc_control.live.split_parameter`). A set is a real ``SetParameters`` call to the
node (rclpy's ``AsyncParameterClient``), so the node's own checks decide (ranges, choices, read-only,
``lock_safety``, the law built once and switched bumplessly: :class:`smc_msgs_py.ros_params.ParameterHost`), a
refusal comes back with the node's reason and every old value stays, and an accepted change is a parameter
event like any ``ros2 param set``, which the recorder records.

The Foxglove server calls the panel from its own threads while the live node's executor spins in the main one, so
the calls go through a private rclpy context with its own node and executor, one call at a time (a lock). A call
that changes nothing (list, get, and an empty set that proves the set service's request and reply paths before a
real set, as ``smc param`` does) is sent again every :data:`RESEND_S` until answered; each waits at most
``timeout_s``. :meth:`close` first makes a call in flight give up (it is refused, ParameterError), then waits for
it: the server's threads never spin an executor that is being shut down.
"""

from __future__ import annotations

import functools
import os
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import foxglove
import rclpy
from foxglove.websocket import ServerListener
from rcl_interfaces.msg import ParameterType
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.signals import SignalHandlerOptions

from smc_control import live
from smc_control.live import PARAMETER_NODES, coerce, split_parameter
from smc_msgs_py.schema import ParameterError

__all__ = ["KIND_NAMES", "PanelListener", "ParameterBridge", "panel_parameter"]

RESEND_S = 0.5
ROS_OWN = ("use_sim_time", "start_type_description_service")
KIND_NAMES: dict[int, str] = {
    ParameterType.PARAMETER_BOOL: "bool", ParameterType.PARAMETER_INTEGER: "integer",
    ParameterType.PARAMETER_DOUBLE: "double", ParameterType.PARAMETER_STRING: "string",
    ParameterType.PARAMETER_BOOL_ARRAY: "bool array", ParameterType.PARAMETER_INTEGER_ARRAY: "integer array",
    ParameterType.PARAMETER_DOUBLE_ARRAY: "double array", ParameterType.PARAMETER_STRING_ARRAY: "string array",
}
"""The parameter types the panel shows (a byte array is left out)."""

Value = tuple[str, Any, str]
"""(``NODE.NAME``, value, kind name)."""


class ParameterBridge:
    """The parameters of ``nodes`` (relative names, resolved in ``namespace``)."""

    def __init__(self, namespace: str, nodes: Sequence[str] = PARAMETER_NODES, timeout_s: float = 2.0) -> None:
        self.timeout_s = timeout_s
        self.context = Context()
        rclpy.init(args=[], context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node(f"live_parameters_{os.getpid()}", namespace=namespace, context=self.context,
                         start_parameter_services=False, enable_rosout=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.clients = {n: AsyncParameterClient(self.node, n) for n in nodes}
        self.kinds: dict[str, str] = {}
        self.lock = threading.Lock()
        self.closing = threading.Event()

    def close(self) -> None:
        self.closing.set()
        with self.lock:  # a call in flight ends at its next spin
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
            self.context.try_shutdown()

    def _call(self, node: str, send: Callable[[AsyncParameterClient], Any], resend: bool = True) -> Any:
        """The answer of ``send(client)``, or ParameterError when the node does not answer in time."""
        client = self.clients[node]
        deadline = time.monotonic() + self.timeout_s
        futures: list[Any] = []
        next_send = 0.0
        try:
            while time.monotonic() < deadline:
                if self.closing.is_set():
                    raise ParameterError("live: the live node is stopping")
                done = next((f for f in futures if f.done() and f.result() is not None), None)
                if done is not None:
                    return done.result()
                if time.monotonic() >= next_send and client.services_are_ready() and (resend or not futures):
                    futures.append(send(client))
                    next_send = time.monotonic() + RESEND_S
                self.executor.spin_once(timeout_sec=0.02)
        finally:
            for f in futures:
                f.cancel()
        raise ParameterError(f"live: node {node} did not answer within {self.timeout_s:g} s")

    def _values(self, node: str, names: Sequence[str]) -> list[Value]:
        answer = self._call(node, lambda c: c.get_parameters(list(names)))
        out = []
        for name, value in zip(names, answer.values, strict=False):
            kind = KIND_NAMES.get(value.type)
            if kind is not None:
                self.kinds[f"{node}.{name}"] = kind
                python = parameter_value_to_python(value)
                out.append((f"{node}.{name}", python.tolist() if hasattr(python, "tolist") else python, kind))
        return out

    def get(self, names: Sequence[str]) -> list[Value]:
        """The values of ``names`` (``NODE.NAME``; none: every parameter of every node); a node that does not
        answer is left out of "every", and raises ParameterError when named."""
        with self.lock:
            if not names:
                out: list[Value] = []
                for node in self.clients:
                    try:
                        listed = self._call(node, lambda c: c.list_parameters()).result.names
                    except ParameterError:
                        continue
                    own = sorted(n for n in listed if n not in ROS_OWN and not n.startswith("qos_overrides."))
                    out += self._values(node, own)
                return out
            by_node: dict[str, list[str]] = {}
            for full in names:
                node, name = split_parameter(full, tuple(self.clients))
                by_node.setdefault(node, []).append(name)
            return [v for node, ns in by_node.items() for v in self._values(node, ns)]

    def set(self, changes: Sequence[tuple[str, Any]]) -> list[tuple[str, bool, str]]:
        """Set each (``NODE.NAME``, value) as the node declared it: (name, accepted, reason) each."""
        out = []
        for full, value in changes:
            try:
                node, name = split_parameter(full, tuple(self.clients))
                if full not in self.kinds:
                    self.get([full])
                if full not in self.kinds:
                    raise ParameterError(f"live: {full} is not a parameter of {node}")
                typed = coerce(full, value, self.kinds[full])
                with self.lock:
                    self._call(node, lambda c: c.set_parameters([]))
                    answer = self._call(node, functools.partial(_send_set, [Parameter(name, value=typed)]),
                                        resend=False)
                result = answer.results[0]
                out.append((full, bool(result.successful), str(result.reason)))
            except ParameterError as err:
                out.append((full, False, str(err)))
        return out


def _send_set(parameters: list[Parameter], client: AsyncParameterClient) -> Any:
    return client.set_parameters(parameters)


class PanelListener(ServerListener):
    """The server's callbacks (called from its threads) for a live node (:class:`smc_control.nodes.live_node.LiveNode`:
    its ``subscribers``, ``bridge``, ``set_limit``, ``faults`` and ``publish_status``): subscriptions counted,
    parameters through the bridge, at most :data:`smc_control.live.MAX_SETS_PER_S` sets a second."""

    def __init__(self, node: Any) -> None:
        self.node = node

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.node.subscribers[channel.id] = self.node.subscribers.get(channel.id, 0) + 1

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        self.node.subscribers[channel.id] = max(0, self.node.subscribers.get(channel.id, 0) - 1)

    def on_get_parameters(self, client: Any, param_names: list[str], request_id: str | None = None) -> list[Any]:
        try:
            return [panel_parameter(*v) for v in self.node.bridge.get(param_names)]
        except Exception as err:  # a refusal or a failure: said to the clients, never raised into the server
            self.node.publish_status([("parameters:get", live.ERROR, str(err))])
            return []

    def on_set_parameters(self, client: Any, parameters: list[Any], request_id: str | None = None) -> list[Any]:
        node = self.node
        try:
            if not node.set_limit.allow():
                text = f"more than {live.MAX_SETS_PER_S} parameter sets a second from the panel"
                results = [(p.name, False, text) for p in parameters]
            else:
                results = node.bridge.set([(p.name, p.get_value()) for p in parameters])
            for full, ok, reason in results:
                if not ok:
                    node.faults.count("panel:refused", f"{full} refused: {reason}")
                node.publish_status([(f"parameter:{full}", None if ok else live.ERROR,
                                      f"{full} refused: {reason or 'no reason given'}")])
            known = [full for full, _, _ in results if full in node.bridge.kinds]
            return [panel_parameter(*v) for v in node.bridge.get(known)] if known else []
        except Exception as err:  # as above
            node.publish_status([("parameters:set", live.ERROR, str(err))])
            return []


def panel_parameter(full: str, value: Any, kind: str) -> Any:
    """A panel parameter: a double keeps its type when its value is whole."""
    hint = {"double": foxglove.ParameterType.Float64, "double array": foxglove.ParameterType.Float64Array}.get(kind)
    return foxglove.Parameter(full, value=value, type=hint)
