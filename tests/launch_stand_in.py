"""A stand-in for ROS 2's ``launch`` and ``launch_ros`` (neither is on PyPI), and a launch file loaded as launch does.

:func:`install` makes every module under ``launch`` and ``launch_ros`` importable; each name a launch file imports
from them is a class whose instances keep the arguments they were built with (``args``, ``kwargs``).
:func:`load_description` loads a launch file the way ``launch`` does
(``launch.launch_description_sources.python_launch_file_utilities``: a ``SourceFileLoader`` module named
``python_launch_file``, then its ``generate_launch_description()``), which is also what ``ros2 launch --show-args``
does. Standard library only: a test runs it in a Python process without the project's packages
(``python -I -S``).
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import sys
import types
from collections.abc import Sequence
from typing import Any

ROOTS = ("launch", "launch_ros")


class Recorded:
    """Stand-in for a launch action, substitution, event handler or description: keeps its arguments."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.args = args
        self.kwargs = kwargs


class _RecordingModule(types.ModuleType):
    def __getattr__(self, name: str) -> type[Recorded]:
        if name.startswith("__"):
            raise AttributeError(name)
        kind = type(name, (Recorded,), {"__module__": self.__name__})
        setattr(self, name, kind)
        return kind


class _Finder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, fullname: str, path: Sequence[str] | None, target: Any = None) -> Any:
        if fullname.partition(".")[0] not in ROOTS:
            return None
        return importlib.machinery.ModuleSpec(fullname, self, is_package=True)

    def create_module(self, spec: Any) -> types.ModuleType:
        return _RecordingModule(spec.name)

    def exec_module(self, module: types.ModuleType) -> None:
        """Nothing to run: the module makes its names when they are asked for."""


FINDER = _Finder()


def install() -> None:
    """Put the stand-in first on the import path (:func:`uninstall` takes it away with the modules it made)."""
    sys.meta_path.insert(0, FINDER)


def uninstall() -> None:
    if FINDER in sys.meta_path:
        sys.meta_path.remove(FINDER)
    for name in [n for n in sys.modules if n.partition(".")[0] in ROOTS]:
        del sys.modules[name]


def load_description(path: str) -> Any:
    """``generate_launch_description()`` of the launch file at ``path``, loaded as launch loads it."""
    loader = importlib.machinery.SourceFileLoader("python_launch_file", path)
    spec = importlib.util.spec_from_loader(loader.name, loader)
    assert spec is not None
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module.generate_launch_description()


def actions(description: Any) -> list[Recorded]:
    """The actions a (stand-in) ``LaunchDescription`` was built with."""
    (entities,) = description.args
    return list(entities)


def named(entities: list[Recorded], kind: str) -> list[Recorded]:
    return [e for e in entities if type(e).__name__ == kind]


def arguments(description: Any) -> dict[str, dict[str, Any]]:
    """Each declared launch argument: its default, description and choices (what ``--show-args`` prints)."""
    return {a.args[0]: {key: a.kwargs.get(key) for key in ("default_value", "description", "choices")}
            for a in named(actions(description), "DeclareLaunchArgument")}
