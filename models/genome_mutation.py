"""The compiled bodies of :meth:`models.genome.GenomeLayout.crossover`, ``mutate`` and ``offspring``: one call per
population instead of a dozen numpy calls per mask unit. :func:`breed` draws from the run's bit generator
(:mod:`models.bitgen`) exactly what the numpy formulation draws, in its order: the crossover's
``random((n, units))``, the mutation's ``random((n, size))`` twice (and ``integers(0, k, size=(n, size))`` for
k mutation scales), then per mask unit ``random(n)`` and ``integers(0, P, size=n)``; and it does that
formulation's arithmetic, so children are bit-identical to it (tests/test_genome_mutation.py).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from models import bitgen

__all__ = ["breed", "mutate_into", "random_into", "scaled_delta"]


@njit(cache=True, nogil=True)
def scaled_delta(delta: float, decade: int, integer: bool) -> float:
    """A mutation's half-range at scale 10^-decade (Hornby 2009, thesis §8.2's third point: the scale is drawn
    first, then the step); an integer parameter keeps a step of at least 1, so it can still move."""
    d = delta * 10.0 ** -decade
    return max(1.0, np.floor(d)) if integer else d


@njit(cache=True, nogil=True)
def mutate_into(h: np.ndarray, g: np.ndarray, hit: np.ndarray, uniform: np.ndarray, decades: np.ndarray,
                rate: float, is_mask: np.ndarray, delta: np.ndarray, integer: np.ndarray, clip_low: np.ndarray,
                clip_high: np.ndarray, mask_positions: np.ndarray, mask_starts: np.ndarray, jumps: np.ndarray,
                u_high: np.uint64, u_low: np.uint64) -> None:
    """Mutate ``g`` float64[n, size] in place: each non-mask position with delta > 0 by a step when its ``hit``
    draw is below ``rate`` (reals +U(-delta, delta), integers an integer in [-delta, delta], from ``uniform``),
    every position then clipped (NaN kept, as ``np.clip``). With ``decades`` int64[n, size] (empty: none), the
    step's range is first scaled by 10^-d (integers: max(1, floor(delta 10^-d))): :func:`scaled_delta`. Then
    each mask unit (positions
    ``mask_positions[mask_starts[u]:mask_starts[u + 1]]``) flips one random bit with probability ``rate``, drawn
    from the bit generator ``h`` (:func:`models.bitgen.handle`). With a PCG64 ``jumps`` table
    (:func:`models.bitgen.jump_table`, empty: none; ``uniform`` then unused), the steps' uniforms are the draws
    after the LCG state (``u_high``, ``u_low``), row by row: only those of the positions that move are computed."""
    n, size = g.shape
    lazy = jumps.shape[0] > 0
    done = 0   # the lazy uniforms' draws passed
    scaled = decades.shape[0] != 0
    mutable = np.empty(size, dtype=np.bool_)   # the positions a step can move
    for j in range(size):
        mutable[j] = not is_mask[j] and delta[j] > 0
    for i in range(n):
        for j in range(size):
            step = 0.0
            if hit[i, j] < rate and mutable[j]:
                if lazy:
                    u_high, u_low = bitgen.jump(jumps, u_high, u_low, i * size + j + 1 - done)
                    done = i * size + j + 1
                    u = bitgen.double_of(u_high, u_low)
                else:
                    u = uniform[i, j]
                d = scaled_delta(delta[j], decades[i, j], integer[j]) if scaled else delta[j]
                if integer[j]:
                    step = np.floor(u * (2.0 * d + 1.0)) - d
                else:
                    step = (2.0 * u - 1.0) * d
            x = g[i, j] + step
            # np.clip's order (max, then min; NaN kept), as comparisons that a NaN fails
            x = clip_low[j] if x <= clip_low[j] else x
            g[i, j] = clip_high[j] if x >= clip_high[j] else x
    flip = np.empty(n)
    which = np.empty(n, dtype=np.int64)
    for unit in range(mask_starts.shape[0] - 1):
        start, stop = mask_starts[unit], mask_starts[unit + 1]
        bitgen.fill(h, flip)
        for i in range(n):
            which[i] = bitgen.integers(h, stop - start)
        for i in range(n):
            if flip[i] < rate:
                col = mask_positions[start + which[i]]
                g[i, col] = 1.0 - g[i, col]


@njit(cache=True, nogil=True)
def breed(h: np.ndarray, pool: np.ndarray, p1: np.ndarray, p2: np.ndarray, crossover_unit: np.ndarray,
          n_crossover_units: int, mutate: bool, rate: float, scales: int, is_mask: np.ndarray, delta: np.ndarray,
          integer: np.ndarray, clip_low: np.ndarray, clip_high: np.ndarray, mask_positions: np.ndarray,
          mask_starts: np.ndarray, out: np.ndarray) -> None:
    """Children float64[n, size], written into ``out``, of the parent rows ``p1[i]``, ``p2[i]`` of ``pool``:
    uniform crossover of the crossover units (unit u of child i from ``p1[i]`` when its draw is below 0.5; no draws
    and child = ``p1[i]`` when ``n_crossover_units`` is 0), then, when ``mutate``, :func:`mutate_into` with
    ``scales`` mutation scales, its draws made here in numpy's order."""
    n, size = p1.shape[0], pool.shape[1]
    take_a = _uniform(h, n, n_crossover_units)
    for i in range(n):
        for j in range(size):
            src = p1[i] if n_crossover_units == 0 or take_a[i, crossover_unit[j]] < 0.5 else p2[i]
            out[i, j] = pool[src, j]
    if not mutate:
        return
    hit = _uniform(h, n, size)
    if h[4] != 0:   # PCG64 inlined: the steps' uniforms are computed where mutate_into reads them
        jumps = bitgen.jump_table(h)
        u_high, u_low = bitgen.lcg_state(h)
        end_high, end_low = bitgen.jump(jumps, u_high, u_low, n * size)
        bitgen.set_lcg_state(h, end_high, end_low)
        uniform = np.empty((0, size))
    else:
        jumps, u_high, u_low = np.zeros((0, 4), dtype=np.uint64), np.uint64(0), np.uint64(0)
        uniform = _uniform(h, n, size)
    decades = np.zeros((n if scales > 1 else 0, size), dtype=np.int64)
    if scales > 1:
        for i in range(n):
            for j in range(size):
                decades[i, j] = bitgen.integers(h, scales)
    mutate_into(h, out, hit, uniform, decades, rate, is_mask, delta, integer, clip_low, clip_high, mask_positions,
                mask_starts, jumps, u_high, u_low)


@njit(cache=True, nogil=True)
def random_into(h: np.ndarray, init_low: np.ndarray, init_high: np.ndarray, integer: np.ndarray,
                out: np.ndarray) -> None:
    """:meth:`models.genome.GenomeLayout.random` into ``out`` float64[n, size]: one ``random()`` per entry, row by
    row (numpy's ``random((n, size))``), then its arithmetic: reals low + u (high - low), integers
    min(floor(low + u (high - low + 1)), high)."""
    n, size = out.shape
    for i in range(n):
        for j in range(size):
            u = bitgen.random(h)
            if integer[j]:
                out[i, j] = min(np.floor(init_low[j] + u * (init_high[j] - init_low[j] + 1.0)), init_high[j])
            else:
                out[i, j] = init_low[j] + u * (init_high[j] - init_low[j])


@njit(cache=True, nogil=True)
def _uniform(h: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """``Generator.random((rows, cols))`` drawn from the bit generator ``h``: one double per entry, row by row."""
    out = np.empty((rows, cols))
    bitgen.fill(h, out.reshape(rows * cols))
    return out
