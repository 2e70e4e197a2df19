"""Names of plants, laws and trajectories: the same on the command line and in ROS parameters.

Every plant, law and trajectory is a Python entry point of a group of :data:`GROUPS` (``smc.plants``,
``smc.laws``, ``smc.trajectories``), ``NAME = module:Class``. The project's own are declared in its packages'
``setup.py``, the first users of the contract; a plugin package declares its own the same way
(docs/extending.md). The registries list names without importing anything (what ``--help`` and the "accepted:"
lists show); a class is imported when its name is first used, and a plugin's class is then checked against the
contract of its kind (the ``check`` given to its :class:`Registry`).

A bad entry never harms the others: a malformed name or value, or a name that clashes with a built-in or an
earlier plugin, is left out (said once on stderr, in one line); an import error or a class that breaks the
contract is refused when the name is used, in one line naming the plugin, its package and version and what is
wrong (:class:`~smc_msgs_py.schema.ParameterError`: exit 2 in the commands, the nodes refuse to start).
"""

from __future__ import annotations

import functools
import importlib
import re
import sys
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from importlib import metadata
from typing import TYPE_CHECKING, Any

from smc_msgs_py.schema import ParameterError, from_mapping

if TYPE_CHECKING:
    from smc_plant_sim.trajectory_base import Trajectory

__all__ = ["GROUPS", "PLANTS", "PLANT_JOINTS", "PROJECT_PACKAGES", "TRAJECTORIES", "Entry", "Registry",
           "make_trajectory", "plant_class", "plant_joints", "trajectory_class"]

GROUPS = {"plant": "smc.plants", "law": "smc.laws", "trajectory": "smc.trajectories"}
"""The entry-point group of each kind."""
PROJECT_PACKAGES = frozenset({"smc_plant_sim", "smc_control", "smc_msgs_py"})
"""The project's own distributions (normalized names): their entries are the built-ins."""

_NAME = re.compile(r"[a-z][a-z0-9_]*\Z")
_VALUE = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_][\w.]*\Z")


@dataclass(frozen=True)
class Entry:
    """One registered name: its ``module:Class``, the distribution declaring it and its version."""

    kind: str
    name: str
    value: str
    package: str
    version: str
    builtin: bool

    @property
    def origin(self) -> str:
        return f"{self.package} {self.version}"

    def describe(self) -> str:
        """``plant plugin 'dc_motor' (smc-example-plugins 0.1.0)``: how a message names it."""
        return f"{self.kind} plugin {self.name!r} ({self.origin})"


def _normal(name: str) -> str:
    return re.sub(r"[-_.]+", "_", name).lower()


@functools.cache
def _entry_points(group: str) -> tuple[metadata.EntryPoint, ...]:
    return tuple(metadata.entry_points(group=group))


def _warn(message: str) -> None:
    print(f"smc: {message}", file=sys.stderr)


class Registry(Mapping[str, str]):
    """The names of one kind (``name -> "module:Class"``), read once from the entry points of its group: the
    built-ins first in the order of ``order`` (the controller's ``law_index`` is a position in this order), then
    the plugins by name. ``check(entry, obj)`` checks a plugin's class against the kind's contract when it is
    first loaded (ParameterError naming what is wrong)."""

    def __init__(self, kind: str, order: tuple[str, ...] = (),
                 check: Callable[[Entry, Any], None] | None = None) -> None:
        self.kind, self.group, self.order, self.check = kind, GROUPS[kind], order, check
        self._entries: dict[str, Entry] | None = None
        self._problems: dict[str, str] = {}
        self._loaded: dict[str, Any] = {}

    def reload(self) -> None:
        """Read the entry points again (a package installed or removed since: tests, a long-lived tool)."""
        _entry_points.cache_clear()
        self._entries, self._problems, self._loaded = None, {}, {}

    def entries(self) -> dict[str, Entry]:
        if self._entries is None:
            self._entries = self._scan()
        return self._entries

    def _scan(self) -> dict[str, Entry]:
        found: dict[str, Entry] = {}
        for ep in _entry_points(self.group):
            dist = getattr(ep, "dist", None)
            package = str(dist.metadata["Name"]) if dist is not None else "?"
            entry = Entry(self.kind, ep.name, ep.value, package, str(dist.version) if dist is not None else "?",
                          _normal(package) in PROJECT_PACKAGES)
            problem = ""
            if not _NAME.match(ep.name):
                problem = "malformed entry point: the name must be lowercase letters, digits and _"
            elif not _VALUE.match(ep.value.replace(" ", "")):
                problem = f"malformed entry point {ep.value!r} (expected module:Class)"
            elif ep.name in found:
                other = found[ep.name]
                problem = (f"the name clashes with the built-in {self.kind} {ep.name!r}" if other.builtin
                           else f"the name clashes with the {other.describe()}") + " (that one is kept)"
                if entry.builtin and not other.builtin:  # a built-in always wins its name
                    found[ep.name], entry, other = entry, other, entry
                    problem = f"the name clashes with the built-in {self.kind} {ep.name!r} (that one is kept)"
            if problem:
                why = f"{entry.describe()} in group {self.group}: {problem}"
                self._problems.setdefault(ep.name, why)
                _warn(f"{why}; left out")
                continue
            found[ep.name] = entry
        rank = {name: i for i, name in enumerate(self.order)}
        ordered = sorted(found.values(), key=lambda e: (not e.builtin, rank.get(e.name, len(rank)), e.name))
        return {e.name: e for e in ordered}

    def __getitem__(self, name: str) -> str:
        return self.entries()[name].value

    def __iter__(self) -> Iterator[str]:
        return iter(self.entries())

    def __len__(self) -> int:
        return len(self.entries())

    def __contains__(self, name: object) -> bool:
        return name in self.entries()

    def unknown(self, name: str) -> ParameterError:
        """The refusal of a name that is not registered (naming the entry's problem when it was left out)."""
        if name in self._problems:
            return ParameterError(self._problems[name])
        return ParameterError(f"unknown {self.kind} {name!r}; accepted: {', '.join(self)}")

    def load(self, name: str) -> Any:
        """The class registered as ``name`` (imported once; a plugin's checked against the contract)."""
        if name in self._loaded:
            return self._loaded[name]
        if name not in self:
            raise self.unknown(name)
        entry = self.entries()[name]
        module, _, attr = entry.value.replace(" ", "").partition(":")
        try:
            obj: Any = importlib.import_module(module)
            for part in attr.split("."):
                obj = getattr(obj, part)
        except Exception as err:
            if entry.builtin:
                raise
            detail = str(err).strip().splitlines()
            raise ParameterError(f"{entry.describe()}: cannot be loaded from {entry.value}: {type(err).__name__}"
                                 + (f": {detail[0]}" if detail else "")) from None
        if not entry.builtin and self.check is not None:
            self.check(entry, obj)
        self._loaded[name] = obj
        return obj

    def entry(self, name: str) -> Entry:
        if name not in self:
            raise self.unknown(name)
        return self.entries()[name]


def _check_plant(entry: Entry, obj: Any) -> None:
    from smc_plant_sim.kernel_plant import check_plant_class

    check_plant_class(entry, obj)


def _check_trajectory(entry: Entry, obj: Any) -> None:
    from smc_plant_sim.trajectory_base import Trajectory

    if not (isinstance(obj, type) and issubclass(obj, Trajectory)):
        raise ParameterError(f"{entry.describe()}: {entry.value} is not a subclass of "
                             "smc_plant_sim.trajectory_base.Trajectory")
    from smc_plant_sim.kernel_plant import check_schema

    check_schema(entry, getattr(obj, "params_type", None))


PLANTS = Registry("plant", ("egr", "sea", "spherical"), _check_plant)
TRAJECTORIES = Registry("trajectory", ("egr_benchmark", "sea_case1", "sea_case2", "step", "staircase", "ramp", "sine"),
                        _check_trajectory)

PLANT_JOINTS: dict[str, tuple[str, ...]] = {"egr": ("valve",), "sea": ("load", "motor"),
                                            "spherical": ("alpha", "beta", "gamma")}
"""The built-in plants' ``joint_names`` without importing their modules (which load their compiled kernels): what
a reader of bags needs to tell the plant's ``/joint_states`` samples from another publisher's
(``tests/test_plant_registry.py`` checks them against the classes); :func:`plant_joints` covers plugins too."""


def plant_joints(name: str) -> tuple[str, ...]:
    """A plant's ``joint_names``: the built-ins' without importing them, a plugin's from its class."""
    joints = PLANT_JOINTS.get(name)
    return joints if joints is not None else tuple(plant_class(name).joint_names)


def plant_class(name: str) -> Any:
    return PLANTS.load(name)


def trajectory_class(name: str) -> Any:
    return TRAJECTORIES.load(name)


def make_trajectory(name: str, overrides: Mapping[str, Any] | None = None, *, n_joints: int = 1) -> Trajectory:
    """A reference trajectory by registry name, its parameters from ``overrides`` over its defaults."""
    cls = trajectory_class(name)
    traj: Trajectory = cls(from_mapping(cls.params_type, dict(overrides or {})), n_joints=n_joints)
    return traj
