"""The two ``ops`` backends of the Python path (what has no compiled kernel yet) agree element by element."""

from __future__ import annotations

import numpy as np
import pytest

from smc_plant_sim.backend import SCALAR, ArrayOps, ops_for

X = np.array([-2.0, -0.5, 0.0, 0.7, 2.5])
Y = np.array([1.5, -2.0, 0.0, 3.0, -0.1])


@pytest.mark.parametrize("name", ["exp", "expm1", "cbrt", "tanh", "sin", "cos", "atan", "sign"])
def test_unary_operations_agree(name: str) -> None:
    batch = getattr(ArrayOps(X.size), name)(X)
    assert [getattr(SCALAR, name)(float(x)) for x in X] == pytest.approx(list(batch), rel=1e-15, abs=0.0)


def test_binary_and_selection_operations_agree() -> None:
    ops = ArrayOps(X.size)
    for b, (x, y) in enumerate(zip(X.tolist(), Y.tolist(), strict=True)):
        assert SCALAR.maximum(x, y) == ops.maximum(X, Y)[b]
        assert SCALAR.minimum(x, y) == ops.minimum(X, Y)[b]
        assert SCALAR.clip(x, -1.0, y) == ops.clip(X, -1.0, Y)[b]
        assert SCALAR.where(x > y, x, y) == ops.where(X > Y, X, Y)[b]
    assert SCALAR.sign(0.0) == 0.0 and SCALAR.sign(-3.0) == -1.0
    np.testing.assert_array_equal(ops.full(2.0), np.full(X.size, 2.0))


def test_ops_for_picks_the_backend_and_checks_the_batch() -> None:
    assert ops_for(None) is SCALAR
    assert ops_for(4).is_batch and ops_for(4).full(0.0).shape == (4,)
    with pytest.raises(ValueError, match="batch = 0"):
        ops_for(0)
