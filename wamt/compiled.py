"""Compiled kernels: the entry points from Python into numba-compiled code.

numba compiles a kernel once per combination of argument types, and an array's layout and read-only
flag are part of its type: callers that pass a read-only or a sliced array now and then would each cost
a compilation of seconds in the middle of a run. An entry point brings its array arguments to one form
first (C-contiguous, aligned and writable, copied only where they are not), so that each kernel is compiled once
and cached. A writable array that had to be copied gets what the kernel wrote into the copy back.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numba
import numpy as np

__all__ = ["Kernel"]


class Kernel:
    """Decorator: the function compiled (and cached beside its source; ``compiled`` is numba's
    dispatcher), called with its array arguments in one form."""

    def __init__(self, function: Callable[..., Any]) -> None:
        self.compiled = numba.njit(cache=True)(function)
        functools.update_wrapper(self, function)

    def __call__(self, *args: Any) -> Any:
        # Mostly every array is in the one form already: checked inline (one flag, carray: C-contiguous,
        # aligned and writable), since a merge makes dozens of kernel calls with a dozen arrays each.
        for a in args:
            if isinstance(a, np.ndarray) and not a.flags.carray:
                break
        else:
            return self.compiled(*args)
        ready = [_ready(a) for a in args]
        result = self.compiled(*ready)
        for given, passed in zip(args, ready):
            if passed is not given and given.flags.writeable:
                np.copyto(given, passed)
        return result


def _ready(a: Any) -> Any:
    """``a`` in the one form, copied only if it is not."""
    return np.require(a, requirements="CAW") if isinstance(a, np.ndarray) and not a.flags.carray else a
