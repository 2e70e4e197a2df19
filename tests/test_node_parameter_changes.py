"""A parameter change reaches the plant and reference nodes through one check: the plant validates its parameter
set once, the reference builds the new trajectory once (in-process nodes, their own ROS domain)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest


@pytest.fixture
def ros(fresh_domain_id: int) -> Iterator[None]:
    import rclpy

    rclpy.init(domain_id=fresh_domain_id)
    try:
        yield
    finally:
        rclpy.try_shutdown()


def _counting(calls: list[dict[str, Any]], real: Any) -> Any:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        calls.append(kwargs)
        return real(*args, **kwargs)
    return wrapper


def test_the_plant_checks_a_change_once_and_puts_it_in_force(ros: None, monkeypatch: pytest.MonkeyPatch) -> None:
    from rclpy.parameter import Parameter

    from smc_plant_sim.nodes import plant_node

    calls: list[dict[str, Any]] = []
    monkeypatch.setattr(plant_node, "replace", _counting(calls, plant_node.replace))
    node = plant_node.PlantNode()
    try:
        (result,) = node.set_parameters([Parameter("temperature_c", value=80.0)])
        assert result.successful, result.reason
        assert calls == [{"temperature_c": 80.0}]  # the cross-field rules ran once
        assert node.get_parameter("temperature_c").value == 80.0
        (result,) = node.set_parameters([Parameter("command_timeout_s", value=0.2)])
        assert result.successful and node.loop.command_timeout_s == 0.2 and len(calls) == 1
        (result,) = node.set_parameters([Parameter("command_timeout_s", value=5.0)])  # out of range: refused
        assert not result.successful and "command_timeout_s" in result.reason
        assert node.loop.command_timeout_s == 0.2 and node.get_parameter("command_timeout_s").value == 0.2
    finally:
        node.destroy_node()


def test_the_reference_builds_a_changed_trajectory_once(ros: None, monkeypatch: pytest.MonkeyPatch) -> None:
    from rclpy.parameter import Parameter

    from smc_plant_sim.nodes import reference_node

    calls: list[dict[str, Any]] = []
    monkeypatch.setattr(reference_node, "build_trajectory", _counting(calls, reference_node.build_trajectory))
    node = reference_node.ReferenceNode()
    try:
        assert len(calls) == 1  # at start
        (result,) = node.set_parameters([Parameter("time_scale", value=2.0)])
        assert result.successful, result.reason
        assert len(calls) == 2 and node.trajectory.params.time_scale == 2.0  # type: ignore[attr-defined]
        assert node.cache.trajectory is node.trajectory
        (result,) = node.set_parameters([Parameter("horizon_s", value=0.5)])
        assert result.successful and len(calls) == 2  # not a trajectory field: nothing rebuilt
    finally:
        node.destroy_node()
