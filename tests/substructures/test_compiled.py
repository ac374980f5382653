"""Compiled kernels: cached on disk where a cache can be written, compiled anyway where not."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from substructures.compiled import njit
from substructures.lstm import kernels


def _sourceless() -> object:
    """A function numba can find no file for (as one whose module's directory and the user's
    cache directory are both read-only): no cache locator applies to it."""
    scope: dict[str, object] = {}
    code = compile("def add_one(a):\n    a += 1.0\n", "<no file>", "exec")
    exec(code, scope)
    return scope["add_one"]


def test_a_kernel_without_a_cache_location_still_compiles() -> None:
    fn = _sourceless()
    with pytest.raises(RuntimeError, match="no locator available"):
        numba.njit(cache=True)(fn)
    kernel = njit(fn)  # type: ignore[type-var]
    a = np.zeros(3)
    kernel(a)
    np.testing.assert_array_equal(a, 1.0)


def test_the_kernels_are_cached_ieee_and_cannot_allocate() -> None:
    compiled = [
        getattr(kernels, n)
        for n in kernels.__all__
        if isinstance(getattr(kernels, n), numba.core.registry.CPUDispatcher)
    ]
    assert len(compiled) == 6
    for kernel in compiled:
        assert type(kernel._cache).__name__ == "FunctionCache"  # on disk, not a NullCache
        assert not kernel.targetoptions.get("fastmath", False)
        assert kernel.targetoptions["_nrt"] is False  # no runtime: nothing can allocate

    def allocates(n: int) -> float:
        return float(np.zeros(n).sum())

    with pytest.raises(numba.core.errors.NumbaError):  # fails to compile
        njit(allocates)(3)
