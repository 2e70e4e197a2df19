"""Parameters: a parameters file as ROS reads it (undeclared keys ignored with one warning naming them, a wrong
type or an out-of-range value refused at start-up with exit 2, naming it); on a running controller, cross-field
rules are checked together and a refused change leaves every parameter exactly as it was; ``ros2 param dump`` of
every node loads back unchanged, and rclpy's own parameters can be set as on any ROS node.

The ``ros2`` command each test stands for is named in its docstring (no ros2cli here: the same service calls
through rclpy)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import smc_in_process

from smc_control.runtime.processes import NodeProcess, start_node, stop_processes, write_params_file

CONTROLLER = "smc_control.nodes.controller_node"
PLANT = "smc_plant_sim.nodes.plant_node"
REFERENCE = "smc_plant_sim.nodes.reference_node"
RECORDER = "smc_control.nodes.recorder_node"

BAD_FILES: list[tuple[str, str, dict[str, Any], str]] = [
    ("controller", CONTROLLER, {"super_twisting.k1": -5.0}, "super_twisting.k1"),
    ("controller", CONTROLLER, {"lambda_per_s": "fast"}, "lambda_per_s"),
    ("controller", CONTROLLER, {"surface": "s3"}, "surface"),
    ("plant", PLANT, {"command_timeout_s": 0.0}, "command_timeout_s"),
]


def _start_with_file(tmp_path: Path, k: int, node: str, module: str, text: str, domain: int) -> NodeProcess:
    run = tmp_path / f"run{k}"
    run.mkdir()
    (run / "params.yaml").write_text(text)
    return start_node(node, module, run_dir=run, params_file=run / "params.yaml", domain_id=domain)


def test_parameter_files_with_invalid_entries_are_refused_at_start_up(tmp_path: Path, fresh_domain_id: int) -> None:
    """Stands for ``ros2 run smc_control controller --ros-args --params-file bad.yaml``: exit 2, one line naming
    the parameter, no traceback."""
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


UNDECLARED = """/**:
  ros__parameters:
    use_sim_time: false
    gain_everywhere: 1.0
/plant:
  ros__parameters:
    comand_timeout_s: 0.1
/controller:
  ros__parameters:
    super_twisting: {k3: 5.0}
/reference:
  ros__parameters:
    horizon: 0.5
/recorder:
  ros__parameters:
    bag_pth: nowhere
"""


def test_keys_a_node_does_not_declare_are_ignored_with_one_warning_naming_them(tmp_path: Path,
                                                                              fresh_domain_id: int) -> None:
    """Stands for ``ros2 run <pkg> <node> --ros-args --params-file f.yaml`` with a ``/**`` section and misspelt
    keys: every node (the recorder too) runs, and warns once, naming the keys it ignores."""
    expected = {"plant": ("comand_timeout_s", PLANT), "controller": ("super_twisting.k3", CONTROLLER),
                "reference": ("horizon", REFERENCE), "recorder": ("bag_pth", RECORDER)}
    procs = {node: _start_with_file(tmp_path, k, node, module, UNDECLARED, fresh_domain_id)
             for k, (node, (_, module)) in enumerate(expected.items())}
    try:
        deadline = time.monotonic() + 90.0
        pending = set(procs)
        while pending and time.monotonic() < deadline:
            for node in list(pending):
                assert procs[node].alive(), procs[node].log_tail()
                text = procs[node].log_path.read_text(errors="replace")
                if "ignoring parameter(s)" in text:
                    pending.discard(node)
            time.sleep(0.2)
        assert not pending, {n: procs[n].log_tail() for n in pending}
        for node, (key, _) in expected.items():
            lines = [ln for ln in procs[node].log_path.read_text().splitlines() if "ignoring parameter(s)" in ln]
            assert len(lines) == 1 and key in lines[0] and "gain_everywhere" in lines[0], lines
            assert "use_sim_time" not in lines[0]
    finally:
        codes = stop_processes(list(procs.values()))
    assert all(c == 0 for c in codes.values()), codes
    assert not (tmp_path / "run3" / "nowhere").exists()


@pytest.fixture
def controller(tmp_path: Path, fresh_domain_id: int) -> Any:
    from smc_control.runtime.monitor import _Monitor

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
    from smc_control.controller_schema import controller_parameter_specs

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


def _call(mon: Any, srv_type: Any, name: str, request: Any, timeout_s: float = 60.0) -> Any:
    client = mon.node.create_client(srv_type, name)
    deadline = time.monotonic() + timeout_s
    try:
        while not client.service_is_ready():
            assert time.monotonic() < deadline, f"{name} never appeared"
            mon.executor.spin_once(timeout_sec=0.05)
        future = client.call_async(request)
        while not future.done():
            assert time.monotonic() < deadline, f"{name} never answered"
            mon.executor.spin_once(timeout_sec=0.05)
        return future.result()
    finally:
        mon.node.destroy_client(client)


def _dump(mon: Any, node: str) -> dict[str, Any]:
    """What ``ros2 param dump /NODE`` does: ListParameters, then GetParameters of every name (typed values)."""
    from rcl_interfaces.srv import GetParameters, ListParameters

    names = sorted(_call(mon, ListParameters, f"/{node}/list_parameters", ListParameters.Request()).result.names)
    values = _call(mon, GetParameters, f"/{node}/get_parameters", GetParameters.Request(names=names)).values
    return dict(zip(names, values, strict=True))


def _plain(value: Any) -> Any:
    from rclpy.parameter import parameter_value_to_python

    out = parameter_value_to_python(value)
    return (int(value.type), list(out) if isinstance(out, (list, tuple)) or hasattr(out, "tolist") else out)


NODES = {"plant": PLANT, "controller": CONTROLLER, "reference": REFERENCE, "recorder": RECORDER}


@pytest.fixture
def four_nodes(tmp_path: Path, fresh_domain_id: int) -> Any:
    from smc_control.runtime.monitor import _Monitor

    procs = [start_node(n, m, run_dir=tmp_path / n, domain_id=fresh_domain_id) for n, m in NODES.items()]
    mon = _Monitor(fresh_domain_id)
    try:
        yield mon
    finally:
        mon.close()
        stop_processes(procs)


def test_param_dump_of_every_node_loads_back_unchanged(four_nodes: Any) -> None:
    """Stands for ``ros2 param dump /NODE > f.yaml`` then ``ros2 param load /NODE f.yaml`` (one SetParameters
    with every dumped parameter, as ros2cli sends it) and a second dump, for plant, controller, reference and
    recorder: every parameter has a value (``ros2 param get /recorder topics`` is set), every parameter that is
    not read-only is set successfully, the only refusals are rclpy's own 'read-only' ones (as on any ROS node),
    and the second dump equals the first."""
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import DescribeParameters, SetParameters

    mon = four_nodes
    for node in NODES:
        first = _dump(mon, node)
        assert first and all(v.type != ParameterType.PARAMETER_NOT_SET for v in first.values()), node
        described = _call(mon, DescribeParameters, f"/{node}/describe_parameters",
                          DescribeParameters.Request(names=list(first))).descriptors
        read_only = {d.name for d in described if d.read_only}
        request = SetParameters.Request(parameters=[ParameterMsg(name=k, value=v) for k, v in first.items()])
        results = _call(mon, SetParameters, f"/{node}/set_parameters", request).results
        for name, result in zip(first, results, strict=True):
            if name in read_only:
                assert not result.successful and "read-only" in result.reason, (node, name, result.reason)
            else:
                assert result.successful, (node, name, result.reason)
        second = _dump(mon, node)
        assert {k: _plain(v) for k, v in second.items()} == {k: _plain(v) for k, v in first.items()}, node
    # loading changed nothing: no law switch, and the reference still waits for its origin
    assert mon.get_parameters("reference", ["start_time_ns"], timeout_s=60.0)["start_time_ns"] == 0


def test_use_sim_time_can_be_set_on_every_node(four_nodes: Any) -> None:
    """Stands for ``ros2 param set /NODE use_sim_time true`` (and back to false): accepted by the reference and the
    recorder, as by any ROS node, where it used to answer 'unknown parameter'; the plant and the controller, whose
    loop and stamps run on their clock, keep it fixed while they run and say so (tests/test_use_sim_time.py), and
    accept the value in force."""
    mon = four_nodes
    for node in NODES:
        answer = mon.set_parameters(node, {"use_sim_time": True}, timeout_s=60.0)
        if node in ("plant", "controller"):
            assert not answer[0][0] and "use_sim_time is fixed" in answer[0][1], (node, answer)
            assert mon.set_parameters(node, {"use_sim_time": False}, timeout_s=60.0) == [(True, "")], node
            continue
        assert answer == [(True, "")], node
        assert mon.get_parameters(node, ["use_sim_time"], timeout_s=60.0) == {"use_sim_time": True}
        assert mon.set_parameters(node, {"use_sim_time": False}, timeout_s=60.0) == [(True, "")], node




@pytest.mark.parametrize(("text", "message"), [
    (None, "cannot be read"),
    ("/plant:\n  ros__parameters: {rate_hz: [1, 2\n", "not valid YAML"),
    ("/plnt:\n  ros__parameters: {rate_hz: 500.0}\n", "/plnt name no node of the experiment"),
    ("/controller:\n  ros__parameters: {lambda_per_s: fast}\n", "lambda_per_s"),
    ("/controller:\n  ros__parameters: {super_twisting: {k1: -5.0}}\n", "super_twisting.k1"),
    ("/plant:\n  ros__parameters: {command_timeout_s: 1}\n", "is an integer; the node declares a double"),
])
def test_smc_run_refuses_a_bad_params_file_with_one_line(tmp_path: Path, text: str | None, message: str) -> None:
    """Stands for ``ros2 launch ... --params-file f.yaml`` / ``ros2 run ... --params-file`` with a missing file,
    broken YAML, a misspelt node section, a wrong type or an out-of-range value: ``smc run --params-file`` exits
    2 with one line before starting anything."""
    path = tmp_path / "p.yaml"
    if text is not None:
        path.write_text(text)
    done = smc_in_process("run", "--bag", str(tmp_path / "b"), "--params-file", str(path))
    assert done.returncode == 2, done.stdout + done.stderr
    err = done.stderr.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert not (tmp_path / "b").exists()


def test_smc_run_takes_a_params_file_and_warns_about_undeclared_keys(shared_smc_run: dict[str, Any]) -> None:
    """Stands for ``ros2 launch smc_control egr_benchmark.launch.py`` with a params file of ``/**`` and node
    sections (conftest.py's shared run): the values reach the nodes (read back from the bag's parameter events and
    the controller's own log), the undeclared key is named in one warning, and the run completes."""
    done = shared_smc_run["done"]
    assert done.returncode == 0, done.stdout + done.stderr
    warnings = [ln for ln in done.stderr.splitlines() if "gain_everywhere" in ln]
    assert len(warnings) == 4 and all("warning" in ln for ln in warnings), done.stderr  # one per node
    params = (shared_smc_run["run_dir"] / "params.yaml").read_text()
    assert "super_twisting.k1: 150.0" in params
    log = (shared_smc_run["run_dir"] / "logs" / "controller.log").read_text()
    assert "ignoring parameter(s) gain_everywhere" in log
    from smc_control.runtime import results

    state = results.read_state(shared_smc_run["bag"])  # the law reports its gains in every record
    gains = [k for k in state.fields if k.startswith("gain:")]
    assert "gain:k1" in state.fields and np.all(state["gain:k1"] == 150.0), gains
