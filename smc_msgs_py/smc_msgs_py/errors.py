"""The root of the project's own exceptions.

Every error the project raises on purpose derives from :class:`SmcError`, so a caller can tell the project's
refusals and failures from a bug. :class:`RefusedError` is the branch a command reports as one line and exit
code 2: a value, a request or an input was refused and nothing was done. Each class also derives from the
builtin it stands for (``ValueError``, ``RuntimeError``) where code catches it by that.
"""

from __future__ import annotations

__all__ = ["RefusedError", "SmcError"]


class SmcError(Exception):
    """An error of this project (a refusal or a failure it detected), not a bug."""


class RefusedError(SmcError):
    """An input was refused before anything was done: a command reports it in one line, exit code 2."""
