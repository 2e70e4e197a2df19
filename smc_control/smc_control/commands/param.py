"""``smc param``: list, get, describe and set the parameters of a running node (what ``ros2 param`` does).

    smc param list NODE
    smc param get NODE NAME
    smc param describe NODE NAME
    smc param set NODE NAME VALUE
    options: --timeout S   how long to wait for the node and for each answer (s, default 5)

It talks to the node's standard parameter services (``rcl_interfaces`` ListParameters, GetParameters,
DescribeParameters, SetParameters) from a short-lived rclpy node in its own context.

Choices made here:

- VALUE is parsed by the type the node declared for the parameter (DescribeParameters); a parameter declared with
  dynamic typing takes the type of its current value, and only a parameter with neither is typed from the text
  (bool words, then integer, then double, then string; ``[a, b]`` for arrays). Booleans accept
  true/false/yes/no/on/off/1/0; arrays are written ``[1.0, 2.0]`` or ``1.0,2.0``; an integer parameter refuses
  ``2.5`` rather than rounding it.
- ``get`` prints the bare value (``true``, ``3``, ``0.25``, ``[1.0, 2.0]``, a string as is), so scripts can use it.
- Finding the node is DDS discovery: a newcomer is usually found when one of the running participants next
  announces itself, which Fast DDS does every 3 s by default, so a call may take up to about 3 s to start
  (docs/recording.md). The services are polled every 20 ms up to ``--timeout``; a request that changes nothing
  is sent again until it is answered, a ``set`` goes out once after an empty set has had its answer
  (:mod:`smc_control.runtime.param_client`: a reply can be lost while the server's side of the discovery
  catches up).
- Exit codes (those of ``smc``): 0 done; 1 the node refused the new value (its reason is printed) or did not
  answer; 2 the command line was wrong, the node was not found within ``--timeout``, the parameter is not
  declared, or VALUE does not parse as the parameter's type.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, ParameterValue
from rclpy.context import Context
from rclpy.exceptions import InvalidServiceNameException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter_client import AsyncParameterClient
from rclpy.signals import SignalHandlerOptions
from rclpy.validate_full_topic_name import validate_full_topic_name

from smc_control.runtime.param_client import ParameterClient
from smc_msgs_py.environment import apply_defaults
from smc_msgs_py.errors import SmcError

__all__ = [
    "TYPE_NAMES",
    "ParamClient",
    "ParamServiceError",
    "format_value",
    "from_parameter_value",
    "main",
    "parse_value",
    "to_parameter_value",
]

DEFAULT_TIMEOUT_S = 5.0

TYPE_NAMES: dict[int, str] = {
    ParameterType.PARAMETER_NOT_SET: "not set",
    ParameterType.PARAMETER_BOOL: "bool",
    ParameterType.PARAMETER_INTEGER: "integer",
    ParameterType.PARAMETER_DOUBLE: "double",
    ParameterType.PARAMETER_STRING: "string",
    ParameterType.PARAMETER_BYTE_ARRAY: "byte array",
    ParameterType.PARAMETER_BOOL_ARRAY: "bool array",
    ParameterType.PARAMETER_INTEGER_ARRAY: "integer array",
    ParameterType.PARAMETER_DOUBLE_ARRAY: "double array",
    ParameterType.PARAMETER_STRING_ARRAY: "string array",
}

_FIELDS: dict[int, str] = {
    ParameterType.PARAMETER_BOOL: "bool_value",
    ParameterType.PARAMETER_INTEGER: "integer_value",
    ParameterType.PARAMETER_DOUBLE: "double_value",
    ParameterType.PARAMETER_STRING: "string_value",
    ParameterType.PARAMETER_BYTE_ARRAY: "byte_array_value",
    ParameterType.PARAMETER_BOOL_ARRAY: "bool_array_value",
    ParameterType.PARAMETER_INTEGER_ARRAY: "integer_array_value",
    ParameterType.PARAMETER_DOUBLE_ARRAY: "double_array_value",
    ParameterType.PARAMETER_STRING_ARRAY: "string_array_value",
}
_ELEMENT: dict[int, int] = {
    ParameterType.PARAMETER_BOOL_ARRAY: ParameterType.PARAMETER_BOOL,
    ParameterType.PARAMETER_INTEGER_ARRAY: ParameterType.PARAMETER_INTEGER,
    ParameterType.PARAMETER_BYTE_ARRAY: ParameterType.PARAMETER_INTEGER,
    ParameterType.PARAMETER_DOUBLE_ARRAY: ParameterType.PARAMETER_DOUBLE,
    ParameterType.PARAMETER_STRING_ARRAY: ParameterType.PARAMETER_STRING,
}
_TRUE = {"true", "yes", "on", "1"}
_FALSE = {"false", "no", "off", "0"}


class ParamServiceError(SmcError):
    """A failure with its exit code and the message to print."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


# --------------------------------------------------------------------------------------------------------------
# Values: text <-> Python <-> rcl_interfaces/ParameterValue (pure functions)


def _unquote(text: str) -> str:
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"":
        return text[1:-1]
    return text


def _parse_scalar(text: str, kind: int) -> Any:
    word = text.strip()
    if kind == ParameterType.PARAMETER_BOOL:
        if word.lower() in _TRUE:
            return True
        if word.lower() in _FALSE:
            return False
        raise ValueError(f"{text!r} is not a bool (true/false)")
    if kind == ParameterType.PARAMETER_INTEGER:
        try:
            return int(word)
        except ValueError:
            raise ValueError(f"{text!r} is not an integer") from None
    if kind == ParameterType.PARAMETER_DOUBLE:
        try:
            return float(word)
        except ValueError:
            raise ValueError(f"{text!r} is not a number") from None
    return _unquote(word)


def _split_array(text: str) -> list[str]:
    body = text.strip()
    if body.startswith("[") and body.endswith("]"):
        body = body[1:-1]
    return [] if not body.strip() else [item.strip() for item in body.split(",")]


def parse_value(text: str, kind: int) -> Any:
    """Parse command-line text as a parameter of type ``kind`` (a ``ParameterType`` code).

    ``PARAMETER_NOT_SET`` infers the type from the text. Raises ``ValueError`` with the reason.
    """
    if kind == ParameterType.PARAMETER_NOT_SET:
        return parse_value(text, _infer_type(text))
    if kind == ParameterType.PARAMETER_STRING:
        return text
    if kind in _ELEMENT:
        items = [_parse_scalar(item, _ELEMENT[kind]) for item in _split_array(text)]
        if kind == ParameterType.PARAMETER_BYTE_ARRAY:
            if any(not 0 <= b <= 255 for b in items):
                raise ValueError(f"{text!r}: bytes must be integers 0..255")
            return bytes(items)
        return items
    if kind in _FIELDS:
        return _parse_scalar(text, kind)
    raise ValueError(f"parameter type {kind} unknown")


def _infer_type(text: str) -> int:
    word = text.strip()
    if word.startswith("[") and word.endswith("]"):
        items = _split_array(word)
        element = _infer_type(items[0]) if items else ParameterType.PARAMETER_STRING
        if element == ParameterType.PARAMETER_INTEGER and any(
            _infer_type(i) == ParameterType.PARAMETER_DOUBLE for i in items
        ):
            element = ParameterType.PARAMETER_DOUBLE
        return {v: k for k, v in _ELEMENT.items() if k != ParameterType.PARAMETER_BYTE_ARRAY}[element]
    if word.lower() in ("true", "false"):
        return ParameterType.PARAMETER_BOOL
    for kind in (ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_DOUBLE):
        try:
            _parse_scalar(word, kind)
            return kind
        except ValueError:
            pass
    return ParameterType.PARAMETER_STRING


def to_parameter_value(value: Any, kind: int) -> ParameterValue:
    """A Python value of type ``kind`` as an ``rcl_interfaces/ParameterValue``."""
    msg = ParameterValue(type=kind)
    if kind == ParameterType.PARAMETER_BYTE_ARRAY:
        msg.byte_array_value = [bytes([b]) for b in value]
    elif kind in _ELEMENT:
        setattr(msg, _FIELDS[kind], list(value))
    elif kind != ParameterType.PARAMETER_NOT_SET:
        setattr(msg, _FIELDS[kind], value)
    return msg


def from_parameter_value(msg: ParameterValue) -> Any:
    """The Python value a ``ParameterValue`` holds (None when not set; arrays as lists, bytes as bytes)."""
    if msg.type == ParameterType.PARAMETER_NOT_SET:
        return None
    value = getattr(msg, _FIELDS[msg.type])
    if msg.type == ParameterType.PARAMETER_BYTE_ARRAY:
        return b"".join(value) if value and isinstance(value[0], bytes) else bytes(value)
    if msg.type in _ELEMENT:
        return [v.item() if hasattr(v, "item") else v for v in value]
    return value


def format_value(value: Any) -> str:
    """Text for a parameter value that :func:`parse_value` reads back to the same value."""
    if value is None:
        return "(not set)"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    if isinstance(value, bytes):
        return "[" + ", ".join(str(b) for b in value) + "]"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    return str(value)


# --------------------------------------------------------------------------------------------------------------
# The client


def node_path(name: str) -> str:
    """``controller`` -> ``/controller``; a namespaced ``/ns/name`` is kept. Refuses invalid names."""
    path = name if name.startswith("/") else "/" + name
    try:
        validate_full_topic_name(path, is_service=True)
    except InvalidServiceNameException:
        raise ParamServiceError(f"invalid node name {name!r}", 2) from None
    return path


class ParamClient:
    """A short-lived node in its own context calling one node's parameter services (rclpy's
    ``AsyncParameterClient`` through :class:`~smc_control.runtime.param_client.ParameterClient`); a failure is a
    :class:`ParamServiceError` with its exit code."""

    def __init__(self, target: str, timeout_s: float) -> None:
        self.target = node_path(target)
        self.timeout_s = timeout_s
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node(
            f"smc_param_{os.getpid()}", context=self.context, start_parameter_services=False, enable_rosout=False
        )
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.client = ParameterClient(AsyncParameterClient(self.node, self.target), self.executor)
        self._ready = False

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.context.try_shutdown()

    def __enter__(self) -> ParamClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _answer(self, service: str, call: Callable[[float], Any]) -> Any:
        """``call(timeout_s)``'s answer; exit 2 if the node's services did not appear, 1 if it did not answer."""
        if not self._ready and not self.client.ready(self.timeout_s):
            nodes = sorted(
                (ns.rstrip("/") + "/" + n) for n, ns in self.node.get_node_names_and_namespaces()
                if n != self.node.get_name()
            )
            raise ParamServiceError(
                f"no node {self.target} (its parameter services did not appear within {self.timeout_s:g} s); "
                f"nodes seen: {', '.join(nodes) or 'none'}",
                2,
            )
        self._ready = True
        answer = call(self.timeout_s)
        if answer is None:
            raise ParamServiceError(f"{self.target}/{service} did not answer within {self.timeout_s:g} s", 1)
        return answer

    def list_names(self) -> list[str]:
        return sorted(self._answer("list_parameters", self.client.list).result.names)

    def describe(self, names: Sequence[str]) -> list[ParameterDescriptor]:
        """Descriptors in ``names`` order; an undeclared name raises ParamServiceError (exit 2) listing the declared."""
        descriptors = self._answer("describe_parameters", lambda t: self.client.describe(names, t)).descriptors
        if len(descriptors) != len(names):  # rclpy answers an empty list when one name is not declared
            declared = set(self.list_names())
            unknown = [n for n in names if n not in declared]
            raise ParamServiceError(
                f"node {self.target} has no parameter {', '.join(unknown) or ', '.join(names)}; "
                f"declared: {', '.join(sorted(declared))}",
                2,
            )
        return list(descriptors)

    def get(self, names: Sequence[str]) -> list[ParameterValue]:
        return list(self._answer("get_parameters", lambda t: self.client.get(names, t)).values)

    def set(self, name: str, value: ParameterValue) -> tuple[bool, str]:
        parameter = ParameterMsg(name=name, value=value)
        (result,) = self._answer("set_parameters", lambda t: self.client.set([parameter], t)).results
        return bool(result.successful), str(result.reason)


# --------------------------------------------------------------------------------------------------------------
# Commands


def _cmd_list(client: ParamClient) -> None:
    names = client.list_names()
    if not names:
        print(f"{client.target}: no parameters")
        return
    descriptors = client.describe(names)
    values = client.get(names)
    width = max(len(n) for n in names)
    for name, desc, value in zip(names, descriptors, values, strict=True):
        flags = "  (read-only)" if desc.read_only else ""
        text = f"{name:<{width}}  {TYPE_NAMES.get(value.type, '?'):<13}  {format_value(from_parameter_value(value))}"
        note = f"  # {desc.description}" if desc.description else ""
        print(f"{text}{flags}{note}")


def _cmd_get(client: ParamClient, name: str) -> None:
    client.describe([name])  # refuses an undeclared name clearly
    (value,) = client.get([name])
    print(format_value(from_parameter_value(value)))


def _cmd_describe(client: ParamClient, name: str) -> None:
    (desc,) = client.describe([name])
    print(f"{name}: {TYPE_NAMES.get(desc.type, '?')}{' (read-only)' if desc.read_only else ''}")
    if desc.description:
        print(f"  {desc.description}")
    for r in desc.floating_point_range:
        print(f"  range [{r.from_value:g}, {r.to_value:g}]" + (f" step {r.step:g}" if r.step else ""))
    for r in desc.integer_range:
        print(f"  range [{r.from_value}, {r.to_value}]" + (f" step {r.step}" if r.step > 1 else ""))
    if desc.additional_constraints:
        print(f"  constraints: {desc.additional_constraints}")


def _cmd_set(client: ParamClient, name: str, text: str) -> None:
    (desc,) = client.describe([name])
    kind = desc.type
    if kind == ParameterType.PARAMETER_NOT_SET or desc.dynamic_typing:
        (current,) = client.get([name])
        kind = current.type if current.type != ParameterType.PARAMETER_NOT_SET else kind
    try:
        value = parse_value(text, kind)
    except ValueError as err:
        raise ParamServiceError(f"{client.target} {name} is {TYPE_NAMES.get(kind, '?')}: {err}", 2) from None
    kind = kind if kind != ParameterType.PARAMETER_NOT_SET else _infer_type(text)
    ok, reason = client.set(name, to_parameter_value(value, kind))
    if not ok:
        why = reason or "no reason given"
        raise ParamServiceError(f"{client.target} refused {name} = {format_value(value)}: {why}", 1)
    print(f"{client.target}: {name} = {format_value(value)}")


def _parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--timeout", type=float, default=argparse.SUPPRESS,
                        help=f"seconds to wait for the node and for each answer (default {DEFAULT_TIMEOUT_S:g})")
    parser = argparse.ArgumentParser(prog="smc param", description="Parameters of a running node.", parents=[common])
    sub = parser.add_subparsers(dest="action", required=True)
    sub.add_parser("list", help="every parameter with type and value", parents=[common]).add_argument("node")
    for action, text in (("get", "print one value"), ("describe", "type, range, description")):
        p = sub.add_parser(action, help=text, parents=[common])
        p.add_argument("node")
        p.add_argument("name")
    p = sub.add_parser("set", help="set one value (parsed by the declared type)", parents=[common])
    p.add_argument("node")
    p.add_argument("name")
    p.add_argument("value")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """``smc param``; returns the exit code."""
    try:
        args = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    except SystemExit as exit_:
        return int(exit_.code or 0)
    timeout_s = float(getattr(args, "timeout", DEFAULT_TIMEOUT_S))
    if not timeout_s > 0:
        print("smc param: --timeout must be > 0 s", file=sys.stderr)
        return 2
    apply_defaults()
    try:
        with ParamClient(args.node, timeout_s) as client:
            if args.action == "list":
                _cmd_list(client)
            elif args.action == "get":
                _cmd_get(client, args.name)
            elif args.action == "describe":
                _cmd_describe(client, args.name)
            else:
                _cmd_set(client, args.name, args.value)
    except ParamServiceError as err:
        print(f"smc param: {err}", file=sys.stderr)
        return err.code
    return 0


if __name__ == "__main__":
    sys.exit(main())
