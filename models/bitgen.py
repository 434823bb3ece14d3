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

For numpy's default bit generator, PCG64, the draws are inlined instead of called through the pointers: one step
of the 128-bit LCG (multiplier 0x2360ED051FC65DA44385DF649FCCF645) and the XSL-RR output, as numpy's ``pcg64.h``
(O'Neill 2014), on the bit generator's own state, with its 32-bit buffer for ``next_uint32``. That halves a
draw's cost. The handle's fifth entry is the address of the LCG state when a self-check against numpy's own draws
passes on this numpy build (its state layout is numpy's, not a public API), else 0 and the pointers are used.
"""
from __future__ import annotations

import ctypes
from collections import OrderedDict

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

__all__ = ["handle", "random", "integers", "fill", "jump_table", "jump", "double_of", "lcg_state",
           "set_lcg_state"]

_CACHE: OrderedDict[int, tuple[object, np.ndarray]] = OrderedDict()
_CACHE_SIZE = 256
_PCG64_INLINE: bool | None = None   # the inlined PCG64 draws agree with numpy's (checked once per process)


def handle(rng: np.random.Generator) -> np.ndarray:
    """uint64[5]: state address, next_uint64, next_uint32, next_double of ``rng``'s bit generator, and the address
    of its PCG64 LCG state when the draws are inlined (else 0); cached per bit generator (the cache keeps the last
    few alive so that an id is never reused while cached)."""
    bg = rng.bit_generator
    hit = _CACHE.get(id(bg))
    if hit is not None and hit[0] is bg:
        return hit[1]
    h = _handle_of(bg, _pcg64_inline())
    _CACHE[id(bg)] = (bg, h)
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return h


def _handle_of(bg: np.random.BitGenerator, inline: bool) -> np.ndarray:
    c = bg.ctypes
    addr = [c.state_address] + [ctypes.cast(f, ctypes.c_void_p).value for f in (c.next_uint64, c.next_uint32,
                                                                             c.next_double)]
    # pcg64_state starts with a pointer to the LCG's {state, increment} (two 128-bit integers)
    lcg = ctypes.c_uint64.from_address(c.state_address).value if inline and type(bg) is np.random.PCG64 else 0
    h = np.array(addr + [lcg], dtype=np.uint64)
    h.setflags(write=False)
    return h


def _pcg64_inline() -> bool:
    """Whether the inlined PCG64 draws are numpy's on this build: doubles and bounded integers, interleaved (so
    the 32-bit buffer too), and the bit generator's state after them, against a twin drawn by numpy."""
    global _PCG64_INLINE
    if _PCG64_INLINE is None:
        ours, theirs = np.random.PCG64(20261222), np.random.PCG64(20261222)
        h = _handle_of(ours, True)
        got = _self_check(h, 200)
        gen = np.random.Generator(theirs)
        want = np.array([v for _ in range(200) for v in (gen.random(), gen.integers(1000), gen.integers(2**32),
                                                          gen.random())], dtype=np.float64)
        _PCG64_INLINE = bool(np.array_equal(got, want)) and ours.state == theirs.state
    return _PCG64_INLINE


@njit(cache=True, nogil=True)
def _self_check(h: np.ndarray, k: int) -> np.ndarray:
    out = np.empty(4 * k)
    for i in range(k):
        out[4 * i] = random(h)
        out[4 * i + 1] = integers(h, 1000)
        out[4 * i + 2] = integers(h, 2**32)
        fill(h, out[4 * i + 3:4 * i + 4])
    return out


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

_PCG64_MULTIPLIER = 0x2360ED051FC65DA44385DF649FCCF645
_MULTIPLIER_HIGH, _MULTIPLIER_LOW = _PCG64_MULTIPLIER >> 64, _PCG64_MULTIPLIER & 0xFFFFFFFFFFFFFFFF


def _memory_access(bits: int):
    """Intrinsics that load and store an unsigned ``bits``-wide integer at an address (bit generator state)."""
    int_type, value_type, align = ir.IntType(bits), getattr(types, f"uint{bits}"), bits // 8

    @intrinsic
    def load(typingctx, address):
        def codegen(context, builder, signature, args):
            return builder.load(builder.inttoptr(args[0], int_type.as_pointer()), align=align)
        return value_type(types.uint64), codegen

    @intrinsic
    def store(typingctx, address, value):
        def codegen(context, builder, signature, args):
            builder.store(args[1], builder.inttoptr(args[0], int_type.as_pointer()), align=align)
            return context.get_dummy_value()
        return types.none(types.uint64, value_type), codegen

    return load, store


_load_u64, _store_u64 = _memory_access(64)
_load_u32, _store_u32 = _memory_access(32)


@intrinsic
def _mul_add128(typingctx, a_high, a_low, b_high, b_low, c_high, c_low):
    """a * b + c (mod 2**128) of 128-bit values given as 64-bit halves: returns the high and low halves."""
    def codegen(context, builder, signature, args):
        i128, i64 = ir.IntType(128), ir.IntType(64)
        c64 = ir.Constant(i128, 64)
        wide = [builder.zext(x, i128) for x in args]
        a, b, c = (builder.or_(builder.shl(wide[k], c64), wide[k + 1]) for k in (0, 2, 4))
        r = builder.add(builder.mul(a, b), c)
        return context.make_tuple(builder, signature.return_type,
                                  [builder.trunc(builder.lshr(r, c64), i64), builder.trunc(r, i64)])
    return types.UniTuple(types.uint64, 2)(*([types.uint64] * 6)), codegen


@njit(cache=True, nogil=True, inline="always")
def _output(high: np.uint64, low: np.uint64) -> np.uint64:
    """PCG64's XSL-RR output of the LCG state (high, low): rotr64(high ^ low, state >> 122)."""
    x = high ^ low
    rot = high >> np.uint64(58)
    return (x >> rot) | (x << ((np.uint64(64) - rot) & np.uint64(63)))


@njit(cache=True, nogil=True, inline="always")
def _to_double(x: np.uint64) -> float:
    """A 64-bit draw as numpy's double in [0, 1): its top 53 bits."""
    return np.float64(x >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True, nogil=True, inline="always")
def _pcg64_step(high: np.uint64, low: np.uint64, inc_high: np.uint64,
                inc_low: np.uint64) -> tuple[np.uint64, np.uint64, np.uint64]:
    """One PCG64 step of a state held in values (so a loop keeps it in registers): state = state * multiplier +
    increment (mod 2**128); returns the new state's high and low halves and its output."""
    high, low = _mul_add128(np.uint64(_MULTIPLIER_HIGH), np.uint64(_MULTIPLIER_LOW), high, low, inc_high, inc_low)
    return high, low, _output(high, low)


@njit(cache=True, nogil=True, inline="always")
def _pcg64_next64(a: np.uint64) -> np.uint64:
    """One PCG64 step at the LCG state address ``a`` (little-endian 128-bit halves, low first; then the
    increment): the state is updated in place, its output returned."""
    high, low, x = _pcg64_step(_load_u64(a + np.uint64(8)), _load_u64(a), _load_u64(a + np.uint64(24)),
                               _load_u64(a + np.uint64(16)))
    _store_u64(a, low)
    _store_u64(a + np.uint64(8), high)
    return x


@njit(cache=True, nogil=True, inline="always")
def _uint32(h: np.ndarray) -> np.uint32:
    """``next_uint32``: PCG64's buffered upper half (pcg64_state's has_uint32 at +8, uinteger at +12), else a
    new 64-bit draw whose lower half is returned and upper half kept."""
    if h[4] == 0:
        return _next_uint32(h[2], h[0])
    if _load_u32(h[0] + np.uint64(8)) != 0:
        _store_u32(h[0] + np.uint64(8), np.uint32(0))
        return _load_u32(h[0] + np.uint64(12))
    x = _pcg64_next64(h[4])
    _store_u32(h[0] + np.uint64(8), np.uint32(1))
    _store_u32(h[0] + np.uint64(12), np.uint32(x >> np.uint64(32)))
    return np.uint32(x & np.uint64(0xFFFFFFFF))


@njit(cache=True, nogil=True, inline="always")
def random(h: np.ndarray) -> float:
    """``Generator.random()``: the bit generator's next double in [0, 1) (PCG64: the top 53 bits of a draw)."""
    if h[4] != 0:
        return _to_double(_pcg64_next64(h[4]))
    return _next_double(h[3], h[0])


@njit(cache=True, nogil=True)
def fill(h: np.ndarray, out: np.ndarray) -> None:
    """``out[:] = Generator.random(len(out))`` for a 1-d ``out``: the draws of as many :func:`random` calls, with
    PCG64's state kept in registers over the loop (little-endian 128-bit halves, low first; then the increment)."""
    n = out.shape[0]
    if h[4] == 0:
        for k in range(n):
            out[k] = _next_double(h[3], h[0])
        return
    a = h[4]
    lo, hi = _load_u64(a), _load_u64(a + np.uint64(8))
    inc_lo, inc_hi = _load_u64(a + np.uint64(16)), _load_u64(a + np.uint64(24))
    for k in range(n):
        hi, lo, x = _pcg64_step(hi, lo, inc_hi, inc_lo)
        out[k] = _to_double(x)
    _store_u64(a, lo)
    _store_u64(a + np.uint64(8), hi)


_JUMPS = 64   # a jump table's longest jump: 1 to _JUMPS steps in one multiply-add


# ---- PCG64 draws at positions: the LCG jumps over the draws not needed ----------------------------------------
@njit(cache=True, nogil=True)
def jump_table(h: np.ndarray) -> np.ndarray:
    """uint64[65, 4] for an inlined PCG64 handle: row k holds M_k and A_k (high, low halves) such that k steps of
    its LCG are one multiply-add, x -> M_k x + A_k (mod 2**128): M_k = multiplier**k and A_k = increment
    (multiplier**(k-1) + ... + 1)."""
    a = h[4]
    inc_lo, inc_hi = _load_u64(a + np.uint64(16)), _load_u64(a + np.uint64(24))
    m_hi, m_lo = np.uint64(_MULTIPLIER_HIGH), np.uint64(_MULTIPLIER_LOW)
    table = np.zeros((_JUMPS + 1, 4), dtype=np.uint64)
    table[1, 0], table[1, 1], table[1, 2], table[1, 3] = m_hi, m_lo, inc_hi, inc_lo
    zero = np.uint64(0)
    for k in range(2, _JUMPS + 1):
        table[k, 0], table[k, 1] = _mul_add128(table[k - 1, 0], table[k - 1, 1], m_hi, m_lo, zero, zero)
        table[k, 2], table[k, 3] = _mul_add128(table[k - 1, 2], table[k - 1, 3], m_hi, m_lo, inc_hi, inc_lo)
    return table


@njit(cache=True, nogil=True, inline="always")
def jump(table: np.ndarray, high: np.uint64, low: np.uint64, steps: int) -> tuple[np.uint64, np.uint64]:
    """The LCG state ``steps`` steps after (high, low), by :func:`jump_table`'s multiply-adds."""
    while steps > 0:
        k = min(steps, _JUMPS)
        high, low = _mul_add128(table[k, 0], table[k, 1], high, low, table[k, 2], table[k, 3])
        steps -= k
    return high, low


@njit(cache=True, nogil=True, inline="always")
def double_of(high: np.uint64, low: np.uint64) -> float:
    """The double that PCG64 draws on reaching the LCG state (high, low): XSL-RR output, its top 53 bits."""
    return _to_double(_output(high, low))


@njit(cache=True, nogil=True, inline="always")
def lcg_state(h: np.ndarray) -> tuple[np.uint64, np.uint64]:
    """An inlined PCG64 handle's LCG state, high and low halves."""
    return _load_u64(h[4] + np.uint64(8)), _load_u64(h[4])


@njit(cache=True, nogil=True, inline="always")
def set_lcg_state(h: np.ndarray, high: np.uint64, low: np.uint64) -> None:
    _store_u64(h[4], low)
    _store_u64(h[4] + np.uint64(8), high)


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
        return np.int64(_uint32(h))
    excl = rng + np.uint64(1)
    m = np.uint64(_uint32(h)) * excl
    leftover = m & np.uint64(0xFFFFFFFF)
    if leftover < excl:
        threshold = (np.uint64(0xFFFFFFFF) - rng) % excl
        while leftover < threshold:
            m = np.uint64(_uint32(h)) * excl
            leftover = m & np.uint64(0xFFFFFFFF)
    return np.int64(m >> np.uint64(32))
