"""Seeded sampling of scenario parameters for ``smc campaign`` and ``smc tune``.

A spec is ``NAME=DIST`` with DIST one of

    uniform(a,b)      a <= x < b                          (a < b)
    normal(mu,sigma)  Gaussian                            (sigma > 0)
    loguniform(a,b)   log x uniform on [log a, log b)     (0 < a < b)
    [v1,v2,...]       one of the values, equally likely

NAME is any name ``smc sim --param`` accepts (``temperature_c``, ``plant.load_torque_nm``,
``model.resistance_20c_ohm``, a gain ``k1``...), resolved to its batch axis by the caller.
DIST is read as a Python expression (:mod:`ast`), so ``normal(3.35, 0.1)``, ``1e-3`` and
``-2`` are written as in Python. Every refusal is a :class:`ParameterError` of one line that
names the spec.

:func:`sample` draws every axis from one ``numpy.random.Generator`` seeded with ``seed``,
axis after axis in the order given: the same specs and seed give the same values.
"""

from __future__ import annotations

import ast
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from smc_msgs_py.schema import ParameterError

__all__ = ["DISTRIBUTIONS", "Distribution", "parse_distribution", "parse_vary", "read_expression", "sample"]

DISTRIBUTIONS = ("uniform", "normal", "loguniform", "list")


@dataclass(frozen=True)
class Distribution:
    """One parameter's distribution: ``kind`` in :data:`DISTRIBUTIONS`, its numbers in ``args``."""

    kind: str
    args: tuple[float, ...]

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        a = self.args
        if self.kind == "uniform":
            return rng.uniform(a[0], a[1], n)
        if self.kind == "normal":
            return rng.normal(a[0], a[1], n)
        if self.kind == "loguniform":
            return np.exp(rng.uniform(np.log(a[0]), np.log(a[1]), n))
        return rng.choice(np.asarray(a, dtype=float), n)

    @property
    def bounds(self) -> tuple[float, float]:
        """The smallest and largest value a draw can take (``normal``: infinite)."""
        if self.kind == "normal":
            return -np.inf, np.inf
        return min(self.args), max(self.args)

    def text(self) -> str:
        if self.kind == "list":
            return "[" + ",".join(f"{v:g}" for v in self.args) + "]"
        return f"{self.kind}(" + ",".join(f"{v:g}" for v in self.args) + ")"


def _number(node: ast.expr, where: str) -> float:
    try:
        value = ast.literal_eval(node)
    except ValueError:
        value = None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise ParameterError(f"{where}: {ast.unparse(node)!r} is not a finite number")
    return float(value)


def read_expression(text: str, where: str, expected: str) -> ast.expr:
    """``text`` parsed (never evaluated) as one Python expression; ParameterError ``where: expected`` if it is not
    one. The command line's small languages (distributions, specs, objectives) are read this way."""
    try:
        return ast.parse(text.strip(), mode="eval").body
    except SyntaxError:
        raise ParameterError(f"{where}: {expected}") from None


def parse_distribution(text: str, where: str) -> Distribution:
    """``uniform(a,b)``, ``normal(mu,sigma)``, ``loguniform(a,b)`` or ``[v1,v2,...]``; ``where`` prefixes errors."""
    accepted = "accepted: uniform(a,b), normal(mu,sigma), loguniform(a,b), [v1,v2,...]"
    node = read_expression(text, where, f"cannot read {text!r}; {accepted}")
    if isinstance(node, (ast.List, ast.Tuple)):
        values = tuple(_number(v, where) for v in node.elts)
        if not values:
            raise ParameterError(f"{where}: the list of values is empty")
        return Distribution("list", values)
    if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.keywords
            and node.func.id in ("uniform", "normal", "loguniform")):
        raise ParameterError(f"{where}: unknown distribution {text!r}; {accepted}")
    kind = node.func.id
    if len(node.args) != 2:
        raise ParameterError(f"{where}: {kind} takes 2 numbers, got {len(node.args)}")
    a, b = (_number(v, where) for v in node.args)
    if kind == "normal" and not b > 0.0:
        raise ParameterError(f"{where}: normal(mu,sigma) needs sigma > 0, got {b:g}")
    if kind != "normal" and not a < b:
        raise ParameterError(f"{where}: {kind}(a,b) needs a < b, got a = {a:g}, b = {b:g}")
    if kind == "loguniform" and not a > 0.0:
        raise ParameterError(f"{where}: loguniform(a,b) needs 0 < a, got a = {a:g}")
    return Distribution(kind, (a, b))


def parse_vary(item: str, option: str = "--vary") -> tuple[str, Distribution]:
    """``NAME=DIST`` -> (NAME as written, its distribution)."""
    name, sep, text = item.partition("=")
    name = name.strip()
    if not sep or not name or not text.strip():
        raise ParameterError(f"{option} {item!r}: expected NAME=DIST, e.g. temperature_c=uniform(20,100)")
    return name, parse_distribution(text, f"{option} {item!r}")


def sample(dists: Sequence[tuple[str, Distribution]], n: int, seed: int) -> dict[str, np.ndarray]:
    """``n`` draws of every axis (name -> (n,) array), reproducible from ``seed``."""
    if n < 1:
        raise ParameterError(f"{n} scenarios: need at least 1")
    rng = np.random.default_rng(seed)
    return {name: dist.draw(rng, n) for name, dist in dists}
