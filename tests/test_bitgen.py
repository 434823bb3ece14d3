"""models.bitgen: compiled draws from a numpy Generator's bit generator are the draws of ``Generator.random()``
and ``Generator.integers(0, n)``, in any interleaving, and leave the Generator in the same state."""
from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from models.bitgen import handle, integers, random

# small ranges, ranges near 2**31 (where Lemire's method rejects about half the draws), the 2**32 edge, and 1
RANGES = np.array([1, 2, 3, 5, 7, 10, 25, 49, 100, 1000, 2**31, 2**31 + 12345, 2**32 - 1, 2**32, 3], dtype=np.int64)


@njit
def interleaved(h, ranges, k):
    out = np.empty(len(ranges) * (k + 1))
    j = 0
    for n in ranges:
        out[j] = random(h)
        j += 1
        for _ in range(k):
            out[j] = integers(h, n)
            j += 1
    return out


@njit
def one_integer(h, n):
    return integers(h, n)


def numpy_interleaved(rng, ranges, k):
    out = []
    for n in ranges:
        out.append(rng.random())
        out.extend(rng.integers(n, size=k))
    return np.array(out, dtype=np.float64)


@pytest.mark.parametrize("k", [0, 1, 4])
def test_draws_and_state_are_numpys(k):
    ranges = np.tile(RANGES, 40)
    for seed in range(10):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        assert np.array_equal(interleaved(handle(a), ranges, k), numpy_interleaved(b, ranges, k))
        assert a.bit_generator.state == b.bit_generator.state
        assert a.random() == b.random() and a.integers(10**6) == b.integers(10**6)


def test_a_range_of_one_draws_nothing_and_larger_ranges_are_refused():
    rng = np.random.default_rng(1)
    before = rng.bit_generator.state
    assert one_integer(handle(rng), 1) == 0 and rng.bit_generator.state == before
    with pytest.raises(ValueError, match="2\\*\\*32"):
        one_integer(handle(rng), 2**32 + 1)


def test_each_generator_has_its_own_handle_and_keeps_it():
    a, b = np.random.default_rng(0), np.random.default_rng(0)
    assert handle(a) is handle(a) and handle(a)[0] != handle(b)[0]
    assert not handle(a).flags.writeable
