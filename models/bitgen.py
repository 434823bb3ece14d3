"""A numpy Generator's bit generator used from compiled code through its C interface (``BitGenerator.ctypes``),
for the kernels that must draw exactly the numbers numpy's own calls would draw, in the same order.

Numba can take a ``np.random.Generator`` argument, but unboxing one costs about 10 us a call (several Python
attribute lookups and ctypes casts), more than a kernel that breeds one ALPS layer spends drawing. A
:func:`handle` is the bit generator's state address and its ``next_uint64`` / ``next_uint32`` / ``next_double``
function pointers in a uint64[4] array (unboxed in well under a microsecond); :func:`random` and
:func:`integers` reproduce ``Generator.random()`` and ``Generator.integers(0, n)`` on it: the first is the bit
generator's own ``next_double``, the second numpy's Lemire rejection on 32-bit draws (numpy's
``random_bounded_uint64_fill``, for ranges below 2**32), so the stream and the Generator's state after it are
numpy's. Only the thread that owns the Generator may draw from it (as with numpy's calls, which lock).
"""
from __future__ import annotations

import ctypes
from collections import OrderedDict

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

__all__ = ["handle", "random", "integers"]

_CACHE: OrderedDict[int, tuple[object, np.ndarray]] = OrderedDict()
_CACHE_SIZE = 256


def handle(rng: np.random.Generator) -> np.ndarray:
    """uint64[4]: state address, next_uint64, next_uint32, next_double of ``rng``'s bit generator (cached per bit
    generator; the cache keeps the last few alive so that an id is never reused while cached)."""
    bg = rng.bit_generator
    hit = _CACHE.get(id(bg))
    if hit is not None and hit[0] is bg:
        return hit[1]
    c = bg.ctypes
    addr = [c.state_address] + [ctypes.cast(f, ctypes.c_void_p).value for f in (c.next_uint64, c.next_uint32,
                                                                             c.next_double)]
    h = np.array(addr, dtype=np.uint64)
    h.setflags(write=False)
    _CACHE[id(bg)] = (bg, h)
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return h


def _caller(ret: ir.Type, numba_ret: types.Type):
    """An intrinsic calling the C function at address ``fn`` with the bit generator state ``state``."""
    @intrinsic
    def call(typingctx, fn, state):
        def codegen(context, builder, signature, args):
            ptr = ir.IntType(8).as_pointer()
            target = builder.inttoptr(args[0], ir.FunctionType(ret, [ptr]).as_pointer())
            return builder.call(target, [builder.inttoptr(args[1], ptr)])
        return numba_ret(types.uint64, types.uint64), codegen
    return call


_next_uint32 = _caller(ir.IntType(32), types.uint32)
_next_double = _caller(ir.DoubleType(), types.float64)


@njit(cache=True, nogil=True, inline="always")
def random(h: np.ndarray) -> float:
    """``Generator.random()``: the bit generator's next double in [0, 1)."""
    return _next_double(h[3], h[0])


@njit(cache=True, nogil=True, inline="always")
def integers(h: np.ndarray, n: int) -> int:
    """``Generator.integers(0, n)`` for 1 <= n <= 2**32: no draw when n == 1, else Lemire's bounded 32-bit
    integer with rejection, exactly as numpy draws it."""
    rng = np.uint64(n - 1)
    if rng == 0:
        return 0
    if rng > np.uint64(0xFFFFFFFF):
        raise ValueError("integers: ranges of 2**32 and more are not supported")
    if rng == np.uint64(0xFFFFFFFF):
        return np.int64(_next_uint32(h[2], h[0]))
    excl = rng + np.uint64(1)
    m = np.uint64(_next_uint32(h[2], h[0])) * excl
    leftover = m & np.uint64(0xFFFFFFFF)
    if leftover < excl:
        threshold = (np.uint64(0xFFFFFFFF) - rng) % excl
        while leftover < threshold:
            m = np.uint64(_next_uint32(h[2], h[0])) * excl
            leftover = m & np.uint64(0xFFFFFFFF)
    return np.int64(m >> np.uint64(32))
