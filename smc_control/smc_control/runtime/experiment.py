"""One experiment through the nodes: plant, reference, controller and recorder as processes, and a monitor.

:class:`Experiment` is what ``smc run`` and the integration tests drive::

    spec = ExperimentSpec(plant="egr", law="super_twisting", surface="s2", trajectory="egr_benchmark",
                          duration_s=12.0, bag=Path("runs/x/bag"))
    with Experiment(spec) as exp:      # validates, writes params.yaml, starts the processes
        exp.wait_for_origin()          # the reference node fixed the experiment time origin
        exp.wait_until(spec.duration_s + 0.1)
        exp.set_parameters("controller", {"law": "quasi_continuous"})   # at any time
    # leaving the block stops the nodes (recorder last, so it closes the bag with everything in it)

Parameters: each node gets a parameters file (``<run>/params.yaml``) with the experiment's choices and the
user's ``NODE.NAME=VALUE`` overrides, every one checked beforehand against the node's own schema
(:func:`validate_overrides`: an unknown node, name or a bad value raises ParameterError listing what is
accepted, before any process starts).

Start: with the bench's :class:`BenchLock` held, the node processes start at once and import what they need
(rclpy, the core, the compiled kernels), each then waiting at its start gate before ``rclpy.init``
(:func:`smc_msgs_py.node_util.wait_for_go`); meanwhile the monitor watches the graph for ``discovery_wait_s`` for
another experiment's nodes in the namespace. Only then are the gates opened, so the watch sees no node of this run,
and the imports cost no time after it. If the watch finds an occupant, the gates are closed instead: the processes
end (exit 0) having never joined the graph, and :class:`OccupiedError` is raised as if nothing had started. A
node restarted by a fault starts without a gate.

Origin: the reference node is started with ``auto_start`` off. The monitor waits until the graph shows every
node's publishers and subscriptions and the recorder subscribed to every experiment topic (so the bag misses
nothing of the experiment), then sets the reference node's ``start_time_ns`` to now + ``start_delay_s`` (a start
stamp shared by parameter) and learns the origin back from the first preview. The bag therefore starts with a
pre-roll at t_s < 0, the reference held at r(0).

Lockstep (``ExperimentSpec.lockstep``, ``smc run --lockstep``; docs/timing.md): every node gets ``lockstep``
(the plant also ``lockstep_steps``: pre-roll + duration + ``LOCKSTEP_TAIL_S``), the monitor keeps the bench's sim
time from its plant's /clock, the origin is ``LOCKSTEP_START_NS + start_delay_s`` (the same in every run), and
:meth:`Experiment.finish` waits until the plant has made its steps and holds, so the bag does not depend on when the
nodes are stopped. One experiment per record: a publisher other than the bench's plant on its /joint_states or
/clock stops the run (:meth:`Experiment._check_lockstep`, docs/safety.md), and sim time standing still for
``LOCKSTEP_STALL_S`` ends it.

Faults (``ExperimentSpec.faults``, ``smc run --fault``; :mod:`smc_control.fault_plan`): :meth:`wait_until`
injects each planned fault at its experiment time (kill, stop for D s, restart), and the monitor publishes what
it did on ``/smc_run/faults``; a node exit a fault caused is not a failure of the run. The monitor also publishes
the experiment's description (scenario, typed parameters, planned faults) on ``/smc_run/experiment``; the recorder
records both.

Supervision: every node dies with the process that runs this class (``PR_SET_PDEATHSIG``,
:func:`~smc_control.runtime.processes.start_node`): the loop's nodes get SIGKILL (that also ends a node stopped by
a fault), the recorder SIGTERM (it closes the bag).

The monitor is a small rclpy node in its own context (no global ``rclpy.init``), spun by an EventsExecutor with
``spin_once`` timeouts; it also carries the parameter-service clients.
"""

from __future__ import annotations

import contextlib
import fcntl
import math
import os
import signal
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from smc_control import fault_plan as fault_mod
from smc_control.fault_plan import FaultSpec
from smc_control.laws import LAWS
from smc_control.recorder_schema import recorder_parameter_specs
from smc_control.runtime.processes import (
    NodeProcess,
    clean_dead_dds_segments,
    start_node,
    stop_processes,
    write_params_file,
)
from smc_msgs_py import topics
from smc_msgs_py.environment import DEFAULT_TRANSPORT, TRANSPORT_ENV, transport_applied
from smc_msgs_py.errors import RefusedError, SmcError
from smc_msgs_py.schema import FieldSpec, ParameterError
from smc_plant_sim.registry import PLANTS, TRAJECTORIES

__all__ = [
    "LOCKSTEP_START_NS",
    "LOCKSTEP_TAIL_S",
    "NODE_MODULES",
    "Experiment",
    "ExperimentError",
    "ExperimentSpec",
    "ForeignSourceError",
    "OccupiedError",
    "check_output_paths",
    "lockstep_period_ns",
    "lockstep_steps",
    "node_parameter_specs",
    "parse_overrides",
    "validate_overrides",
]

NODE_MODULES: dict[str, str] = {
    topics.RECORDER_NODE: "smc_control.nodes.recorder_node",
    topics.PLANT_NODE: "smc_plant_sim.nodes.plant_node",
    topics.CONTROLLER_NODE: "smc_control.nodes.controller_node",
    topics.REFERENCE_NODE: "smc_plant_sim.nodes.reference_node",
}
"""Start order: the recorder first (it must be subscribed before the origin), the reference last."""

COMPOSED_PROCESS = "bench"
COMPOSED_MODULE = "smc_control.nodes.bench_node"
"""``ExperimentSpec.composed``: the one process that holds every node (:mod:`smc_control.nodes.bench_node`)."""

STOP_ORDER: tuple[tuple[str, ...], ...] = (
    (topics.REFERENCE_NODE, topics.CONTROLLER_NODE, topics.PLANT_NODE),
    (topics.RECORDER_NODE,),
)


LOCKSTEP_START_NS = 1_000_000_000
"""Sim time of the plant's first sample in lockstep (:data:`smc_plant_sim.nodes.plant_node.LOCKSTEP_START_NS`,
repeated here so that this module does not import rclpy at import time)."""

LOCKSTEP_TAIL_S = 0.1
"""Lockstep: sim time the plant runs past the experiment's duration before it holds (s)."""


MONITOR_PREFIX = "smc_run_monitor_"

LOCKSTEP_STALL_S = 35.0
"""Lockstep: wall time (s) the bench's sim time may stand still after the origin before the run ends with exit 1
(longer than any wait of the plant: 30 s for the first answer, 2 s for the later ones)."""

FOREIGN_NAME_WAIT_S = 2.0
"""Lockstep: how long the monitor waits for the graph to name the publisher of a /clock value the bench's plant
cannot have sent (discovery shows a new endpoint about when its first sample arrives)."""

FOREIGN_PUBLISHER = "foreign_publisher"
"""``action`` of the ``/smc_run/faults`` record that marks a lockstep bag holding another source's samples."""


class ExperimentError(SmcError, RuntimeError):
    """The experiment could not run (a node died, the origin never came, ...)."""


class ForeignSourceError(ExperimentError):
    """Lockstep: a publisher other than the bench's plant on its ``/joint_states`` or ``/clock``."""


class OccupiedError(RefusedError):
    """Another experiment's nodes are in the namespace on the domain: nothing was started (``smc run`` exit 2)."""


class BenchLock:
    """An exclusive lock on (domain, namespace) held by one ``smc run`` of this machine for its whole life.

    Two runs into one namespace on one domain on this machine are refused at once, whatever DDS discovery has
    shown yet (on a loaded machine it can take seconds to show a running bench's nodes). The lock is a
    ``flock`` on a file in the temporary folder, so the kernel releases it when the holder exits or is killed;
    the file says who holds it. Nodes started by other means (``ros2 run``, another machine on the subnet) are
    found by the graph check of :meth:`_Monitor.occupant`.
    """

    FOLDER = Path(tempfile.gettempdir()) / "smc_run_locks"

    def __init__(self, domain_id: int, namespace: str) -> None:
        self.FOLDER.mkdir(mode=0o1777, exist_ok=True)
        tag = namespace.strip("/").replace("/", ".") or "root"
        self.path = self.FOLDER / f"domain{domain_id}.{tag}.lock"
        self._fd: int | None = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = ""
            with contextlib.suppress(OSError):
                holder = os.pread(self._fd, 200, 0).decode(errors="replace").strip()
            self.release()
            raise BlockingIOError(holder or "an smc run of this machine") from None
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, f"smc run pid {os.getpid()}".encode(), 0)

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None


@dataclass
class ExperimentSpec:
    """What to run. ``params`` holds user overrides ``{node: {name: text or value}}``."""

    plant: str = "egr"
    law: str = "super_twisting"
    surface: str = "s2"
    trajectory: str = "egr_benchmark"
    duration_s: float | None = None
    bag: Path = Path("bag")
    run_dir: Path | None = None
    params: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    domain_id: int | None = None
    start_delay_s: float = 1.0
    origin_timeout_s: float = 90.0  # start-up of four Python processes: seconds when quiet, 30 s seen under load
    record: bool = True
    lockstep: bool = False
    """Deterministic sim-time mode (docs/timing.md): the plant publishes /clock and waits for each answer."""
    namespace: str = "/"
    """ROS namespace of every node of the bench (``-r __ns:=NS``); benches in other namespaces of the same domain
    do not mix with this one (docs/runtime.md)."""
    params_file: Path | None = None
    """A user's ROS parameters file (``smc run --params-file``): checked by :func:`read_user_params_file` (its
    values are in ``params``, under the ``--param`` entries) and passed to every node before the experiment's own
    file (whose values win: a ``--param`` entry, the recorder's bag)."""
    discovery_wait_s: float = 3.0
    """How long the monitor watches the graph for another experiment's nodes in ``namespace`` before starting
    (one period of Fast DDS's participant announcements)."""
    faults: tuple[FaultSpec, ...] = ()
    """Faults to inject (:mod:`smc_control.fault_plan`), at experiment times."""
    dds_transport: str | None = None
    """``SMC_DDS_TRANSPORT`` of the nodes and the monitor (:mod:`smc_msgs_py.environment`); None: ``udp`` when the
    experiment injects faults (a killed process stalls Fast DDS shared-memory writers, docs/safety.md), even if
    the environment says ``shm``; else the environment's (``udp`` unless set)."""
    gated_start: bool = True
    """The node processes start with the graph watch and wait at their start gate (the module docstring); False:
    they start after the watch (the order before; ``bench/run_startup.py`` compares the two)."""
    composed: bool = False
    """Every node in one process on one executor (:mod:`smc_control.nodes.bench_node`), as a component container
    holds them; else one process per node (needed to kill, stop or restart one node)."""

    def resolved_run_dir(self) -> Path:
        """Where logs and params.yaml go: ``run_dir``, or ``<bag>_run`` next to the bag."""
        return self.run_dir if self.run_dir is not None else self.bag.with_name(self.bag.name + "_run")


def node_parameter_specs(spec: ExperimentSpec) -> dict[str, dict[str, FieldSpec]]:
    """Every parameter each node of the experiment declares, by node and name (:mod:`smc_control.parameters`)."""
    from smc_control.parameters import experiment_specs

    plant_set = str(spec.params.get(topics.PLANT_NODE, {}).get("param_set", ""))
    model_set = spec.params.get(topics.CONTROLLER_NODE, {}).get("param_set")
    return experiment_specs(spec.plant, spec.trajectory, surface=spec.surface, param_set=plant_set,
                            model_set=None if model_set is None else str(model_set))


def parse_overrides(items: Sequence[str]) -> dict[str, dict[str, str]]:
    """``["controller.super_twisting.k1=150", ...]`` -> ``{"controller": {"super_twisting.k1": "150"}}``; a NAME
    without a dot goes under ``""`` (:func:`validate_overrides` finds its node)."""
    out: dict[str, dict[str, str]] = {}
    for item in items:
        key, sep, value = item.partition("=")
        node, dot, name = key.strip().partition(".")
        if not sep or not node or (dot and not name):
            raise ParameterError(f"--param {item!r}: expected NODE.NAME=VALUE (e.g. controller.lambda_per_s=50)")
        out.setdefault(node if dot else "", {})[name if dot else node] = value.strip()
    return out


RCLPY_PARAMETERS = ("use_sim_time", "start_type_description_service")
"""Parameters rclpy declares on every node itself."""

RECORDER_PARAMETERS = ("bag_path", "topics", "discovery_period_s", "queue_depth", "storage", "flush_period_s",
                       "max_bag_bytes", "max_message_bytes")


def read_user_params_file(spec: ExperimentSpec, path: Path) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """A user's parameters file checked against the experiment's nodes, as the nodes will read it.

    Returns (the values for the plant, controller and reference, to be checked with the experiment's other
    choices by :func:`validate_overrides`; warnings naming the keys a node does not declare, which the nodes
    ignore, as ROS does). ParameterError (one line) for a missing or unreadable file, broken YAML, a file that is
    no parameters file, and a node section that names no node of the experiment (a misspelt ``/plnt:``)."""
    from smc_msgs_py.params_file import read_params_file

    pf = read_params_file(path)
    ns = topics.check_namespace(spec.namespace)
    fqns = {name: topics.node_fqn(name, ns) for name in NODE_MODULES}
    unmatched = pf.unmatched_sections(fqns.values())
    if unmatched:
        raise ParameterError(f"parameters file {path}: section(s) {', '.join(unmatched)} name no node of the "
                             f"experiment ({', '.join(sorted(fqns.values()))})")
    specs = node_parameter_specs(spec)
    values: dict[str, dict[str, Any]] = {}
    warnings = []
    for name, fqn in fqns.items():
        given = pf.for_node(fqn)
        known = set(specs.get(name, RECORDER_PARAMETERS)) | set(RCLPY_PARAMETERS)
        unknown = sorted(k for k in given if k not in known and not k.startswith("qos_overrides."))
        if unknown:
            warnings.append(f"parameters file {path}: {fqn} ignores {', '.join(unknown)} (not parameters of "
                            "this node)")
        if name in specs:
            values[name] = {k: v for k, v in given.items() if k in specs[name]}
            for k, v in values[name].items():  # ROS does not convert: an integer for a double refuses start-up
                if specs[name][k].kind is float and isinstance(v, int) and not isinstance(v, bool):
                    raise ParameterError(f"parameters file {path}: {fqn}.{k} = {v} is an integer; the node declares "
                                         f"a double (write {v}.0)")
    return values, warnings


def _check_choice(kind: str, name: str, table: Mapping[str, str]) -> None:
    """The name is registered and its class imports (ParameterError listing the accepted names otherwise)."""
    from smc_plant_sim.registry import load

    if name not in table:
        raise ParameterError(f"unknown {kind} {name!r}; accepted: {', '.join(table)}")
    try:
        load(dict(table), kind, name)
    except (ImportError, AttributeError) as err:
        raise ParameterError(f"{kind} {name!r} is not available in this build ({err})") from None


def validate_overrides(spec: ExperimentSpec) -> dict[str, dict[str, Any]]:
    """The typed parameters of every node, the experiment's choices and the user's overrides together.

    Raises :class:`ParameterError` for an unknown plant, law, trajectory, node or parameter name, a value of the
    wrong type or out of range, and for combinations the nodes would refuse (a law that cannot run on the
    surface, say): the core objects are built once here, as the nodes will build them. Start-up values may set
    read-only parameters (that is what read-only after start means). The controller's nominal model follows the
    plant's ``param_set`` unless ``controller.param_set`` is given.
    """
    from smc_control.controller_schema import available_laws, build_law
    from smc_control.parameters import checked, resolve
    from smc_control.scenario import make_plant, make_trajectory
    from smc_msgs_py.param_specs import check_value

    _check_choice("plant", spec.plant, PLANTS)
    _check_choice("law", spec.law, LAWS)
    _check_choice("trajectory", spec.trajectory, TRAJECTORIES)
    specs = node_parameter_specs(spec)
    specs[topics.RECORDER_NODE] = recorder_parameter_specs()
    law_choices = specs[topics.CONTROLLER_NODE]["law"].choices or ()
    if spec.law not in law_choices:
        raise ParameterError(f"law {spec.law!r} is not available in this build; accepted: {', '.join(law_choices)}")
    typed: dict[str, dict[str, Any]] = {
        topics.PLANT_NODE: {"plant": spec.plant},
        topics.CONTROLLER_NODE: {"plant": spec.plant, "law": spec.law, "surface": spec.surface},
        topics.REFERENCE_NODE: {"plant": spec.plant, "trajectory": spec.trajectory, "auto_start": False,
                                "start_delay_s": float(spec.start_delay_s)},
    }
    if spec.lockstep:
        if spec.faults:
            raise ParameterError("--fault needs a real-time run (not --lockstep): a lockstep plant waits for every "
                                 "answer, so a dead controller stops time instead of tripping the watchdog")
        for node_values in typed.values():
            node_values["lockstep"] = True
    for node, own in typed.items():  # the experiment's own choices
        for name, value in own.items():
            check_value(specs[node][name], value, f"{node}.{name}")
    for node, given in spec.params.items():  # the user's, each name resolved and each value checked once
        for name, value in given.items():
            owner, ros = resolve(specs, f"{node}.{name}" if node else name, "--param", spec.law)
            typed.setdefault(owner, {})[ros] = checked(specs[owner][ros], value, f"{owner}.{ros}")
    plant_set = typed[topics.PLANT_NODE].get("param_set", "")
    if plant_set:
        typed[topics.CONTROLLER_NODE].setdefault("param_set", plant_set)
    # combinations: build the core objects the nodes will build
    plant_vals = typed[topics.PLANT_NODE]
    plant_fields = {k: v for k, v in plant_vals.items() if k in _plant_fields(spec.plant)}
    if plant_vals.get("param_set"):
        plant_fields["param_set"] = plant_vals["param_set"]
    plant = make_plant(spec.plant, plant_fields)
    ctrl = {name: s.default for name, s in specs[topics.CONTROLLER_NODE].items()}
    ctrl.update(typed[topics.CONTROLLER_NODE])
    model_set = str(ctrl.get("param_set", ""))
    model_plant = make_plant(spec.plant, {"param_set": model_set} if model_set else {})
    build_law(ctrl, model_plant, available_laws(), float(ctrl["period_s"]))
    ref = typed[topics.REFERENCE_NODE]
    traj_fields = {k: v for k, v in ref.items() if k in _trajectory_fields(spec.trajectory)}
    make_trajectory(spec.trajectory, traj_fields, n_joints=len(plant.controlled_joints))
    return typed


def check_output_paths(spec: ExperimentSpec) -> None:
    """ParameterError (one line) unless the bag folder is new and its parent and the run folder are writable.

    Checked by writing and removing a probe file (as root, permission bits say little; a read-only or full file
    system only shows on a write). Creates the parent and run folders.
    """
    import tempfile

    folders = [spec.resolved_run_dir()]
    if spec.record:
        if spec.bag.exists() or spec.bag.is_symlink():
            raise ParameterError(f"--bag {spec.bag}: exists already; rosbag2 bags are never overwritten")
        folders.insert(0, spec.bag.parent)
    for folder in folders:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd, probe = tempfile.mkstemp(dir=folder, prefix=".smc_probe_")
            try:
                os.write(fd, b"probe")
            finally:
                os.close(fd)
                os.unlink(probe)
        except OSError as err:
            blocker = next((p for p in (folder, *folder.parents) if p.exists() and not p.is_dir()), None)
            why = f"{blocker} is a file, not a folder" if blocker is not None else (err.strerror or str(err))
            raise ParameterError(f"cannot write in {folder}: {why}") from None


def unavailable_reason(spec: ExperimentSpec | None = None) -> str:
    """Why the experiment ``spec`` (default: the EGR benchmark) cannot run here, '' if it can: what
    :func:`validate_overrides` refuses, or an import that fails (a build without a node's package)."""
    try:
        validate_overrides(spec if spec is not None else ExperimentSpec())
    except (ParameterError, ImportError) as err:
        return str(err)
    return ""


def lockstep_period_ns(params: Mapping[str, Mapping[str, Any]]) -> int:
    """The plant's period (ns) from the typed node parameters (its ``rate_hz``, default 1 kHz)."""
    return round(1.0e9 / float(params.get(topics.PLANT_NODE, {}).get("rate_hz", 1000.0)))


def lockstep_steps(spec: ExperimentSpec, params: Mapping[str, Mapping[str, Any]]) -> int:
    """Periods the plant makes in lockstep: the pre-roll (``start_delay_s``), the duration (default: the
    trajectory's) and ``LOCKSTEP_TAIL_S``, so that ``smc run``'s last wait (duration + its tail) is inside."""
    duration = spec.duration_s
    if duration is None:
        from smc_control.scenario import make_trajectory
        from smc_plant_sim.registry import plant_class

        ref = params.get(topics.REFERENCE_NODE, {})
        fields = {k: v for k, v in ref.items() if k in _trajectory_fields(spec.trajectory)}
        duration = make_trajectory(spec.trajectory, fields,
                                   n_joints=len(plant_class(spec.plant).controlled_joints)).duration_s
    total_s = float(spec.start_delay_s) + float(duration) + LOCKSTEP_TAIL_S
    return math.ceil(total_s * 1.0e9 / lockstep_period_ns(params))


def _plant_fields(plant: str) -> set[str]:
    from smc_msgs_py.schema import fields_of
    from smc_plant_sim.registry import plant_class

    return {f.name for f in fields_of(plant_class(plant).params_type)}


def _trajectory_fields(trajectory: str) -> set[str]:
    from smc_msgs_py.schema import fields_of
    from smc_plant_sim.registry import trajectory_class

    return {f.name for f in fields_of(trajectory_class(trajectory).params_type)}


UNKNOWN_NODE_NAME = "_NODE_NAME_UNKNOWN_"
"""What the graph names a publisher whose node it has not learnt yet (rmw)."""


def _describe_endpoint(info: Any) -> str:
    """``/ns/node (gid 01.0f....)`` of a graph endpoint."""
    gid = ".".join(f"{b:02x}" for b in bytes(info.endpoint_gid))
    return f"{topics.node_fqn(info.node_name, info.node_namespace)} (gid {gid})"


def clock_topic(namespace: str) -> str:
    """The lockstep clock of a bench: ``/clock`` in the root namespace, ``/NS/clock`` in a namespace (every node of
    the bench gets ``-r /clock:=/NS/clock``, so lockstep benches side by side on one domain keep their own time)."""
    return topics.in_namespace("/clock", namespace)


class _Monitor:
    """The experiment's own rclpy node: learns the origin, watches diagnostics, sets parameters."""

    def __init__(self, domain_id: int | None, sim_time: bool = False, namespace: str = "/",
                 description: str = "", transport: str | None = None) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.experimental import EventsExecutor
        from rclpy.node import Node
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import Float64MultiArray, String

        from smc_msgs_py import qos

        self.namespace = topics.check_namespace(namespace)
        self.context = Context()
        with transport_applied(transport):
            rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        from rclpy.parameter import Parameter

        # lockstep: the monitor's time is the bench's /clock as its plant publishes it (:meth:`_on_clock`), not a
        # TimeSource: a foreign /clock would move that one (or, negative, raise in its callback)
        self.sim_time = sim_time
        overrides: list[Parameter] = []
        # in the bench's namespace, named by its start time: two `smc run` started at once see each other
        self.node = Node(f"{MONITOR_PREFIX}{int(time.time() * 1e3) % 10**10:010d}_{os.getpid()}", context=self.context,
                         namespace=self.namespace,
                         cli_args=["--ros-args", "-r", f"/clock:={clock_topic(self.namespace)}"],
                         parameter_overrides=overrides,
                         start_parameter_services=False, enable_rosout=False)
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.origin_ns: int | None = None
        self.previews_seen = 0
        self.last_diag: dict[str, Any] | None = None
        self.diag_events: list[dict[str, Any]] = []
        self._clients: dict[str, Any] = {}
        self.node.create_subscription(Float64MultiArray, self.topic(topics.REFERENCE), self._on_reference,
                                      qos.REFERENCE_READ)
        self.node.create_subscription(Float64MultiArray, self.topic(topics.PLANT_DIAGNOSTICS), self._on_diag,
                                      qos.RECORD)
        # what the run did, kept for late subscribers (the recorder subscribes once it sees the publisher)
        latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._string = String
        self._experiment_pub = self.node.create_publisher(String, self.topic(fault_mod.EXPERIMENT_TOPIC), latched)
        self._fault_pub = self.node.create_publisher(String, self.topic(fault_mod.FAULTS_TOPIC), latched)
        if description:
            self._experiment_pub.publish(String(data=description))
        # lockstep: the bench's time as its plant publishes it (every value seen), and who publishes its samples
        self.clock_topic = clock_topic(self.namespace)
        self.clock_end_ns: int | None = None
        """Lockstep: the last sim time the bench's plant publishes (set by the experiment)."""
        self.clock_max_ns = 0
        self.clock_advanced_at = time.monotonic()
        self.clock_evidence = ""
        """Lockstep: the first /clock value the bench's plant cannot have sent ('' none yet)."""
        self.clock_evidence_at = 0.0
        self._pub_counts: dict[str, int] = {}
        self._foreign: dict[str, list[str]] = {}
        if sim_time:
            from rosgraph_msgs.msg import Clock

            self.node.create_subscription(Clock, self.clock_topic, self._on_clock,
                                          QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))

    def topic(self, name: str) -> str:
        """A root-namespace topic name as it resolves in the bench's namespace."""
        return topics.in_namespace(name, self.namespace)

    def fqn(self, node: str) -> str:
        return topics.node_fqn(node, self.namespace)

    def nodes_in_namespace(self) -> list[str]:
        """Fully qualified names of the nodes the graph shows in the bench's namespace (this monitor excepted)."""
        own = self.node.get_name()
        ns = self.namespace
        return sorted(topics.node_fqn(name, node_ns) for name, node_ns in self.node.get_node_names_and_namespaces()
                      if node_ns == ns and name != own)

    def occupant(self, wait_s: float) -> list[str]:
        """The experiment nodes (plant, controller, reference, recorder) already in the bench's namespace, after
        watching the graph for ``wait_s`` (DDS discovery of the nodes already running)."""
        names = {self.fqn(n) for n in NODE_MODULES}
        deadline = time.monotonic() + wait_s

        def found() -> list[str]:
            # another experiment's nodes (an `smc run` of this machine that has not started its nodes yet holds the
            # bench's BenchLock; its monitor is no sign: a killed one shows in the graph until its lease ends)
            return [n for n in self.nodes_in_namespace() if n in names]

        while not found() and time.monotonic() < deadline:
            self.spin(0.05)
        if found():  # the rest of that experiment's nodes, to name them all (discovery shows them one by one)
            settle = time.monotonic() + 3.0
            while not names <= set(found()) and time.monotonic() < settle:
                self.spin(0.05)
        return found()

    def publish_fault(self, record: Mapping[str, Any]) -> None:
        self._fault_pub.publish(self._string(data=fault_mod.encode(dict(record))))

    def _on_reference(self, msg: Any) -> None:
        from smc_msgs_py.conversions import PreviewError, read_preview

        self.previews_seen += 1
        with contextlib.suppress(PreviewError):
            self.origin_ns = read_preview(msg).origin_ns

    def _on_diag(self, msg: Any) -> None:
        from smc_msgs_py.conversions import read_record

        rec = {k: (v.tolist() if v.size != 1 else float(v[0])) for k, v in read_record(msg).items()}
        self.last_diag = rec
        if rec.get("event", 0.0) != 0.0:
            self.diag_events.append(rec)

    def _on_clock(self, msg: Any) -> None:
        """Lockstep: the bench's plant publishes its sim time from ``LOCKSTEP_START_NS`` to ``clock_end_ns``, never
        going back; any other value is another publisher's (kept as evidence until the graph names it)."""
        t = int(msg.clock.sec) * 1_000_000_000 + int(msg.clock.nanosec)
        end = self.clock_end_ns
        if t < LOCKSTEP_START_NS or (end is not None and t > end) or t < self.clock_max_ns:
            if not self.clock_evidence:
                self.clock_evidence = (f"a /clock of {t * 1e-9:.9g} s while the bench's time was "
                                       f"{self.clock_max_ns * 1e-9:.9g} s (its plant publishes "
                                       f"{LOCKSTEP_START_NS * 1e-9:g} s to "
                                       f"{'the end' if end is None else f'{end * 1e-9:.9g} s'}, never going back)")
                self.clock_evidence_at = time.monotonic()
            return
        if t > self.clock_max_ns:
            self.clock_max_ns = t
            self.clock_advanced_at = time.monotonic()

    def foreign_publishers(self) -> list[str]:
        """Lockstep: every publisher on the bench's ``/joint_states`` and ``/clock`` but its plant's one, as
        ``NODE (gid G) on TOPIC``. The graph is asked to name them only when a topic's count of publishers
        changed (counting is cheap; naming is not)."""
        owner = (self.namespace, topics.PLANT_NODE)
        out = []
        for name in (self.topic(topics.JOINT_STATES), self.clock_topic):
            n = self.node.count_publishers(name)
            if self._pub_counts.get(name) != n:
                infos = self.node.get_publishers_info_by_topic(name)
                # a new endpoint's node is named a little after it shows (tens of ms): until then it is neither
                # the plant's nor foreign, and the graph is asked again next time
                known = [i for i in infos if i.node_name != UNKNOWN_NODE_NAME]
                own = [i for i in known if (i.node_namespace, i.node_name) == owner]
                others = [i for i in known if (i.node_namespace, i.node_name) != owner] + own[1:]
                self._foreign[name] = [_describe_endpoint(i) for i in others]
                self._pub_counts[name] = n if len(known) == len(infos) else -1
            out += [f"{who} on {name}" for who in self._foreign.get(name, [])]
        return out

    def missing(self, record: bool) -> list[str]:
        """What the graph still lacks before the experiment can start (empty when every node is up)."""
        publishers = {
            topics.JOINT_STATES: topics.PLANT_NODE,
            topics.PLANT_DIAGNOSTICS: topics.PLANT_NODE,
            topics.CONTROLLER_COMMANDS: topics.CONTROLLER_NODE,
            topics.CONTROLLER_STATE: topics.CONTROLLER_NODE,
            topics.REFERENCE: topics.REFERENCE_NODE,
        }
        subscribers: dict[str, list[str]] = {
            topics.JOINT_STATES: [topics.CONTROLLER_NODE],
            topics.REFERENCE: [topics.CONTROLLER_NODE],
            topics.CONTROLLER_COMMANDS: [topics.PLANT_NODE],
        }
        if record:
            for topic in (*topics.EXPERIMENT_TOPICS, *fault_mod.RUN_TOPICS):
                subscribers.setdefault(topic, []).append(topics.RECORDER_NODE)
        out = []
        ns = self.namespace
        for topic, node in publishers.items():
            name = self.topic(topic)
            have = {i.node_name for i in self.node.get_publishers_info_by_topic(name) if i.node_namespace == ns}
            if node not in have:
                out.append(f"{node} publishing {name}")
        for topic, nodes in subscribers.items():
            name = self.topic(topic)
            have = {i.node_name for i in self.node.get_subscriptions_info_by_topic(name) if i.node_namespace == ns}
            out += [f"{node} subscribed to {name}" for node in nodes if node not in have]
        return out

    def spin(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while True:
            left = deadline - time.monotonic()
            if left <= 0.0:
                break
            self.executor.spin_once(timeout_sec=min(left, 0.02))

    def now_ns(self) -> int:
        """ROS time (ns); in lockstep the bench's sim time (the newest /clock of its plant)."""
        if self.sim_time:
            return self.clock_max_ns
        return int(self.node.get_clock().now().nanoseconds)

    RESEND_S = 1.0
    """A parameter request unanswered after this long is sent again (until the call's timeout): a service
    server can show in the graph before its request reader has matched this client's writer, and a request sent
    then is lost (more likely on a loaded machine). Setting or getting parameters again is harmless."""

    def _call(self, srv_type: Any, node: str, service: str, request: Any, timeout_s: float) -> Any:
        """The response of the node's ``~/service`` (SetParameters, GetParameters), or ExperimentError."""
        key = f"{node}/{service}"
        client = self._clients.get(key)
        if client is None:
            client = self._clients[key] = self.node.create_client(srv_type, f"{self.fqn(node)}/{service}")
        deadline = time.monotonic() + timeout_s
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                raise ExperimentError(f"/{node}/{service} did not appear within {timeout_s:g} s")
            self.executor.spin_once(timeout_sec=0.02)
        while True:
            future = client.call_async(request)
            resend = min(deadline, time.monotonic() + self.RESEND_S)
            while not future.done() and time.monotonic() < resend:
                self.executor.spin_once(timeout_sec=0.02)
            if future.done():
                return future.result()
            client.remove_pending_request(future)
            if time.monotonic() >= deadline:
                raise ExperimentError(f"/{node}/{service} did not answer within {timeout_s:g} s")

    def set_parameters(self, node: str, values: Mapping[str, Any], timeout_s: float = 5.0) -> list[tuple[bool, str]]:
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        msgs = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        answer = self._call(SetParameters, node, "set_parameters", SetParameters.Request(parameters=msgs), timeout_s)
        return [(bool(r.successful), str(r.reason)) for r in answer.results]

    def get_parameters(self, node: str, names: Sequence[str], timeout_s: float = 5.0) -> dict[str, Any]:
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        answer = self._call(GetParameters, node, "get_parameters", GetParameters.Request(names=list(names)), timeout_s)
        return {n: parameter_value_to_python(v) for n, v in zip(names, answer.values, strict=True)}

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.context.try_shutdown()


class Experiment:
    """Run one experiment (see the module docstring). A context manager; :meth:`stop` is idempotent."""

    def __init__(self, spec: ExperimentSpec) -> None:
        self.spec = spec
        self.run_dir = spec.resolved_run_dir()
        self.bag = spec.bag
        self.params = validate_overrides(spec)
        self.procs: dict[str, NodeProcess] = {}
        self._extra_args: list[str] = []
        self._params_files: list[Path] = []
        self.exit_codes: dict[str, int] = {}
        self.monitor: _Monitor | None = None
        self._lock: BenchLock | None = None
        self._start_sent = False
        self._released = False
        """The node processes were let through their start gates (False: none is on the graph yet)."""
        self.finished_wall_s: float | None = None
        self.lockstep_sim_s = 0.0
        self.down: set[str] = set()
        """Nodes a fault killed (not yet restarted): their exit is no failure."""
        self.stopped: set[str] = set()
        """Nodes a fault holds stopped (SIGSTOP) until their SIGCONT."""
        self.fault_log: list[dict[str, Any]] = []
        """Every fault step done, as published on ``/smc_run/faults``."""
        self._due: list[tuple[float, str, FaultSpec]] = sorted(
            ((f.t_s, "inject", f) for f in spec.faults), key=lambda e: e[0])
        self._restarts = 0
        self.storage_failure = ""
        """The recorder's one line when writing the bag failed (a full disk); the bag then needs a repair."""
        self.foreign = ""
        """Lockstep: the foreign publishers found on the bench's /joint_states or /clock ('' none)."""
        self.budget_stop = ""
        """The recorder's one line when the bag reached its budget (``max_bag_bytes``); the bag is whole."""
        self.transport = spec.dds_transport or ("udp" if spec.faults else None)
        """``SMC_DDS_TRANSPORT`` given to every process of the experiment (None: inherited)."""

    def description(self) -> dict[str, Any]:
        """What ``/smc_run/experiment`` says about this run."""
        s = self.spec
        return {"plant": s.plant, "law": s.law, "surface": s.surface, "trajectory": s.trajectory,
                "duration_s": s.duration_s, "start_delay_s": s.start_delay_s, "lockstep": s.lockstep,
                "parameters": self.params, "faults": [f.text for f in s.faults],
                "dds_transport": self.transport or os.environ.get(TRANSPORT_ENV, "") or DEFAULT_TRANSPORT}

    # -- life cycle -----------------------------------------------------------------------------------------
    def __enter__(self) -> Experiment:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        """Start the nodes (or raise, having started nothing or stopped what it started)."""
        try:
            self._start()
        except BaseException:
            self.stop()
            raise

    def _start(self) -> None:
        spec = self.spec
        try:
            check_output_paths(spec)
        except ParameterError as err:
            raise ExperimentError(str(err)) from None
        params: dict[str, dict[str, Any]] = {k: dict(v) for k, v in self.params.items()}
        if spec.record:
            # relative names: the recorder resolves them in its namespace, so the bag holds this bench's topics
            params[topics.RECORDER_NODE] = {**params.get(topics.RECORDER_NODE, {}), "bag_path": str(self.bag.resolve()),
                                           "topics": [topics.relative(t) for t in
                                                      (*topics.EXPERIMENT_TOPICS, *fault_mod.RUN_TOPICS)]}
        if spec.lockstep:
            params[topics.PLANT_NODE].setdefault("lockstep_steps", lockstep_steps(spec, self.params))
        ns = topics.check_namespace(spec.namespace)
        # sections by fully qualified node name (the file applies to this bench's nodes only)
        write_params_file(self.run_dir / "params.yaml",
                          {topics.node_fqn(k, ns).lstrip("/"): v for k, v in params.items()})
        where = "the root namespace" if ns == "/" else f"namespace {ns}"
        domain = spec.domain_id if spec.domain_id is not None else int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
        names = [topics.node_fqn(n, ns) for n in NODE_MODULES]
        try:
            self._lock = BenchLock(domain, ns)
        except BlockingIOError as err:
            raise OccupiedError(f"another experiment is running in {where} on domain {domain}: {', '.join(names)} "
                                f"of {err}; choose another --namespace or --domain-id") from None
        self._extra_args = ["-r", f"__ns:={ns}", "-r", f"/clock:={clock_topic(ns)}"] if ns != "/" else []
        # the user's file first: ROS applies the later file's values, and params.yaml holds the experiment's own
        # (the recorder's bag) and the user's file with --param entries over it (read_user_params_file)
        self._params_files = [*([Path(spec.params_file)] if spec.params_file is not None else []),
                              self.run_dir / "params.yaml"]
        names = [n for n in NODE_MODULES if spec.record or n != topics.RECORDER_NODE]
        if spec.composed and spec.faults:
            raise ExperimentError("fault injection needs a process per node (composed: false)")
        # The node processes start now and import (rclpy, the core, the compiled kernels) while the monitor watches
        # the graph, but each waits at its start gate before rclpy.init: none is on the graph during the watch.
        if spec.gated_start:
            self._start_processes(names, gated=True)
        self.monitor = _Monitor(spec.domain_id, sim_time=spec.lockstep, namespace=ns,
                                description=fault_mod.encode(self.description()), transport=self.transport)
        if spec.lockstep:
            self.monitor.clock_end_ns = LOCKSTEP_START_NS + int(params[topics.PLANT_NODE]["lockstep_steps"]) * \
                lockstep_period_ns(params)
        occupied = self.monitor.occupant(spec.discovery_wait_s)
        if occupied:
            self._cancel_gated()
            raise OccupiedError(f"another experiment is running in {where} on domain {domain}: "
                                f"{', '.join(occupied)}; choose another --namespace or --domain-id")
        if not spec.gated_start:
            self._start_processes(names, gated=False)
        for proc in self.procs.values():  # in start order: the recorder first
            proc.release()
        self._released = True

    def _start_processes(self, names: Sequence[str], gated: bool) -> None:
        if self.spec.composed:
            # SIGTERM if this process dies: the composed process then closes the bag itself
            self.procs[COMPOSED_PROCESS] = start_node(
                COMPOSED_PROCESS, COMPOSED_MODULE, run_dir=self.run_dir, params_file=self._params_files,
                domain_id=self.spec.domain_id, death_signal=signal.SIGTERM, extra_args=self._extra_args,
                program_args=["--nodes", ",".join(names)], transport=self.transport, gated=gated)
        else:
            for name in names:
                self.procs[name] = self._start_node(name, self.run_dir, gated=gated)

    def _cancel_gated(self, timeout_s: float = 30.0) -> None:
        """The processes waiting at their start gate end (exit 0, never on the graph) and are forgotten, as if they
        had never started; one still importing after ``timeout_s`` is stopped."""
        procs = list(self.procs.values())
        for proc in procs:
            proc.cancel()
        deadline = time.monotonic() + timeout_s
        for proc in procs:
            proc.wait(max(0.0, deadline - time.monotonic()))
        stop_processes(procs)
        self.procs.clear()

    def _start_node(self, name: str, run_dir: Path, gated: bool = False) -> NodeProcess:
        death = signal.SIGTERM if name == topics.RECORDER_NODE else signal.SIGKILL
        return start_node(name, NODE_MODULES[name], run_dir=run_dir, params_file=self._params_files,
                          domain_id=self.spec.domain_id, death_signal=death, extra_args=self._extra_args,
                          transport=self.transport, gated=gated)

    def check_alive(self) -> None:
        """ExperimentError naming a node that died (one stopped with :meth:`stop_node` is not a death)."""
        dead = [p for p in self.procs.values()
                if not p.alive() and p.name not in self.exit_codes and p.name not in self.down]
        from smc_control.bags import BUDGET_REACHED_EXIT, STORAGE_FAILED_EXIT

        for p in dead:
            if p.name not in (topics.RECORDER_NODE, COMPOSED_PROCESS):
                continue
            lines = [line for line in p.log_tail(40).splitlines() if line.startswith("recorder: ")]
            if p.returncode == STORAGE_FAILED_EXIT:
                self.storage_failure = lines[-1] if lines else f"the recorder could not write {self.bag}"
                raise ExperimentError(self.storage_failure)
            if p.returncode == BUDGET_REACHED_EXIT:
                self.budget_stop = lines[-1] if lines else f"the bag {self.bag} reached the recorder's max_bag_bytes"
                raise ExperimentError(self.budget_stop)
        if dead:
            lines = [f"node {p.name} exited with code {p.returncode}; last log lines ({p.log_path}):\n"
                     f"{p.log_tail(12)}" for p in dead]
            raise ExperimentError("\n".join(lines))

    def wait_for_origin(self, timeout_s: float | None = None) -> int:
        """Wait until every node is up and the recorder is subscribed to every topic, then give the reference
        node the origin (now + ``start_delay_s``, ROS time) and wait for its first preview; returns the origin
        (ns). ExperimentError on a timeout (naming what is missing) or if a node dies."""
        mon = self._mon()
        limit = self.spec.origin_timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + limit
        if mon.origin_ns is None and not self._start_sent:
            while missing := mon.missing(self.spec.record):
                self._check_lockstep(started=False)
                self.check_alive()
                self._check_not_doubled(mon)
                if time.monotonic() > deadline:
                    raise ExperimentError(f"the nodes were not ready within {limit:g} s: no {', '.join(missing)} "
                                          f"(logs in {self.run_dir / 'logs'})")
                mon.spin(0.05)
            self._check_not_doubled(mon)
            self._check_lockstep(started=False)
            start_ns = LOCKSTEP_START_NS if self.spec.lockstep else mon.now_ns()
            origin = start_ns + round(self.spec.start_delay_s * 1e9)
            answer = mon.set_parameters(topics.REFERENCE_NODE, {"start_time_ns": origin},
                                        timeout_s=max(1.0, deadline - time.monotonic()))
            if not answer[0][0]:
                raise ExperimentError(f"the reference node refused the origin: {answer[0][1]}")
            self._start_sent = True
        while mon.origin_ns is None:
            self._check_lockstep(started=False)
            self.check_alive()
            if time.monotonic() > deadline:
                raise ExperimentError(f"no reference preview within {limit:g} s (logs in {self.run_dir / 'logs'})")
            mon.spin(0.05)
        mon.clock_advanced_at = time.monotonic()  # the stall bound counts from the first sample
        return mon.origin_ns

    def _check_lockstep(self, started: bool) -> None:
        """Lockstep: one experiment per record. :class:`ForeignSourceError` when a publisher other than the
        bench's plant is on its ``/joint_states`` or ``/clock`` (the graph's count, or a /clock value the plant
        cannot have sent): the bag is marked (a ``foreign_publisher`` record on ``/smc_run/faults``) and the run
        stops. ``started`` (after the origin): ExperimentError when the sim time stood still for
        ``LOCKSTEP_STALL_S``. A /clock value found before the graph shows its publisher is given
        ``FOREIGN_NAME_WAIT_S`` to be named (a node that died of it is not named as the cause)."""
        if not self.spec.lockstep:
            return
        mon = self._mon()
        found = mon.foreign_publishers()
        if not found and mon.clock_evidence:  # the run fails: first a moment for the graph to name the publisher
            while not found and time.monotonic() - mon.clock_evidence_at < FOREIGN_NAME_WAIT_S:
                mon.spin(0.05)
                found = mon.foreign_publishers()
            found = found or [f"a publisher the graph did not show ({mon.clock_evidence}) on {mon.clock_topic}"]
        if found:
            self._stop_foreign(found, mon.clock_max_ns)
        stood_s = time.monotonic() - mon.clock_advanced_at
        if started and stood_s > LOCKSTEP_STALL_S:
            raise ExperimentError(f"lockstep: sim time stood still at {mon.clock_max_ns * 1e-9:.3f} s for "
                                  f"{stood_s:.0f} s of wall time (the plant advanced no further; its log says "
                                  f"why: {self.run_dir / 'logs'})")

    def _stop_foreign(self, found: list[str], t_found_ns: int) -> None:
        mon = self._mon()
        self.foreign = "; ".join(found)
        t_exp_s = ((t_found_ns - mon.origin_ns) * 1.0e-9 if mon.origin_ns is not None and t_found_ns
                   else math.nan)
        mon.publish_fault({"action": FOREIGN_PUBLISHER, "phase": "detected", "publishers": found,
                           "t_exp_s": t_exp_s, "sim_ns": t_found_ns, "wall_ns": time.time_ns()})
        # the recorder takes the mark (transient local) before the nodes stop, also when it was not subscribed yet
        faults_topic = mon.topic(fault_mod.FAULTS_TOPIC)
        deadline = time.monotonic() + 5.0
        while self.spec.record and time.monotonic() < deadline and topics.RECORDER_NODE not in {
                i.node_name for i in mon.node.get_subscriptions_info_by_topic(faults_topic)
                if i.node_namespace == mon.namespace}:
            mon.spin(0.05)
        mon.spin(0.3)
        when = "before the start" if mon.origin_ns is None else f"at t = {t_exp_s:.3f} s"
        raise ForeignSourceError(f"lockstep: foreign publisher {self.foreign}: one experiment per record, so the "
                                 f"run stopped {when} (the bag is marked on {mon.topic(fault_mod.FAULTS_TOPIC)})")

    def _check_not_doubled(self, mon: _Monitor) -> None:
        """OccupiedError if an experiment node's name appears twice in the namespace: another experiment that
        discovery had not shown before the start (the origin is never given to a graph of two experiments)."""
        names = {mon.fqn(n) for n in NODE_MODULES}
        seen = mon.nodes_in_namespace()
        doubled = sorted({n for n in seen if n in names and seen.count(n) > 1})
        if doubled:
            raise OccupiedError(f"another experiment is running in namespace {mon.namespace}: {', '.join(doubled)} "
                                "twice on the graph; stopped before the origin (choose another --namespace or "
                                "--domain-id)")

    @property
    def origin_ns(self) -> int | None:
        return self.monitor.origin_ns if self.monitor else None

    def experiment_time(self) -> float:
        """Now, in experiment time (s); NaN before the origin is known."""
        mon = self._mon()
        if mon.origin_ns is None:
            return math.nan
        return (mon.now_ns() - mon.origin_ns) * 1.0e-9

    def wait_until(self, t_s: float) -> None:
        """Spin until experiment time ``t_s`` (the origin must be known)."""
        mon = self._mon()
        if mon.origin_ns is None:
            self.wait_for_origin()
        while True:
            now = self.experiment_time()
            while self._due and self._due[0][0] <= now:
                self._fault_step(*self._due.pop(0))
                now = self.experiment_time()
            left = t_s - now
            if left <= 0.0:
                return
            self._check_lockstep(started=True)
            self.check_alive()
            next_fault = self._due[0][0] - now if self._due else math.inf
            mon.spin(max(0.0, min(left, 0.1, next_fault)))

    def _fault_step(self, t_s: float, phase: str, fault: FaultSpec) -> None:
        """Do one step of a fault (inject it, continue a stopped node, start a killed one again); publish it.

        The step's time is taken just before its signal is sent, and a stop or restart lasts its duration from
        there (a late step, on a loaded machine, is not shortened)."""
        proc = self.procs[fault.node]
        t_exp_s, wall_ns = self.experiment_time(), self._mon().now_ns()
        if phase == "inject" and fault.action == "stop":
            proc.send(signal.SIGSTOP)
            self.stopped.add(fault.node)
            self._plan(t_exp_s + fault.duration_s, "continue", fault)
        elif phase == "inject":  # kill, restart
            self.down.add(fault.node)
            proc.send(signal.SIGKILL)
            if fault.action == "restart":
                self._plan(t_exp_s + fault.duration_s, "restart", fault)
        elif phase == "continue":
            proc.send(signal.SIGCONT)
            self.stopped.discard(fault.node)
        else:  # restart: the old process is reaped first (it was SIGKILLed), then the node starts anew
            proc.wait(5.0)
            proc.close_log()
            self.exit_codes[f"{fault.node}#{self._restarts}"] = int(proc.returncode or 0)
            self._restarts += 1
            clean_dead_dds_segments()
            proc = self.procs[fault.node] = self._start_node(fault.node, self.run_dir / f"restart_{self._restarts}")
            self.down.discard(fault.node)
        record = {"node": fault.node, "action": fault.action, "phase": phase, "fault": fault.text, "t_s": t_s,
                  "t_exp_s": t_exp_s, "wall_ns": wall_ns, "pid": proc.pid}
        self.fault_log.append(record)
        self._mon().publish_fault(record)

    def _plan(self, t_s: float, phase: str, fault: FaultSpec) -> None:
        self._due.append((t_s, phase, fault))
        self._due.sort(key=lambda e: e[0])

    def set_parameters(self, node: str, values: Mapping[str, Any]) -> list[tuple[bool, str]]:
        """Set parameters of a running node in one call; (successful, reason) per parameter."""
        return self._mon().set_parameters(node, values)

    def get_parameters(self, node: str, names: Sequence[str]) -> dict[str, Any]:
        return self._mon().get_parameters(node, names)

    def finish(self, timeout_s: float = 60.0) -> None:
        """Lockstep: wait until the plant has made its ``lockstep_steps`` and holds (the monitor's sim clock at the
        last sample), then until the reference has published its last previews (0.5 s of wall time without a new
        one: a busy reference can see the last /clock late), which also leaves time for the last answer and the
        recorder; so the bag does not depend on when the nodes are stopped. Real time: nothing to wait for."""
        if not self.spec.lockstep:
            return
        mon = self._mon()
        steps = int(self.params[topics.PLANT_NODE].get("lockstep_steps", 0)) or lockstep_steps(self.spec, self.params)
        end_ns = LOCKSTEP_START_NS + steps * self._period_ns()
        deadline = time.monotonic() + timeout_s
        while mon.now_ns() < end_ns:
            self._check_lockstep(started=True)
            self.check_alive()
            if time.monotonic() > deadline:
                raise ExperimentError(f"lockstep: sim time {mon.now_ns()} ns did not reach {end_ns} ns within "
                                      f"{timeout_s:g} s")
            mon.spin(0.05)
        self.finished_wall_s = time.monotonic()
        self.lockstep_sim_s = (end_ns - LOCKSTEP_START_NS) * 1.0e-9
        quiet_deadline = time.monotonic() + 10.0
        while True:
            seen = mon.previews_seen
            mon.spin(0.5)
            if mon.previews_seen == seen or time.monotonic() > quiet_deadline:
                break
        self._check_lockstep(started=True)

    def _period_ns(self) -> int:
        return lockstep_period_ns(self.params)

    def stop_node(self, name: str) -> int:
        """Stop one node now (SIGINT first); its exit code. Only with one process per node."""
        if name not in self.procs:
            raise ExperimentError(f"node {name} has no process of its own (composed: {sorted(self.procs)})")
        code = stop_processes([self.procs[name]])[name]
        self.exit_codes[name] = code
        return code

    def stop(self) -> dict[str, int]:
        """Stop every node: the loop's nodes first, the recorder last (it closes the bag); exit codes."""
        if not self._released:  # stopped during the watch (a signal): the processes end at their gates
            self._cancel_gated()
        for name in list(self.stopped):  # a stopped process cannot act on SIGINT
            self.procs[name].send(signal.SIGCONT)
        self.stopped.clear()
        for group in (*STOP_ORDER, (COMPOSED_PROCESS,)):
            running = [self.procs[n] for n in group if n in self.procs and n not in self.exit_codes]
            if running:
                holds_bag = group[0] in (topics.RECORDER_NODE, COMPOSED_PROCESS)
                self.exit_codes.update(stop_processes(running, sigint_wait_s=8.0 if holds_bag else 5.0))
        if self.monitor is not None:
            self.monitor.close()
            self.monitor = None
        if self._lock is not None:
            self._lock.release()
            self._lock = None
        return dict(self.exit_codes)

    def _mon(self) -> _Monitor:
        if self.monitor is None:
            raise ExperimentError("the experiment is not running")
        return self.monitor
