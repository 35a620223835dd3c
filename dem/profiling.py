"""Where a step's time goes: a compiled driver's loop run as Python, with a timer around each kernel it calls.

A driver such as :func:`dem.kernels.advance` only calls compiled kernels and allocates their arrays, so its
Python body (``py_func``) over the same kernels does bitwise the same arithmetic; rebinding each kernel's name
to a timed wrapper measures the kernels one by one without a second copy of the loop. Python adds a few µs
per call, which the shares of a step of thousands of grains hardly feel.
"""
from __future__ import annotations

import time
import types


def timed_driver(driver, seconds: dict[str, float]):
    """``driver``'s Python body calling its compiled kernels through timers; each call adds its wall seconds
    to ``seconds[kernel name]``."""
    body = driver.py_func
    scope = dict(body.__globals__)
    for name in body.__code__.co_names:
        kernel = scope.get(name)
        if hasattr(kernel, "py_func"):  # a compiled kernel
            scope[name] = _timed(name, kernel, seconds)
    return types.FunctionType(body.__code__, scope, body.__name__, body.__defaults__, body.__closure__)


def _timed(name: str, kernel, seconds: dict[str, float]):
    def call(*args):
        tic = time.perf_counter()
        try:
            return kernel(*args)
        finally:
            seconds[name] = seconds.get(name, 0.0) + time.perf_counter() - tic
    return call
