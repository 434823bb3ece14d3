"""The compiled body of :meth:`models.genome.GenomeLayout.mutate`: one call per population instead of a dozen
numpy calls per mask unit. With the two uniform matrices drawn by numpy (``random((n, size))`` twice), it draws
per mask unit what ``random(n)`` and ``integers(0, P, size=n)`` would (:mod:`models.bitgen`), in the same order,
and does the numpy formulation's arithmetic, so mutated genomes are bit-identical.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from models import bitgen

__all__ = ["mutate_into", "scaled_delta"]


@njit(cache=True, nogil=True)
def scaled_delta(delta: float, decade: int, integer: bool) -> float:
    """A mutation's half-range at scale 10^-decade (Hornby 2009, thesis §8.2's third point: the scale is drawn
    first, then the step); an integer parameter keeps a step of at least 1, so it can still move."""
    d = delta * 10.0 ** -decade
    return max(1.0, np.floor(d)) if integer else d


@njit(cache=True, nogil=True)
def mutate_into(h: np.ndarray, g: np.ndarray, hit: np.ndarray, uniform: np.ndarray, decades: np.ndarray,
                rate: float, is_mask: np.ndarray, delta: np.ndarray, integer: np.ndarray, clip_low: np.ndarray,
                clip_high: np.ndarray, mask_positions: np.ndarray, mask_starts: np.ndarray) -> None:
    """Mutate ``g`` float64[n, size] in place: each non-mask position with delta > 0 by a step when its ``hit``
    draw is below ``rate`` (reals +U(-delta, delta), integers an integer in [-delta, delta], from ``uniform``),
    every position then clipped (NaN kept, as ``np.clip``). With ``decades`` int64[n, size] (empty: none), the
    step's range is first scaled by 10^-d (integers: max(1, floor(delta 10^-d))): :func:`scaled_delta`. Then
    each mask unit (positions
    ``mask_positions[mask_starts[u]:mask_starts[u + 1]]``) flips one random bit with probability ``rate``, drawn
    from the bit generator ``h`` (:func:`models.bitgen.handle`)."""
    n, size = g.shape
    for i in range(n):
        for j in range(size):
            u = uniform[i, j]
            step = 0.0
            if hit[i, j] < rate and not is_mask[j] and delta[j] > 0:
                d = delta[j] if decades.shape[0] == 0 else scaled_delta(delta[j], decades[i, j], integer[j])
                if integer[j]:
                    step = np.floor(u * (2.0 * d + 1.0)) - d
                else:
                    step = (2.0 * u - 1.0) * d
            x = g[i, j] + step
            if not np.isnan(x):
                x = x if x > clip_low[j] else clip_low[j]
            if not np.isnan(x):
                x = x if x < clip_high[j] else clip_high[j]
            g[i, j] = x
    flip = np.empty(n)
    which = np.empty(n, dtype=np.int64)
    for unit in range(mask_starts.shape[0] - 1):
        start, stop = mask_starts[unit], mask_starts[unit + 1]
        for i in range(n):
            flip[i] = bitgen.random(h)
        for i in range(n):
            which[i] = bitgen.integers(h, stop - start)
        for i in range(n):
            if flip[i] < rate:
                col = mask_positions[start + which[i]]
                g[i, col] = 1.0 - g[i, col]
