"""The developmental pi tasks (§3.3.2): the binary target, the phenotype values of Table 3.3, and the
double-double series against exact rational arithmetic."""
from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from plants import pi
from plants.kinds import ACTION_PI_BITS, ACTION_PI_SERIES, PLANT_PI
from plants.registry import build_task
from protocol.spec import PiSpec


def test_binary_target_is_the_first_bits_of_pi():
    bits = "".join(str(int(b)) for b in pi.binary_digits(32))
    assert bits == "11001001000011111101101010100010"      # §3.3.1: 1100 1001 0000 1111 1101 1010 1010 0010


def test_binary_phenotype_values_of_table_3_3():
    assert f"{pi.binary_value(13):.4f}" == "3.1411"              # the median of experiment 1
    assert f"{pi.binary_value(26):.7f}"[:9] == "3.1415926"       # its fittest
    assert pi.binary_value(0) == 0.0


def test_double_double_arithmetic_is_exact_to_about_32_digits():
    rng = np.random.default_rng(0)
    for _ in range(200):
        a, b = rng.normal(size=2) * 10.0 ** rng.integers(-5, 5, size=2)
        s, e = pi.two_sum(a, b)
        assert Fraction(s) + Fraction(e) == Fraction(a) + Fraction(b)
        p, e = pi.two_prod(a, b)
        assert Fraction(p) + Fraction(e) == Fraction(a) * Fraction(b)
        qh, ql = pi.dd_div(a, 0.0, b, 0.0)
        exact = Fraction(a) / Fraction(b)
        assert abs(Fraction(qh) + Fraction(ql) - exact) <= abs(exact) * Fraction(1, 10 ** 30)


def _series_exact(outputs: list[list[float]]) -> Fraction:
    p, prod = Fraction(0), Fraction(1)
    for b in outputs:
        if b[0] != 0.0:
            prod *= Fraction(b[0])
        p += sum(Fraction(v) for v in b[1:]) / (len(b) - 1) / prod
    return p


def test_series_term_follows_the_formula_with_zero_scaling_factors_ignored():
    rng = np.random.default_rng(3)
    outs = [list(rng.uniform(-3, 3, size=3)) for _ in range(32)]
    outs[4][0] = 0.0                                          # ignored scaling factor
    acc = (0.0, 0.0, 1.0, 0.0)
    for b in outs:
        acc = pi.series_term(acc, np.array(b), 0, 3)
    exact = _series_exact(outs)
    assert abs(Fraction(acc[0]) + Fraction(acc[1]) - exact) <= abs(exact) * Fraction(1, 10 ** 28)
    # one behavioural gene: p = 0 (§3.3.2), fitness -pi
    acc1 = pi.series_term((0.0, 0.0, 1.0, 0.0), np.array([2.0]), 0, 1)
    assert acc1[:2] == (0.0, 0.0) and pi.series_fitness(*acc1[:2]) == -math.pi


def test_series_fitness_resolves_errors_far_below_double_precision():
    """p = pi_hi + (pi_lo + 3e-26): the error is found although p_hi == pi in double precision."""
    f = pi.series_fitness(pi.PI_HI, pi.PI_LO + 3e-26)
    assert f == pytest.approx(-3e-26, rel=1e-6)
    assert pi.correct_decimals(f) == 25
    assert pi.series_fitness(math.inf, 0.0) == pi.NOT_FINITE


def test_pi_tasks():
    b = build_task(PiSpec(name="pi", mode="binary", iterations=16))
    assert (b.plant, b.action_mode, b.n_inputs, b.n_outputs, b.max_steps) == (PLANT_PI, ACTION_PI_BITS, 0, 1, 16)
    assert list(b.solved(np.array([15.0, 16.0]))) == [False, True]
    s = build_task(PiSpec(name="pi", mode="series"))
    assert (s.action_mode, s.real_outputs, s.max_steps) == (ACTION_PI_SERIES, True, 32)
    assert not s.solved(np.array([-1e-30])).any()
