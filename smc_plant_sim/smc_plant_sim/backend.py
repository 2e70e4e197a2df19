"""Two array backends for one numerical implementation.

Every kernel of the core (plant right-hand sides, laws, differentiators) is written
once against an ``ops`` namespace. ``SCALAR`` works on Python floats through
:mod:`math` (fast for one scenario: tens of nanoseconds an operation, what the 1 kHz
nodes and a single offline run use); ``ARRAY`` works on ``numpy`` arrays of shape
``(B,)`` (a batch of scenarios, one operation for all of them). Arithmetic operators
and the builtin ``abs`` work on both; anything else goes through ``ops``.

Kernels must not branch in Python on values (``if x > 0``): use ``ops.where``.

A hot kernel can be decorated with :func:`kernel`: its source is then compiled a second
time for floats, with ``ops.where``/``maximum``/``minimum``/``sign``/``clip`` written as
conditional expressions and ``ops.exp`` etc. as :mod:`math` calls. The source stays the
single definition; only the float variant skips the function calls (and, for
``ops.where``, the branch not taken).
"""

from __future__ import annotations
import __future__

import ast
import functools
import inspect
import math
import textwrap
import types
from collections.abc import Callable
from typing import Any, cast

import numpy as np

__all__ = ["ARRAY", "SCALAR", "ArrayOps", "Kernel", "Ops", "ScalarOps", "bind_kernels", "kernel", "ops_for",
           "warm_kernels"]


class ScalarOps:
    """Operations on Python floats."""

    is_batch = False
    exp = staticmethod(math.exp)
    expm1 = staticmethod(math.expm1)
    cbrt = staticmethod(math.cbrt)
    sqrt = staticmethod(math.sqrt)
    tanh = staticmethod(math.tanh)
    sin = staticmethod(math.sin)
    cos = staticmethod(math.cos)
    atan = staticmethod(math.atan)
    isfinite = staticmethod(math.isfinite)

    @staticmethod
    def sign(x: float) -> float:
        return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)

    @staticmethod
    def clip(x: float, lo: float, hi: float) -> float:
        m = lo if x < lo else x
        return hi if m > hi else m

    @staticmethod
    def where(cond: Any, a: Any, b: Any) -> Any:
        return a if cond else b

    @staticmethod
    def maximum(a: float, b: float) -> float:
        return a if a > b else b

    @staticmethod
    def minimum(a: float, b: float) -> float:
        return a if a < b else b

    @staticmethod
    def full(value: float, like: Any = None) -> float:
        return float(value)


class ArrayOps:
    """Operations on numpy arrays of shape (B,)."""

    is_batch = True
    exp = staticmethod(np.exp)
    expm1 = staticmethod(np.expm1)
    cbrt = staticmethod(np.cbrt)
    sqrt = staticmethod(np.sqrt)
    tanh = staticmethod(np.tanh)
    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    atan = staticmethod(np.arctan)
    isfinite = staticmethod(np.isfinite)
    sign = staticmethod(np.sign)
    where = staticmethod(np.where)
    maximum = staticmethod(np.maximum)
    minimum = staticmethod(np.minimum)

    def __init__(self, batch: int) -> None:
        self.batch = batch

    @staticmethod
    def clip(x: Any, lo: Any, hi: Any) -> Any:
        # np.clip costs several microseconds of Python on small arrays: two ufuncs are cheaper
        return np.minimum(np.maximum(x, lo), hi)

    def full(self, value: Any, like: Any = None) -> np.ndarray:
        return np.broadcast_to(np.asarray(value, dtype=float), (self.batch,)).copy()


Ops = ScalarOps | ArrayOps
SCALAR = ScalarOps()
ARRAY = ArrayOps


def ops_for(batch: int | None) -> Ops:
    """The backend for one scenario (``None``) or a batch of ``batch`` scenarios."""
    if batch is None:
        return SCALAR
    if batch < 1:
        raise ValueError(f"batch = {batch}: must be at least 1")
    return ArrayOps(batch)


# -- one source, a float variant: the scalar kernel compiler ------------------------------
_INLINE_MATH = ("exp", "expm1", "cbrt", "sqrt", "tanh", "sin", "cos", "atan", "isfinite")


class _ScalarInliner(ast.NodeTransformer):
    """Rewrite ``ops.<name>(...)`` calls of a kernel into plain float expressions.

    ``ops.where(c, a, b)`` -> ``a if c else b`` (only the taken branch is evaluated);
    ``ops.maximum``/``ops.minimum``/``ops.sign``/``ops.clip`` -> conditional expressions over
    walrus-bound temporaries (each argument evaluated once, left to right; ``clip`` is
    ``min(max(x, lo), hi)`` like the array backend's);
    ``ops.exp`` etc. -> the :mod:`math` function bound as a local default;
    ``ops.is_batch`` -> ``False``. Any other ``ops`` use is left as it is.
    """

    def __init__(self) -> None:
        self.counter = 0
        self.math_used: set[str] = set()

    def _tmp(self) -> str:
        self.counter += 1
        return f"_k{self.counter}"

    @staticmethod
    def _is_ops(node: ast.AST, attr: str | None = None) -> bool:
        return (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "ops"
                and (attr is None or node.attr == attr))

    def visit_Attribute(self, node: ast.Attribute) -> ast.AST:
        if self._is_ops(node, "is_batch") and isinstance(node.ctx, ast.Load):
            return ast.copy_location(ast.Constant(False), node)
        return self.generic_visit(node)

    def visit_Call(self, node: ast.Call) -> ast.AST:
        self.generic_visit(node)
        func = node.func
        if not self._is_ops(func) or node.keywords:
            return node
        assert isinstance(func, ast.Attribute)
        name, args = func.attr, node.args

        def bind(value: ast.expr) -> tuple[ast.expr, ast.expr]:
            tmp = self._tmp()
            return ast.NamedExpr(ast.Name(tmp, ast.Store()), value), ast.Name(tmp, ast.Load())

        def cmp(left: ast.expr, op: ast.cmpop, right: ast.expr) -> ast.expr:
            return ast.Compare(left, [op], [right])

        new: ast.expr
        if name == "where" and len(args) == 3:
            new = ast.IfExp(args[0], args[1], args[2])
        elif name in ("maximum", "minimum") and len(args) == 2:
            a_set, a = bind(args[0])
            b_set, b = bind(args[1])
            op: ast.cmpop = ast.Gt() if name == "maximum" else ast.Lt()
            new = ast.IfExp(cmp(a_set, op, b_set), a, b)
        elif name == "sign" and len(args) == 1:
            x_set, x = bind(args[0])
            new = ast.IfExp(cmp(x_set, ast.Gt(), ast.Constant(0.0)), ast.Constant(1.0),
                            ast.IfExp(cmp(x, ast.Lt(), ast.Constant(0.0)), ast.Constant(-1.0), ast.Constant(0.0)))
        elif name == "clip" and len(args) == 3:  # min(max(x, lo), hi), as ArrayOps.clip (also when lo > hi)
            x_set, x = bind(args[0])
            lo_set, lo = bind(args[1])
            hi_set, hi = bind(args[2])
            m_set, m = bind(ast.IfExp(cmp(x_set, ast.Lt(), lo_set), lo, x))
            new = ast.IfExp(cmp(m_set, ast.Gt(), hi_set), hi, m)
        elif name in _INLINE_MATH:
            self.math_used.add(name)
            new = ast.Call(ast.Name(f"_math_{name}", ast.Load()), args, [])
        else:
            return node
        return ast.copy_location(new, node)


def _compile_scalar(fn: Callable[..., Any]) -> Callable[..., Any]:
    """The float variant of ``fn`` (see :class:`_ScalarInliner`), or ``fn`` itself when its
    source cannot be read or it is a closure (it is then correct through :class:`ScalarOps`,
    only slower)."""
    if fn.__code__.co_freevars:  # a closure (or zero-argument super()): recompiled it would lose its cells
        return fn
    try:
        lines, first = inspect.getsourcelines(fn)
    except (OSError, TypeError):
        return fn
    tree = ast.parse(textwrap.dedent("".join(lines)))
    fdef = tree.body[0]
    if not isinstance(fdef, ast.FunctionDef):
        return fn
    fdef.decorator_list = []
    inliner = _ScalarInliner()
    inliner.visit(fdef)
    # math functions as keyword-only defaults: local loads in the hot loop
    for name in sorted(inliner.math_used):
        fdef.args.kwonlyargs.append(ast.arg(f"_math_{name}"))
        fdef.args.kw_defaults.append(ast.Name(f"_math_{name}", ast.Load()))
    ast.fix_missing_locations(tree)
    ast.increment_lineno(tree, first - 1)
    # annotations stay unevaluated, as in the project's modules (from __future__ import annotations)
    code = compile(tree, inspect.getsourcefile(fn) or "<kernel>", "exec",
                   flags=__future__.annotations.compiler_flag, dont_inherit=True)
    namespace: dict[str, Any] = {f"_math_{n}": getattr(math, n) for n in _INLINE_MATH}
    exec(code, fn.__globals__, namespace)  # the project's own kernel source, rewritten above
    compiled = namespace[fdef.name]
    compiled.__qualname__ = fn.__qualname__
    compiled.__doc__ = fn.__doc__
    return cast("Callable[..., Any]", compiled)


class Kernel:
    """A kernel written once against ``ops``, with a float variant compiled from its source.

    Decorate a function or method whose body calls ``ops.<name>(...)`` directly (``ops`` is a
    parameter or a local): ``kernel.for_ops(ops)`` is the function itself for arrays and, for
    :data:`SCALAR`, the same source with those calls inlined as float expressions (a Python
    function call costs about as much as ten float operations). As a method it binds to the
    variant of its object's ``ops``; :func:`bind_kernels` caches those bindings on the object.
    The variants are checked against each other by the tests (batch runs equal scalar runs).
    A closure, or a method using zero-argument ``super()``, keeps its source as it is."""

    def __init__(self, fn: Callable[..., Any]) -> None:
        self.array = fn
        self._scalar: Callable[..., Any] | None = None
        functools.update_wrapper(self, fn)

    @property
    def scalar(self) -> Callable[..., Any]:
        if self._scalar is None:  # compiled on first use, when the defining module is complete
            self._scalar = _compile_scalar(self.array)
        return self._scalar

    def for_ops(self, ops: Ops) -> Callable[..., Any]:
        return self.array if ops.is_batch else self.scalar

    def __get__(self, obj: Any, objtype: type | None = None) -> Any:
        if obj is None:
            return self
        return types.MethodType(self.for_ops(obj.ops), obj)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.array(*args, **kwargs)


def kernel(fn: Callable[..., Any]) -> Kernel:
    """Decorator: see :class:`Kernel`."""
    return Kernel(fn)


def warm_kernels(*classes: type) -> int:
    """Compile now the float variants of every kernel of ``classes`` (and their bases), so that
    building an object later costs no compilation (about 15 ms for a law's kernels). The nodes
    call it at start-up for every class they may build while running (a law switch); returns
    how many kernels were compiled."""
    done = 0
    for cls in classes:
        for klass in cls.__mro__:
            for attr in vars(klass).values():
                if isinstance(attr, Kernel) and attr._scalar is None:
                    _ = attr.scalar
                    done += 1
    return done


def bind_kernels(obj: Any) -> None:
    """Bind every kernel method of ``obj``'s class to ``obj.ops``'s variant, as attributes of
    ``obj`` (a method lookup then costs what it costs for a plain method)."""
    seen: set[str] = set()
    for klass in type(obj).__mro__:
        for name, attr in vars(klass).items():
            if name in seen:
                continue
            seen.add(name)
            if isinstance(attr, Kernel):
                setattr(obj, name, types.MethodType(attr.for_ops(obj.ops), obj))
