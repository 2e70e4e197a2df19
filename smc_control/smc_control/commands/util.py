"""What the ``smc`` subcommands share on their command line: a refusal is a :class:`UsageError`
(exit code 2), printed once as ``smc <command>: <message>`` by the command's ``main``."""

from __future__ import annotations

import argparse
from typing import Any

from smc_msgs_py.errors import RefusedError

__all__ = ["ArgumentParser", "UsageError", "format_cell"]


class UsageError(RefusedError):
    """A command-line value was refused (exit code 2)."""


class ArgumentParser(argparse.ArgumentParser):
    """argparse, raising :class:`UsageError` with argparse's message instead of printing and exiting."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(message)


def format_cell(value: Any, digits: int) -> str:
    """A value as a table cell: ``-`` for none, a float to ``digits`` significant digits, anything else as text."""
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)
