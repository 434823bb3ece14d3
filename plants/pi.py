"""The developmental pi tasks (thesis §3.3.2). No inputs; T developmental iterations.

Experiment 1, binary: the first behavioural gene's activation at iteration i is bit i of pi's binary expansion
11.001001000011111101101010100010... (the integer part's two bits first). Fitness = the number of correct bits
before the first error; the phenotype is the value of those bits (Table 3.3: 13 bits give 3.1411).

Experiment 2, series: with b_{n,i} the real output of behavioural gene n at iteration i (Eq. 3.4),

    p = sum_{i=1..T} mean_{n=2..N} b_{n,i} / prod_{t<=i, b_{1,t} != 0} b_{1,t}

(a zero scaling factor is ignored; zero or one behavioural gene gives p = 0). Fitness = -|p - pi|. The thesis
outgrew double precision here (§3.3.3), so p is accumulated in double-double arithmetic (about 32 significant
digits, Dekker/Knuth error-free transformations, no FMA needed) and |p - pi| is taken against pi to the same
precision: a fitness of -1e-25 is a real 25-digit match, not rounding noise.
"""
from __future__ import annotations

import math
from fractions import Fraction
from typing import Literal

import numpy as np
from numba import njit
from pydantic import Field

from plants.interface import (
    Rules,
    fixed_start,
    full_length,
    match_fitness,
    never_ends,
    no_step,
    one_kernel,
    padded_no_consts,
    unit_scale,
)
from plants.kinds import ACTION_PI_BITS, ACTION_PI_SERIES, PLANT_PI
from plants.spec_base import FrozenSpec
from plants.task import Task

CODE = PLANT_PI
NAME = "pi"

# pi = PI_HI + PI_LO to double-double precision
PI_HI = 3.141592653589793
PI_LO = 1.2246467991473532e-16
PI_DIGITS = "3.14159265358979323846264338327950288419716939937510"
NOT_FINITE = -1.7976931348623157e308   # fitness of a series that overflowed (worse than any finite one)
_SPLIT = 134217729.0                   # 2^27 + 1 (Dekker split)


def binary_digits(n: int) -> np.ndarray:
    """The first ``n`` bits of pi's binary expansion (0/1 floats), from the exact decimal digits above."""
    x = Fraction(PI_DIGITS)
    bits = []
    for k in range(n):
        w = Fraction(2) ** (1 - k)  # weight of bit k: 2, 1, 1/2, ...
        b = 1 if x >= w else 0
        x -= b * w
        bits.append(float(b))
    return np.array(bits)


def binary_value(correct_bits: int) -> float:
    """The number spelled by the first ``correct_bits`` bits of pi (the phenotype of experiment 1)."""
    bits = binary_digits(max(correct_bits, 0))
    return float(sum(b * 2.0 ** (1 - k) for k, b in enumerate(bits)))


# ---- double-double arithmetic (values are pairs (hi, lo), |lo| <= ulp(hi)/2) --------------------------------
@njit(cache=True, error_model="numpy", _nrt=False)
def two_sum(a: float, b: float):
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


@njit(cache=True, error_model="numpy", _nrt=False)
def _split(a: float):
    t = _SPLIT * a
    hi = t - (t - a)
    return hi, a - hi


@njit(cache=True, error_model="numpy", _nrt=False)
def two_prod(a: float, b: float):
    p = a * b
    ah, al = _split(a)
    bh, bl = _split(b)
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


@njit(cache=True, error_model="numpy", _nrt=False)
def dd_add(ah: float, al: float, bh: float, bl: float):
    s, e = two_sum(ah, bh)
    t, f = two_sum(al, bl)
    e += t
    s, e = two_sum(s, e)
    e += f
    return two_sum(s, e)


@njit(cache=True, error_model="numpy", _nrt=False)
def dd_mul(ah: float, al: float, bh: float, bl: float):
    p, e = two_prod(ah, bh)
    e += ah * bl + al * bh
    return two_sum(p, e)


@njit(cache=True, error_model="numpy", _nrt=False)
def dd_div(ah: float, al: float, bh: float, bl: float):
    """(a / b) by two Newton-style correction steps of the quotient."""
    q1 = ah / bh
    ph, pl = dd_mul(q1, 0.0, bh, bl)
    rh, rl = dd_add(ah, al, -ph, -pl)
    q2 = rh / bh
    ph, pl = dd_mul(q2, 0.0, bh, bl)
    rh, rl = dd_add(rh, rl, -ph, -pl)
    q3 = rh / bh
    qh, ql = two_sum(q1, q2)
    return dd_add(qh, ql, q3, 0.0)


@njit(cache=True, error_model="numpy", _nrt=False)
def series_term(acc, outputs: np.ndarray, u0: int, n_beh: int):
    """Add iteration i's term to the running (p_hi, p_lo, prod_hi, prod_lo) of the §3.3.2 series."""
    p_hi, p_lo, q_hi, q_lo = acc
    if n_beh < 2:
        return p_hi, p_lo, q_hi, q_lo
    b1 = outputs[u0]
    if b1 != 0.0:
        q_hi, q_lo = dd_mul(q_hi, q_lo, b1, 0.0)
    s_hi, s_lo = 0.0, 0.0
    for n in range(1, n_beh):
        s_hi, s_lo = dd_add(s_hi, s_lo, outputs[u0 + n], 0.0)
    m_hi, m_lo = dd_div(s_hi, s_lo, float(n_beh - 1), 0.0)
    t_hi, t_lo = dd_div(m_hi, m_lo, q_hi, q_lo)
    p_hi, p_lo = dd_add(p_hi, p_lo, t_hi, t_lo)
    return p_hi, p_lo, q_hi, q_lo


@njit(cache=True, error_model="numpy", _nrt=False)
def series_fitness(p_hi: float, p_lo: float) -> float:
    """-|p - pi| in double-double; a non-finite p scores NOT_FINITE."""
    if not (math.isfinite(p_hi) and math.isfinite(p_lo)):
        return NOT_FINITE
    d_hi, d_lo = dd_add(p_hi, p_lo, -PI_HI, -PI_LO)
    return -abs(d_hi + d_lo)


def correct_decimals(fitness: float) -> int:
    """Decimal places of pi matched by an approximation at distance -fitness (Table 3.3's precision)."""
    err = -float(fitness)
    if not math.isfinite(err) or err >= 1.0:
        return 0
    if err == 0.0:
        return 32
    return max(0, int(math.floor(-math.log10(err))))


class PiSpec(FrozenSpec):
    """Developmental pi tasks (§3.3.2), no inputs. ``binary``: the first behavioural gene's activation series
    spells pi's binary expansion (fitness = correct bits before the first error); ``series``: the real outputs
    build the approximation p of §3.3.2 (fitness = -|p - pi|, in double-double precision)."""

    name: Literal["pi"]
    mode: Literal["binary", "series"] = "binary"
    iterations: int = Field(32, ge=1, le=1000, description="developmental iterations (§3.3.2: 32)")


# ---- the plant interface (plants/interface.py): no dynamics; the rollout spells the bits or sums the series ---
KERNELS = ((padded_no_consts, no_step),)
kernel_for = one_kernel
action_scale = unit_scale
check = never_ends           # nothing ends it early (the rollout ends the binary pi task at its first wrong bit)
fitness = match_fitness      # the matching activations / correct bits (the series' is pi.series_fitness)


def build_task(spec: PiSpec) -> Task:
    """No inputs; one output (binary) or the real behavioural outputs (series); ``iterations`` steps."""
    binary = spec.mode == "binary"
    tgt = binary_digits(spec.iterations)[None, :] if binary else np.zeros((0, 0))
    return Task(CODE, np.zeros(1), np.zeros((0, 4)), ACTION_PI_BITS if binary else ACTION_PI_SERIES, 0, 1,
                not binary, spec.iterations, np.zeros(1), False, target=tgt, rules=RULES)


def solved(task: Task, fitness: np.ndarray) -> np.ndarray:
    """All bits right; the series never "succeeds" (it is minimised to the end of the budget)."""
    return fitness >= (task.target.size if task.action_mode == ACTION_PI_BITS else np.inf)


RULES = Rules(fixed_start, solved, full_length)

Spec = PiSpec   # the [plant] model of this module (plants/interface.py)
