"""Compiled kernels: the entry points from Python into numba-compiled code.

numba compiles a kernel once per combination of argument types, and an array's layout and read-only
flag are part of its type: callers that pass a read-only or a sliced array now and then would each cost
a compilation of seconds in the middle of a run. An entry point compiles its kernel once, for array
arguments in one form (C-contiguous, aligned and writable), and caches it; after that numba compiles nothing
more, and arguments in another form, which it then refuses, are copied into the one form. A writable
array that had to be copied gets what the kernel wrote into the copy back.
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
    dispatcher), called with its array arguments in one form. ``slow_calls``: the calls after the first
    whose arguments were not all in that form; each costs numba's refusal (half a millisecond) and a copy,
    so the merge makes none."""

    def __init__(self, function: Callable[..., Any]) -> None:
        self.compiled = numba.njit(cache=True)(function)
        self.slow_calls = 0
        self._ready_once = False
        functools.update_wrapper(self, function)

    def __call__(self, *args: Any) -> Any:
        # Once compiled for the one form, numba compiles nothing more: arguments of that form (as nearly
        # every call's are) go straight through, and any other raises TypeError before the kernel runs,
        # which checking each array's flags here would cost a merge dozens of times over.
        if self._ready_once:
            try:
                return self.compiled(*args)
            except TypeError:
                self.slow_calls += 1
        return self._call_in_one_form(args)

    def _call_in_one_form(self, args: tuple[Any, ...]) -> Any:
        ready = [_ready(a) for a in args]
        # Compiling stays possible for argument types other than an array's form (another dtype), as before.
        self.compiled.disable_compile(False)
        try:
            result = self.compiled(*ready)
        finally:
            self.compiled.disable_compile()
        self._ready_once = True
        for given, passed in zip(args, ready):
            if passed is not given and given.flags.writeable:
                np.copyto(given, passed)
        return result


def _ready(a: Any) -> Any:
    """``a`` in the one form (C-contiguous, aligned and writable), copied only if it is not."""
    return np.require(a, requirements="CAW") if isinstance(a, np.ndarray) and not a.flags.carray else a
