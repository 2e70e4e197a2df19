"""The two backends of the core and the float variant compiled from a kernel's source."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from smc_plant_sim.backend import SCALAR, ArrayOps, Kernel, bind_kernels, kernel
from smc_plant_sim.plants.egr import EgrPlant


@kernel
def _mixed(ops: Any, x: Any, y: Any) -> Any:
    """Every inlined operation once, with a branch that would fail if it were evaluated."""
    safe = ops.where(x > 0.0, 1.0 / ops.maximum(x, 1e-300), 0.0 * x)
    clipped = ops.clip(x * 3.0, -1.0, ops.minimum(y, 2.0))
    extra = 0.0 * x if ops.is_batch else 0.0
    return (safe + clipped * ops.sign(y) + ops.exp(-abs(x)) + ops.expm1(x * 1e-3) + ops.cbrt(y) + ops.sqrt(abs(y))
            + ops.tanh(x) + extra)


def test_the_float_variant_is_compiled_and_equals_the_scalar_ops_path() -> None:
    fast = _mixed.for_ops(SCALAR)
    assert fast is not _mixed.array
    assert "_mixed" in fast.__qualname__ and fast.__code__.co_filename.endswith("test_backend.py")
    assert not any(name == "ops" for name in fast.__code__.co_names)  # no ops.<name> lookups left
    rng = np.random.default_rng(0)
    for x, y in [*rng.uniform(-3.0, 3.0, size=(200, 2)).tolist(), (0.0, 0.0), (0.0, -1.0), (2.0, 0.0)]:
        assert fast(SCALAR, x, y) == _mixed.array(SCALAR, x, y)


def test_where_evaluates_only_the_taken_branch_for_floats() -> None:
    @kernel
    def guarded(ops: Any, x: Any) -> Any:
        return ops.where(x == 0.0, 0.0, 1.0 / x)

    with pytest.raises(ZeroDivisionError):
        guarded.array(SCALAR, 0.0)  # ScalarOps.where gets both branches evaluated
    assert guarded.for_ops(SCALAR)(SCALAR, 0.0) == 0.0


def test_array_variant_is_the_source_itself_and_agrees_elementwise() -> None:
    x = np.array([-2.0, -0.5, 0.0, 0.7, 2.5])
    y = np.array([1.5, -2.0, 0.0, 3.0, -0.1])
    ops = ArrayOps(5)
    assert _mixed.for_ops(ops) is _mixed.array
    batch = _mixed.array(ops, x, y)
    singles = [_mixed.for_ops(SCALAR)(SCALAR, float(a), float(b)) for a, b in zip(x, y, strict=True)]
    np.testing.assert_allclose(batch, singles, rtol=1e-14, atol=1e-15)


def test_a_kernel_without_readable_source_falls_back_to_the_scalar_ops_path() -> None:
    namespace: dict[str, Any] = {}
    exec("def f(ops, x):\n    return ops.maximum(x, 0.0) + ops.sign(x)\n", namespace)
    k = Kernel(namespace["f"])
    assert k.for_ops(SCALAR) is namespace["f"]
    assert k.for_ops(SCALAR)(SCALAR, -2.0) == -1.0


def test_a_closure_keeps_its_own_code() -> None:
    offset = 2.0

    @kernel
    def shifted(ops: Any, x: Any) -> Any:
        return ops.maximum(x, 0.0) + offset

    assert shifted.for_ops(SCALAR) is shifted.array
    assert shifted.for_ops(SCALAR)(SCALAR, -1.0) == 2.0


def test_kernel_methods_bind_to_their_objects_ops_and_overrides_win() -> None:
    class Base:
        def __init__(self, ops: Any) -> None:
            self.ops = ops
            bind_kernels(self)

        @kernel
        def value(self, x: Any) -> Any:
            ops = self.ops
            return ops.maximum(x, 0.0)

    class Child(Base):
        @kernel
        def value(self, x: Any) -> Any:
            ops = self.ops
            return ops.minimum(x, 0.0)

    assert Base(SCALAR).value(-1.0) == 0.0
    assert Child(SCALAR).value(1.0) == 0.0
    np.testing.assert_array_equal(Child(ArrayOps(2)).value(np.array([1.0, -1.0])), [0.0, -1.0])
    assert "value" in vars(Child(SCALAR))  # cached on the object: no descriptor call per period


def test_warm_kernels_compiles_every_law_once_so_a_law_switch_compiles_nothing() -> None:
    from smc_control.differentiator import LevantDifferentiator
    from smc_control.laws import LAWS, law_class
    from smc_plant_sim.backend import warm_kernels

    classes = [law_class(name) for name in LAWS] + [LevantDifferentiator, EgrPlant]
    warm_kernels(*classes)
    kernels = [attr for cls in classes for klass in cls.__mro__ for attr in vars(klass).values()
               if isinstance(attr, Kernel)]
    assert len(kernels) >= 6
    assert all(k._scalar is not None for k in kernels)
    assert warm_kernels(*classes) == 0
