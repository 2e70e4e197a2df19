"""A parameter change on the controller node builds its candidate law once: validated, then installed as built."""

from __future__ import annotations

from typing import Any

import pytest


def test_a_gain_change_builds_the_law_once_and_a_refused_one_keeps_the_old(monkeypatch: pytest.MonkeyPatch,
                                                                             fresh_domain_id: int) -> None:
    import rclpy
    from rclpy.parameter import Parameter

    import smc_control.controller_loop as cl
    import smc_control.nodes.controller_node as cn

    built: list[Any] = []
    real = cl.build_law

    def counting(*args: Any) -> Any:
        law = real(*args)
        built.append(law)
        return law

    monkeypatch.setattr(cl, "build_law", counting)
    rclpy.init(domain_id=fresh_domain_id)
    try:
        node = cn.ControllerNode()
        try:
            assert node.law.name == "super_twisting"
            built.clear()
            result = node.set_parameters([Parameter("super_twisting.k1", Parameter.Type.DOUBLE, 200.0)])
            assert result[0].successful
            assert len(built) == 1 and node.law is built[0]  # the candidate validated is the law installed
            assert node.law.params.k1 == 200.0
            refused = node.set_parameters([Parameter("super_twisting.k1", Parameter.Type.DOUBLE, -1.0)])
            assert not refused[0].successful and "k1" in refused[0].reason
            assert node.law is built[0] and node.law.params.k1 == 200.0
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown()
