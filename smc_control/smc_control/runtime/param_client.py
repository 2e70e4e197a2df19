"""Calls to one node's parameter services: rclpy's ``AsyncParameterClient`` with a bounded wait and a resend.

``AsyncParameterClient`` sends each request once and leaves the waiting to its caller; its
``wait_for_services`` sleeps in steps of 0.25 s without spinning. This wrapper adds the two things the project
needs, both on a loaded machine:

- readiness is polled every 20 ms while the caller's executor spins (the caller's subscriptions keep being
  served meanwhile);
- "ready" is what the graph shows this side: the server's request reader may not have matched this client's
  writer yet, nor its reply writer this client's reader, and a request or a reply sent then is lost (more often
  on a loaded machine). So a request that changes nothing (list, describe, get) is sent again while it has no
  answer, after 0.25 s, then 0.5 s, 1 s, ...; every request sent stays pending and the first answer wins. A set
  is sent once, after an empty set (rclpy sets nothing for it and publishes no parameter event) has had its
  answer, which proves both paths.

Each method returns the service's response, or None when no answer came within ``timeout_s``; the caller says
what that means (``smc param`` exits 1, the experiment raises).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rclpy.executors import Executor
    from rclpy.parameter_client import AsyncParameterClient
    from rclpy.task import Future

__all__ = ["POLL_S", "RESEND_AFTER_S", "ParameterClient"]

POLL_S = 0.02
"""How often readiness and answers are looked at (s)."""

RESEND_AFTER_S = 0.25
"""A request that changes nothing and has no answer after this long is sent again (then after twice as long)."""


class ParameterClient:
    """One node's parameter services: ``client`` (``AsyncParameterClient(node, remote)``) made by a node that
    ``executor`` spins."""

    def __init__(self, client: AsyncParameterClient, executor: Executor) -> None:
        self.client = client
        self.executor = executor

    def _spin(self, seconds: float) -> None:
        self.executor.spin_once(timeout_sec=max(0.0, min(POLL_S, seconds)))

    def ready(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for the node's parameter services; False if they did not appear."""
        deadline = time.monotonic() + timeout_s
        while not self.client.services_are_ready():
            left = deadline - time.monotonic()
            if left <= 0.0:
                return False
            self._spin(left)
        return True

    def _answer(self, send: Callable[[], Future], timeout_s: float, resend: bool = True) -> Any:
        """The first answer to ``send()`` (sent again as the module docstring says), or None after ``timeout_s``."""
        now = time.monotonic()
        deadline = now + timeout_s
        wait = RESEND_AFTER_S
        resend_at = now + wait if resend else deadline
        futures = [send()]
        try:
            while True:
                done = next((f for f in futures if f.done() and f.result() is not None), None)
                if done is not None:
                    return done.result()
                now = time.monotonic()
                if now >= deadline:
                    return None
                if now >= resend_at:
                    futures.append(send())
                    wait *= 2.0
                    resend_at = now + wait
                self._spin(min(deadline, resend_at) - now)
        finally:
            for future in futures:  # the unanswered requests are dropped (a late reply is ignored)
                future.cancel()

    def list(self, timeout_s: float) -> Any:
        """``ListParameters`` response (every name), or None."""
        return self._answer(self.client.list_parameters, timeout_s)

    def describe(self, names: Sequence[str], timeout_s: float) -> Any:
        """``DescribeParameters`` response, or None."""
        return self._answer(lambda: self.client.describe_parameters(list(names)), timeout_s)

    def get(self, names: Sequence[str], timeout_s: float) -> Any:
        """``GetParameters`` response, or None."""
        return self._answer(lambda: self.client.get_parameters(list(names)), timeout_s)

    def set(self, parameters: Sequence[ParameterMsg], timeout_s: float) -> Any:
        """``SetParameters`` response (one result per parameter, in order), or None: sent once, after the probe."""
        if self._answer(lambda: self.client.set_parameters([]), timeout_s) is None:
            return None
        return self._answer(lambda: self.client.set_parameters(list(parameters)), timeout_s, resend=False)
