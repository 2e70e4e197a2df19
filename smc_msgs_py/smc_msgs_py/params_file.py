"""ROS 2 parameters files, read as rcl reads them, for the project's own commands.

A file maps node names to ``ros__parameters``::

    /**:                      # every node
      ros__parameters: {use_sim_time: false}
    /bench1/controller:       # one node, by fully qualified name (``controller`` alone means ``/controller``)
      ros__parameters:
        law: super_twisting
        super_twisting: {k1: 250.0}    # nested keys are the dotted name super_twisting.k1

Node names may use the wildcards ``*`` (one name token) and ``**`` (any number of tokens), as rcl does. The nodes
themselves get the file through ``--ros-args --params-file`` and rcl applies it; this module is for what runs
before or beside them (``smc sim --params-file``, the checks of ``smc run``): it parses the file once into plain
values and says which sections apply to a node. Every problem is a :class:`ParameterError` of one line.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from smc_msgs_py.schema import ParameterError

__all__ = ["ParamsFile", "load_yaml", "read_params_file"]

_KEY = "ros__parameters"


def _flatten(prefix: str, value: Any, out: dict[str, Any], where: str) -> None:
    if isinstance(value, Mapping):
        for key, item in value.items():
            _flatten(f"{prefix}.{key}" if prefix else str(key), item, out, where)
        return
    if isinstance(value, list) and any(isinstance(v, (Mapping, list)) for v in value):
        raise ParameterError(f"{where}: parameter {prefix!r} holds a nested list or mapping; a ROS parameter "
                             "is a scalar or a flat list")
    out[prefix] = value


def _fqn(name: str) -> str:
    return name if name.startswith("/") else "/" + name


def _pattern(section: str) -> re.Pattern[str]:
    """rcl's node-name wildcards: ``**`` any number of tokens (zero included), ``*`` exactly one token."""
    parts = []
    for token in _fqn(section).strip("/").split("/"):
        if token == "**":
            parts.append(r"(?:/[^/]+)*")
        else:
            parts.append("/" + re.escape(token).replace(r"\*", "[^/]+"))
    return re.compile("".join(parts) or "/")


class ParamsFile:
    """A parsed parameters file: its sections in file order, each a node pattern and flat ``{name: value}``."""

    def __init__(self, path: Path, sections: list[tuple[str, dict[str, Any]]]) -> None:
        self.path = path
        self.sections = sections

    def matches(self, section: str, node_fqn: str) -> bool:
        return _pattern(section).fullmatch(_fqn(node_fqn)) is not None

    def for_node(self, node_fqn: str) -> dict[str, Any]:
        """The values rcl gives the node ``node_fqn`` (``/ns/name``): every matching section, later ones winning."""
        values: dict[str, Any] = {}
        for section, params in self.sections:
            if self.matches(section, node_fqn):
                values.update(params)
        return values

    def unmatched_sections(self, node_fqns: Iterable[str]) -> list[str]:
        """Sections that apply to none of the given nodes (a misspelt node name, most often)."""
        nodes = list(node_fqns)
        return [s for s, _ in self.sections if not any(self.matches(s, n) for n in nodes)]


def load_yaml(path: str | Path) -> Any:
    """The YAML document of ``path``; ParameterError (one line, naming the file) if it is missing or not YAML."""
    import yaml

    try:
        text = Path(path).read_text()
    except OSError as err:
        raise ParameterError(f"parameters file {path}: cannot be read ({err.strerror or err})") from None
    class Loader(yaml.SafeLoader):
        """Safe YAML, and a ``!!python/tuple`` read as a list: launch_ros writes a list parameter so (it dumps the
        tuples it normalizes lists into), and rcl's own parser reads the sequence and ignores the tag."""

    Loader.add_constructor("tag:yaml.org,2002:python/tuple", lambda loader, node: loader.construct_sequence(node))
    try:
        return yaml.load(text, Loader=Loader)  # a SafeLoader with one more sequence tag
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        raise ParameterError(f"parameters file {path}: not valid YAML{at}") from None


def read_params_file(path: str | Path) -> ParamsFile:
    """Parse ``path``; ParameterError (one line, naming the file) if it is missing, not YAML or not a params file."""
    path = Path(path)
    doc = load_yaml(path)
    if not isinstance(doc, Mapping):
        raise ParameterError(f"parameters file {path}: want a mapping of node names to {_KEY}")
    sections: list[tuple[str, dict[str, Any]]] = []
    for node, body in doc.items():
        where = f"parameters file {path}, node {node}"
        if not isinstance(body, Mapping) or _KEY not in body:
            raise ParameterError(f"{where}: want a {_KEY} mapping under the node name")
        params: dict[str, Any] = {}
        _flatten("", body[_KEY] or {}, params, where)
        sections.append((str(node), params))
    return ParamsFile(path, sections)
