"""Parameters: a parameters YAML with an unknown or invalid entry is refused at start-up with a message naming
it; on a running controller, cross-field rules are checked together and a refused change leaves every
parameter exactly as it was."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from smc_control.runtime.processes import NodeProcess, start_node, stop_processes, write_params_file

CONTROLLER = "smc_control.nodes.controller_node"
PLANT = "smc_plant_sim.nodes.plant_node"

BAD_FILES: list[tuple[str, str, dict[str, Any], str]] = [
    ("controller", CONTROLLER, {"super_twisting.k3": 5.0}, "super_twisting.k3"),
    ("controller", CONTROLLER, {"super_twisting.k1": -5.0}, "super_twisting.k1"),
    ("controller", CONTROLLER, {"lambda_per_s": "fast"}, "lambda_per_s"),
    ("controller", CONTROLLER, {"surface": "s3"}, "surface"),
    ("plant", PLANT, {"command_timeout_s": 0.0}, "command_timeout_s"),
    ("plant", PLANT, {"comand_timeout_s": 0.1}, "comand_timeout_s"),
]


def test_parameter_files_with_unknown_or_invalid_entries_are_refused_at_start_up(tmp_path: Path,
                                                                                 fresh_domain_id: int) -> None:
    procs: list[tuple[NodeProcess, str]] = []
    for k, (node, module, values, name) in enumerate(BAD_FILES):
        run = tmp_path / f"run{k}"
        run.mkdir()
        params = write_params_file(run / "params.yaml", {node: values})
        procs.append((start_node(node, module, run_dir=run, params_file=params, domain_id=fresh_domain_id), name))
    try:
        for proc, name in procs:
            assert proc.wait(60.0), f"{proc.name} with a bad {name} kept running"
            proc.close_log()
            text = proc.log_path.read_text(errors="replace")
            assert proc.returncode == 2, (proc.returncode, text[-2000:])
            assert name in text and "Traceback" not in text, text[-2000:]
    finally:
        stop_processes([p for p, _ in procs])


@pytest.fixture
def controller(tmp_path: Path, fresh_domain_id: int) -> Any:
    from smc_control.runtime.experiment import _Monitor

    proc = start_node("controller", CONTROLLER, run_dir=tmp_path, domain_id=fresh_domain_id)
    mon = _Monitor(fresh_domain_id)
    try:
        yield mon
    finally:
        mon.close()
        stop_processes([proc])


def _set_atomically(mon: Any, values: dict[str, Any]) -> tuple[bool, str]:
    """One SetParametersAtomically call (all taken or none): the on-set callback sees them together."""
    import time

    from rcl_interfaces.srv import SetParametersAtomically
    from rclpy.parameter import Parameter

    client = mon.node.create_client(SetParametersAtomically, "/controller/set_parameters_atomically")
    deadline = time.monotonic() + 60.0
    while not client.service_is_ready():
        assert time.monotonic() < deadline
        mon.executor.spin_once(timeout_sec=0.05)
    future = client.call_async(SetParametersAtomically.Request(
        parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]))
    while not future.done():
        assert time.monotonic() < deadline
        mon.executor.spin_once(timeout_sec=0.05)
    mon.node.destroy_client(client)
    result = future.result().result
    return bool(result.successful), str(result.reason)


def _all(mon: Any) -> dict[str, Any]:
    from smc_control.nodes.controller_node import controller_parameter_specs

    names = sorted(controller_parameter_specs("egr", "s2")[0])
    return mon.get_parameters("controller", names, timeout_s=60.0)


def test_rejected_changes_leave_the_controller_exactly_as_it_was(controller: Any) -> None:
    mon = controller
    before = _all(mon)
    assert before["twisting.r1"] > before["twisting.r2"] > 0.0
    r1, r2 = before["twisting.r1"], before["twisting.r2"]
    refused = [
        {"twisting.r1": r2 * 0.5},  # r1 below r2: refused although twisting is not the law in force
        {"twisting.r1": r2 * 0.5, "twisting.r2": r1 * 2.0},  # each in range, together wrong
        {"law": "twisting", "twisting.r2": r1 * 1.5},  # switching to it with bad gains
        {"lambda_per_s": -1.0},
        {"lambda_per_s": "fast"},
        {"period_s": 0.002},  # read-only
        {"law": "twisting", "super_twisting.k1": -1.0},  # one bad value spoils the whole call
    ]
    for values in refused:
        ok, reason = _set_atomically(mon, values)
        assert not ok, values
        assert reason, values  # the refusal says why
        assert _all(mon) == before, values
    ok, reason = _set_atomically(mon, {"twisting.r1": r2 * 0.5})
    assert "r1" in reason and "r2" in reason, reason
    # a valid change of both together is taken (and r1 > r2 > 0 still holds)
    ok, reason = _set_atomically(mon, {"twisting.r1": r1 * 3.0, "twisting.r2": r1 * 2.0})
    assert ok, reason
    after = _all(mon)
    assert after["twisting.r1"] == r1 * 3.0 and after["twisting.r2"] == r1 * 2.0
    assert {k: v for k, v in after.items() if not k.startswith("twisting.")} == {
        k: v for k, v in before.items() if not k.startswith("twisting.")}
