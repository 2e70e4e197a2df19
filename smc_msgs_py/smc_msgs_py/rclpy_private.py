"""Every use of rclpy that goes past its public API, each behind one function that names what it relies on and why.

rclpy may change these in any release without notice. tests/test_private_apis_ros.py checks each against the
installed rclpy and fails naming the attribute if an upgrade removes or changes one; nothing else in the product
touches an underscore attribute of an rclpy object.

==================================  =====================================================  =====================
what                                 rclpy internal                                         used by
==================================  =====================================================  =====================
:func:`parameter_overrides`          ``Node._parameter_overrides``                          unknown override check
:func:`hide_from_executor`           ``Node._subscriptions``                                ``LatestReader``
:func:`take_raw`                     ``Subscription.handle.take_message`` (C binding)       ``LatestReader``
:func:`guard_clock_messages`         ``TimeSource.clock_callback``, ``._node_weak_ref``     every node's main
==================================  =====================================================  =====================
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["guard_clock_messages", "hide_from_executor", "parameter_overrides", "take_raw"]


def parameter_overrides(node: Any) -> Mapping[str, Any]:
    """The parameters given to ``node`` at start-up (``--ros-args -p``, the node's entries of a parameters file,
    ``/**`` included), declared or not: ``Node._parameter_overrides`` (name -> ``Parameter``).

    Why: rclpy has no public way to list the overrides a node never declares (``get_parameters`` and
    ``list_parameters`` see declared parameters only), and those are what :mod:`smc_msgs_py.param_check` warns
    about (a misspelt gain would otherwise run silently with its default). Without the attribute, no override is
    seen (no warning; start-up goes on)."""
    return getattr(node, "_parameter_overrides", {}) or {}


def hide_from_executor(node: Any, subscription: Any) -> None:
    """Take ``subscription`` out of ``Node._subscriptions``, the list an executor walks for the node's work: no
    executor runs it from then on, the DDS reader stays matched (``smc_msgs_py.spinning.LatestReader`` takes its
    messages itself). rclpy has no public way to keep a subscription away from an executor that spins its node
    (callback groups do not do it for the EventsExecutor). ``node.destroy_subscription`` no longer finds it
    afterwards: destroy it with ``subscription.destroy()``."""
    node._subscriptions.remove(subscription)


def take_raw(subscription: Any, msg_type: Any) -> tuple[bytes, dict[str, Any]] | None:
    """The newest message of ``subscription`` not taken yet, as (CDR bytes, message info), or None:
    ``Subscription.handle.take_message(msg_type, True)``, the C binding's take that rclpy's executors call for a
    subscription that is ready (``rclpy.executors``). ``handle`` is public; its ``take_message`` is the binding's
    (``rclpy._rclpy_pybind11``), with no public Python counterpart for a subscription no executor runs. The info
    has ``received_timestamp`` (ns, system clock) and ``publication_sequence_number``."""
    with subscription.handle:
        got = subscription.handle.take_message(msg_type, True)
    if got is None:
        return None
    return got[0], got[1]


def guard_clock_messages() -> None:
    """Make every node of this process drop a ``/clock`` message rclpy cannot take as a time, with a warning.

    rclpy's ``TimeSource.clock_callback`` raises ValueError for negative seconds (a clock of 4e9 s wraps to a
    negative ``int32`` in ``builtin_interfaces/Time``); raised in the executor, that ended every node of the process
    at once (a composed lockstep bench closed no bag). Whose /clock it was is the run's monitor's business
    (docs/safety.md); a node keeps the time it had. Patches the class once, before any node subscribes to /clock.

    Relies on two internals: ``TimeSource.clock_callback`` being the callback of the ``/clock`` subscription a time
    source creates when ``use_sim_time`` is set (it is looked up on the instance at that moment, so patching the
    class reaches every node created afterwards), and ``TimeSource._node_weak_ref`` (a weak reference to the node
    the source is attached to, None when detached: the node whose logger warns).
    """
    from rclpy.time_source import TimeSource

    original = TimeSource.clock_callback
    if getattr(original, "_smc_guarded", False):
        return

    def clock_callback(self: Any, msg: Any) -> None:
        try:
            original(self, msg)
        except ValueError as err:
            node = self._node_weak_ref() if self._node_weak_ref is not None else None
            if node is not None and not getattr(self, "_smc_warned", False):
                self._smc_warned = True
                node.get_logger().warning(f"/clock message refused ({err}: sec {msg.clock.sec}); the node keeps "
                                          "its time (reported once)")

    clock_callback._smc_guarded = True  # type: ignore[attr-defined]
    TimeSource.clock_callback = clock_callback  # type: ignore[method-assign]
