"""The one place where the serial and the threaded variant of a kernel are made.

Each per-grain loop is compiled twice: with numba threads (``prange`` runs in parallel) for large systems, and
serial for small ones, where starting the thread team every step costs more than the work. Both variants run
the same code and sum in the same order, so they give bitwise identical results.

A driver (a kernel that only calls other kernels, such as the stepping loop or the neighbour-list build) is
compiled twice as well, each variant calling the kernels of its own kind, so that no driver branches on the
thread mode. The driver itself is serial code in both.

A kernel that reads the module constant ``SLEEP`` (sleeping grains, :class:`dem.Simulation`) is compiled in two
flavours more, with ``SLEEP`` True: numba takes a global as a compile-time constant, so the code under
``if SLEEP:`` is not even compiled into the ordinary flavour, which stays the engine without sleep, instruction
for instruction. A driver gets the sleeping flavour when one of its callees has one, each flavour calling the
kernels of its own (:meth:`Variants.pick`).

numba names a kernel's cache files after the function's qualified name and first line, not after its compile
options or globals, so each variant gets its own qualified name (``drift_serial``, ``drift_threads``,
``drift_serial_sleep``, ``drift_threads_sleep``); otherwise whichever was compiled first would be loaded for all.
"""
from __future__ import annotations

import types
from typing import NamedTuple

from numba import njit


class Variants(NamedTuple):
    """A kernel's compiled variants; ``kernel[parallel]`` picks the serial or threaded one by a bool, and
    :meth:`pick` the sleeping flavour too (None for a kernel without one)."""

    serial: object
    threads: object
    serial_sleep: object = None
    threads_sleep: object = None

    def __call__(self, *args, parallel: bool = False):
        """Call the serial variant, or the threaded one with ``parallel=True`` (from Python)."""
        return self[parallel](*args)

    def pick(self, parallel: bool, sleep: bool = False):
        """The variant of this thread mode, in the sleeping flavour if ``sleep`` and the kernel has one."""
        if sleep and self.serial_sleep is not None:
            return self.threads_sleep if parallel else self.serial_sleep
        return self.threads if parallel else self.serial


def variants(func=None, *, loops: bool = True):
    """Decorator: ``func`` compiled serial and threaded, as :class:`Variants`.

    loops : compile the threaded variant with ``parallel=True`` (its ``prange`` loops run on threads); False
        for a driver, which is serial code in both variants and differs only in the kernels it calls: every
        global name of the driver that holds :class:`Variants` is bound to the variant of the same kind.
        The callees must be defined before the driver (its globals are taken when it is decorated).
    """
    if func is None:
        return lambda f: variants(f, loops=loops)
    names = func.__code__.co_names
    callees = {n: func.__globals__[n] for n in names if isinstance(func.__globals__.get(n), Variants)}
    flavours = (False, True) if "SLEEP" in names or any(v.serial_sleep is not None for v in callees.values()) \
        else (False,)
    made = []
    for sleep in flavours:
        for name, threaded in (("serial", False), ("threads", True)):
            scope = dict(func.__globals__)
            if len(flavours) > 1:
                scope["SLEEP"] = sleep
            for callee, kernel in callees.items():
                scope[callee] = kernel.pick(threaded, sleep)
            suffix = f"{name}_sleep" if sleep else name
            copy = types.FunctionType(func.__code__, scope, f"{func.__name__}_{suffix}", func.__defaults__,
                                      func.__closure__)
            copy.__qualname__ = f"{func.__qualname__}_{suffix}"
            copy.__doc__ = func.__doc__
            made.append(njit(parallel=threaded and loops, cache=True)(copy))
    return Variants(*made)
