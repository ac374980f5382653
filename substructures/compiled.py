"""Compiled per-step kernels: numba's ``njit`` as the numerics use it.

A real-time step of a few small arrays costs ~1 µs of Python and NumPy overhead per ufunc
call around a few nanoseconds of arithmetic; one compiled kernel per step does the same
arithmetic without the calls. The kernels are compiled without ``fastmath``, so every
operation is IEEE double precision in the order the source writes it (no reassociation, no
fused multiply-add), and deterministic: the live loop and its offline replay, calling the
same kernel with the same inputs, give the same bits.

Compilation happens on a kernel's first call (about a second per kernel, see README) and is
cached on disk, beside the module (``__pycache__``) or, where that directory cannot be
written (a read-only install), in the user's cache directory (``~/.cache/numba``, or
``NUMBA_CACHE_DIR``). Where neither can be written the kernel is compiled in each process that
calls it, without a cache, rather than fail. A kernel that calls another is cached with its
callee inside it, and numba checks only the caller's file for changes: so a kernel and the
kernels it calls live in one module.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numba

__all__ = ["njit"]

F = TypeVar("F", bound=Callable[..., Any])


def njit(fn: F) -> F:
    """``numba.njit`` with an on-disk cache where one can be written, IEEE arithmetic."""
    try:
        return numba.njit(cache=True, _nrt=False)(fn)  # type: ignore[no-any-return]
    except RuntimeError as exc:
        if "no locator available" not in str(exc):
            raise
        return numba.njit(cache=False, _nrt=False)(fn)  # type: ignore[no-any-return]
