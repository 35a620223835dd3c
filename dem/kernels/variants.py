"""The one place where the serial and the threaded variant of a kernel are made.

Each per-grain loop is compiled twice: with numba threads (``prange`` runs in parallel) for large systems, and
serial for small ones, where starting the thread team every step costs more than the work. Both variants run
the same code and sum in the same order, so they give bitwise identical results.

A driver (a kernel that only calls other kernels, such as the stepping loop or the neighbour-list build) is
compiled twice as well, each variant calling the kernels of its own kind, so that no driver branches on the
thread mode. The driver itself is serial code in both.

numba names a kernel's cache files after the function's qualified name and first line, not after its compile
options or globals, so each variant gets its own qualified name (``drift_serial``, ``drift_threads``);
otherwise whichever was compiled first would be loaded for both.
"""
from __future__ import annotations

import types
from typing import NamedTuple

from numba import njit


class Variants(NamedTuple):
    """A kernel's two compiled variants; ``kernel[parallel]`` picks one by a bool."""

    serial: object
    threads: object

    def __call__(self, *args, parallel: bool = False):
        """Call the serial variant, or the threaded one with ``parallel=True`` (from Python)."""
        return self[parallel](*args)


def variants(func=None, *, loops: bool = True):
    """Decorator: ``func`` compiled serial and threaded, as :class:`Variants`.

    loops : compile the threaded variant with ``parallel=True`` (its ``prange`` loops run on threads); False
        for a driver, which is serial code in both variants and differs only in the kernels it calls: every
        global name of the driver that holds :class:`Variants` is bound to the variant of the same kind.
        The callees must be defined before the driver (its globals are taken when it is decorated).
    """
    if func is None:
        return lambda f: variants(f, loops=loops)
    made = []
    for name, threaded in (("serial", False), ("threads", True)):
        scope = dict(func.__globals__)
        for callee in func.__code__.co_names:
            if isinstance(scope.get(callee), Variants):
                scope[callee] = scope[callee][threaded]
        copy = types.FunctionType(func.__code__, scope, f"{func.__name__}_{name}", func.__defaults__,
                                  func.__closure__)
        copy.__qualname__ = f"{func.__qualname__}_{name}"
        copy.__doc__ = func.__doc__
        made.append(njit(parallel=threaded and loops, cache=True)(copy))
    return Variants(*made)
