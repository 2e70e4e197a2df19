"""The resend rule over rclpy's AsyncParameterClient, against a fake client whose requests can be lost."""

from __future__ import annotations

import time
from typing import Any

from smc_control.runtime.param_client import RESEND_AFTER_S, ParameterClient


class _Future:
    def __init__(self) -> None:
        self.answer: Any = None
        self.cancelled = False

    def done(self) -> bool:
        return self.answer is not None or self.cancelled

    def result(self) -> Any:
        return self.answer

    def cancel(self) -> None:
        if self.answer is None:
            self.cancelled = True


class _LossyClient:
    """An AsyncParameterClient whose first ``lose`` requests are never answered; the rest are answered when the
    executor next spins (``late``: request 0 is answered once request 1 has gone out; ``lose_sets``: a set that
    sets something is never answered)."""

    def __init__(self, lose: int = 0, late: bool = False, lose_sets: bool = False) -> None:
        self.lose = lose
        self.late = late
        self.lose_sets = lose_sets
        self.sent: list[tuple[str, Any, _Future]] = []

    def services_are_ready(self) -> bool:
        return True

    def _send(self, service: str, payload: Any) -> _Future:
        future = _Future()
        self.sent.append((service, payload, future))
        return future

    def list_parameters(self) -> _Future:
        return self._send("list", None)

    def get_parameters(self, names: list[str]) -> _Future:
        return self._send("get", names)

    def describe_parameters(self, names: list[str]) -> _Future:
        return self._send("describe", names)

    def set_parameters(self, parameters: list[Any]) -> _Future:
        return self._send("set", parameters)

    def serve(self) -> None:
        for i, (service, payload, future) in enumerate(self.sent):
            if future.done() or i < self.lose or (self.late and i == 0 and len(self.sent) < 2):
                continue
            if self.lose_sets and service == "set" and payload:
                continue
            future.answer = (service, payload, i)


class _Executor:
    def __init__(self, client: _LossyClient) -> None:
        self.client = client

    def spin_once(self, timeout_sec: float) -> None:
        time.sleep(timeout_sec)
        self.client.serve()


def _params(client: _LossyClient) -> ParameterClient:
    return ParameterClient(client, _Executor(client))  # type: ignore[arg-type]


def test_a_lost_read_is_sent_again_and_the_answer_returned() -> None:
    fake = _LossyClient(lose=1)
    answer = _params(fake).get(["gain"], timeout_s=5.0)
    assert answer == ("get", ["gain"], 1)
    assert [s for s, _, _ in fake.sent] == ["get", "get"]


def test_a_late_answer_to_an_earlier_request_is_taken() -> None:
    fake = _LossyClient(late=True)
    assert _params(fake).list(timeout_s=5.0) == ("list", None, 0)
    assert len(fake.sent) == 2  # answered together: the first request sent wins


def test_a_set_goes_out_once_after_an_empty_set_is_answered() -> None:
    fake = _LossyClient(lose=2)  # two empty probes lost
    answer = _params(fake).set(["p"], timeout_s=5.0)
    assert [(s, p) for s, p, _ in fake.sent] == [("set", []), ("set", []), ("set", []), ("set", ["p"])]
    assert answer == ("set", ["p"], 3)


def test_no_answer_is_none_after_the_timeout_and_nothing_stays_pending() -> None:
    fake = _LossyClient(lose=100)
    timeout_s = 4 * RESEND_AFTER_S
    assert _params(fake).describe(["gain"], timeout_s=timeout_s) is None
    # sent at 0, 0.25 and 0.75 s (the wait doubles), never again before the timeout; each one dropped
    assert len(fake.sent) == 3 and all(f.cancelled for _, _, f in fake.sent)


def test_an_unanswered_set_is_not_sent_again() -> None:
    fake = _LossyClient(lose_sets=True)
    assert _params(fake).set(["p"], timeout_s=4 * RESEND_AFTER_S) is None
    assert [(s, p) for s, p, _ in fake.sent] == [("set", []), ("set", ["p"])]
