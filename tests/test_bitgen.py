"""models.bitgen: compiled draws from a numpy Generator's bit generator are the draws of ``Generator.random()``
and ``Generator.integers(0, n)`` (and ``random(n)`` for :func:`fill`), in any interleaving, and leave the Generator in
the same state: PCG64's inlined draws, and the bit generator's own functions (other bit generators, or PCG64 with
the inlining off)."""
from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from models import bitgen
from models.bitgen import fill, handle, integers, random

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
def with_fills(h, ranges, sizes):
    out = np.empty(len(ranges) + sizes.sum())
    j = 0
    for n, size in zip(ranges, sizes):
        out[j] = integers(h, n)
        fill(h, out[j + 1:j + 1 + size])
        j += 1 + size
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


@njit
def draws_at(h, count, positions, out):
    """``out[k] = Generator.random(count)[positions[k]]`` (ascending positions) and the Generator ``count`` draws
    on, as genome mutation reads its steps' uniforms: an inlined PCG64 jumps its LCG over the draws not read
    (:func:`models.bitgen.jump_table`); other bit generators draw them all."""
    if h[4] == 0:
        every = np.empty(count)
        fill(h, every)
        for k in range(positions.shape[0]):
            out[k] = every[positions[k]]
        return
    table = bitgen.jump_table(h)
    hi, lo = bitgen.lcg_state(h)
    done = 0
    for k in range(positions.shape[0]):
        hi, lo = bitgen.jump(table, hi, lo, positions[k] + 1 - done)
        done = positions[k] + 1
        out[k] = bitgen.double_of(hi, lo)
    hi, lo = bitgen.jump(table, hi, lo, count - done)
    bitgen.set_lcg_state(h, hi, lo)


def pointer_handle(rng: np.random.Generator) -> np.ndarray:
    """The handle without PCG64's inlining: every draw through the bit generator's own C functions."""
    h = handle(rng).copy()
    h[4] = 0
    return h


@pytest.mark.parametrize("make", [lambda s: np.random.default_rng(s),
                                  lambda s: np.random.Generator(np.random.MT19937(s)),
                                  lambda s: np.random.Generator(np.random.Philox(s)), "pointers"])
def test_fills_between_bounded_integers_are_numpys_on_every_bit_generator(make):
    ranges, sizes = np.tile(RANGES, 8), np.tile(np.array([0, 1, 2, 3, 7, 64, 5], dtype=np.int64), 18)[:8 * len(RANGES)]
    for seed in range(5):
        a, b = [np.random.default_rng(seed) if make == "pointers" else make(seed) for _ in range(2)]
        h = pointer_handle(a) if make == "pointers" else handle(a)
        assert (h[4] != 0) == (make != "pointers" and type(a.bit_generator) is np.random.PCG64)
        want = np.concatenate([[b.integers(n)] + list(b.random(size)) for n, size in zip(ranges, sizes)])
        assert np.array_equal(with_fills(h, ranges, sizes), want)
        np.testing.assert_equal(a.bit_generator.state, b.bit_generator.state)   # MT19937's holds an array


@pytest.mark.parametrize("pointers", [False, True])
def test_draws_at_positions_are_numpys_and_leave_its_state(pointers):
    """The LCG's jumps: the doubles at the positions asked for (none, the first, the last, neighbours, gaps above the
    jump table's 64 steps, every one) out of ``count`` draws, and the Generator ``count`` draws on, 32-bit
    buffer included."""
    cases = [(1, []), (1, [0]), (5000, [0, 1, 2, 64, 65, 129, 200, 4999]), (300, list(range(300))), (7, [6]),
             (4136, sorted(np.random.default_rng(4).choice(4136, 400, replace=False)))]
    for seed, (count, positions) in enumerate(cases):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        one_integer(handle(a), 1000)   # a 64-bit draw whose upper half stays buffered
        b.integers(1000)
        h = pointer_handle(a) if pointers else handle(a)
        out = np.full(len(positions), np.nan)
        draws_at(h, count, np.array(positions, dtype=np.int64), out)
        assert np.array_equal(out, b.random(count)[positions])
        assert a.bit_generator.state == b.bit_generator.state
        assert a.integers(1000) == b.integers(1000) and a.random() == b.random()


def test_the_pcg64_inlining_is_checked_against_numpy_and_on_here():
    assert bitgen._pcg64_inline()   # this numpy's PCG64 state layout is the one the inlined draws assume
    rng = np.random.default_rng(5)
    h = handle(rng)
    assert h[4] != 0 and h[4] != h[0]
    a, b = np.random.default_rng(9), np.random.default_rng(9)
    assert np.array_equal(interleaved(pointer_handle(a), RANGES, 3), numpy_interleaved(b, RANGES, 3))
    assert a.bit_generator.state == b.bit_generator.state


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
