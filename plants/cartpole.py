"""Cart with N poles: single and double pole balancing (thesis §2.1.2, Tables 2.1, 2.2, 4.1-4.4).

Equations of motion (Gomez et al. 2008, as printed in §2.1.2), for poles i = 1..N:

    h''      = (F - mu_c sgn(h') + sum_i F~_i) / (M + sum_i m~_i)
    theta_i'' = -3 / (4 l_i) * (h'' cos theta_i + g sin theta_i + mu_pi theta_i' / (m_i l_i))
    F~_i     = m_i l_i theta_i'^2 sin theta_i + 3/4 m_i cos theta_i (mu_pi theta_i' / (m_i l_i) + g sin theta_i)
    m~_i     = m_i (1 - 3/4 cos^2 theta_i)

with g = -9.8 m/s^2 (the sign convention of the source), M = 1 kg, m_1 = 0.1 kg, m_2 = 0.01 kg,
half-lengths l_1 = 0.5 m (full pole 1.0 m; 0.25 / 1.0 m for the 0.5 / 2.0 m poles), l_2 = 0.05 m,
mu_c = 0.00005 (Table 2.2; Gomez et al. and the original code use 0.0005), mu_p = 0.000002, sgn(0) = 0.
Integration: fourth-order Runge-Kutta, one 0.02 s control step = two 0.01 s sub-steps.

State (float64[2 + 2N]): [x (m), x' (m/s), theta_1 (rad), theta_1' (rad/s), theta_2, theta_2', ...].

Observation (Tables 4.1-4.4), each value times its scaling, giving [-1, 1]:

    | SPB        | x/2.4, x'/6, theta/(12 deg), theta'/6                                   |
    | SPB(NV)    | x/2.4, theta/(12 deg)                                                   |
    | DPB        | x/2.4, x'/6, theta_1/(36 deg), theta_1'/6, theta_2/(36 deg), theta_2'/24 |
    | DPB(NV)    | x/2.4, theta_1/(36 deg), theta_2/(36 deg)                               |

optionally mapped linearly to [0, 1] (the FGRN concentration range of §4.2).

Start: all zero, except the long pole of DPB at 4 deg; or (§7.3) uniform over x in [-2.4, 2.4] m,
x' in [-1, 1] m/s, theta in [-12, 12] deg, theta' in [-1.5, 1.5] deg/s (the units as printed in §7.3).
Failure: |x| > 2.4 m or any |theta_i| > 12 deg (SPB) / 36 deg (DPB). Reward: +1 per step balanced;
fitness = steps balanced; success at 100,000 steps (120,000 for random starts, §7.3).

Option ``fitness = "damping"`` (not in the thesis): Gruau, Whitley and Pyeatt's (1996) fitness for the double
pole without velocities, F = 0.1 f1 + 0.9 f2 with f1 = t/1000 and f2 = 0.75 / sum of (|x| + |x'| + |theta_1| +
|theta_1'|) over the last 100 balanced steps (0 before 100 steps), t the steps balanced within the first 1,000:
it rewards damping the swings, not only staying up. The evaluation still runs to the success step count, and an
evaluation that balances them all scores F + SOLVED_BONUS (success stays the thesis's rule). The window lives in
the state vector after the plant's 2 + 2N entries (``check`` records it; the dynamics ignore it).
"""
from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numba import njit
from pydantic import Field, model_validator

from plants.interface import Rules, pad, padded_no_consts
from plants.kinds import ACTION_BANG_BANG, ACTION_REAL, PLANT_CARTPOLE, STATUS_FAILED, STATUS_TIMEOUT
from plants.spec_base import FrozenSpec
from plants.task import Task

CODE = PLANT_CARTPOLE
NAME = "cart-pole"

# Layout of the float64 parameter vector.
P_NPOLES = 0      # number of poles N
P_FORCE = 1       # force magnitude (N)
P_CART_MASS = 2   # M (kg)
P_MU_C = 3        # cart friction coefficient
P_G = 4           # gravity (m/s^2), negative by the source's convention
P_DT = 5          # integration sub-step (s)
P_SUBSTEPS = 6    # RK4 sub-steps per control step
P_TRACK = 7       # track half-length (m)
P_ANGLE = 8       # failure angle (rad)
P_POLES = 9       # then per pole: mass (kg), half-length (m), hinge friction
POLE_FIELDS = 3

GRAVITY = -9.8            # m/s^2 (Table 2.2)
CART_MASS = 1.0           # kg
CART_FRICTION = 0.00005   # Table 2.2 (Gomez et al. and the ppsn2012 code: 0.0005)
POLE_FRICTION = 0.000002
FORCE = 10.0              # N
CONTROL_DT = 0.02         # s, 50 Hz control
SUBSTEPS = 2              # two RK4 steps of 0.01 s
TRACK_LIMIT = 2.4         # m

# §7.3 random start ranges: x (m), x' (m/s), theta (deg), theta' (deg/s, as printed).
RANDOM_START_RANGES = ((-2.4, 2.4), (-1.0, 1.0), (-12.0, 12.0), (-1.5, 1.5))
WHITLEY_FRACTIONS = (0.05, 0.275, 0.5, 0.725, 0.95)
GENERALISATION_STEPS = 1000

# Gruau et al. (1996)'s damping fitness: the first 1,000 steps, a window of the last 100 balanced ones. State
# entries after the plant's: the number of steps recorded (up to DAMPING_STEPS), then the window as a ring.
DAMPING_STEPS = 1000
DAMPING_WINDOW = 100
DAMPING_SLOTS = 1 + DAMPING_WINDOW
DAMPING_CAP = 1e5        # F is capped here (a window summing to < 7e-6), so that a success is always above it
SOLVED_BONUS = 1e6       # added to F by an evaluation that balances every step: success as a function of fitness


class PoleSpec(FrozenSpec):
    """Pole balancing (§2.1.2): single pole of full length ``pole_length``, or the double-pole system."""

    name: Literal["single-pole", "double-pole"]
    pole_length: float = Field(1.0, gt=0, le=10, description="full length (m) of the (long) pole")
    velocities: bool = True
    output: Literal["bang-bang", "real"] = "bang-bang"
    start: Literal["fixed", "random"] = "fixed"
    input_range: Literal["symmetric", "unit"] = "symmetric"
    success_steps: int | None = Field(None, gt=0, description="default 100,000 (120,000 with random starts)")
    generalisation: bool = Field(False, description="run Whitley's 625-state test (§7.3) on the final controller")
    fitness: Literal["steps", "damping"] = Field("steps", description="steps balanced (the thesis), or Gruau's "
                                                "damping fitness (Gruau et al. 1996; not in the thesis)")

    @model_validator(mode="after")
    def _check(self) -> PoleSpec:
        if self.name == "double-pole" and self.pole_length != 1.0:
            raise ValueError("double-pole: pole_length is fixed at 1.0 m (with the 0.1 m short pole)")
        return self

    @property
    def steps(self) -> int:
        return self.success_steps or (120_000 if self.start == "random" else 100_000)


def make_params(pole_lengths: tuple[float, ...], pole_masses: tuple[float, ...], angle_limit_deg: float) -> np.ndarray:
    """Parameter vector for poles of the given *full* lengths (m) and masses (kg)."""
    n = len(pole_lengths)
    p = np.zeros(P_POLES + POLE_FIELDS * n)
    p[P_NPOLES] = n
    p[P_FORCE] = FORCE
    p[P_CART_MASS] = CART_MASS
    p[P_MU_C] = CART_FRICTION
    p[P_G] = GRAVITY
    p[P_DT] = CONTROL_DT / SUBSTEPS
    p[P_SUBSTEPS] = SUBSTEPS
    p[P_TRACK] = TRACK_LIMIT
    p[P_ANGLE] = math.radians(angle_limit_deg)
    for i, (length, mass) in enumerate(zip(pole_lengths, pole_masses)):
        base = P_POLES + POLE_FIELDS * i
        p[base] = mass
        p[base + 1] = length / 2.0
        p[base + 2] = POLE_FRICTION
    return p


@njit(cache=True)
def derivative(state: np.ndarray, params: np.ndarray, force: float, out: np.ndarray) -> None:
    """Write d(state)/dt into ``out`` (Gomez et al. equations, §2.1.2)."""
    n = int(params[P_NPOLES])
    g = params[P_G]
    xdot = state[1]
    sgn = 0.0
    if xdot > 0.0:
        sgn = 1.0
    elif xdot < 0.0:
        sgn = -1.0
    f_sum = 0.0
    m_sum = 0.0
    for i in range(n):
        base = P_POLES + POLE_FIELDS * i
        m = params[base]
        hl = params[base + 1]
        mu = params[base + 2]
        th = state[2 + 2 * i]
        thd = state[3 + 2 * i]
        s = math.sin(th)
        c = math.cos(th)
        out[2 + 2 * i] = s  # keep sin/cos for the second pass: no allocation, one evaluation each
        out[3 + 2 * i] = c
        f_sum += m * hl * thd * thd * s + 0.75 * m * c * (mu * thd / (m * hl) + g * s)
        m_sum += m * (1.0 - 0.75 * c * c)
    xacc = (force - params[P_MU_C] * sgn + f_sum) / (params[P_CART_MASS] + m_sum)
    out[0] = xdot
    out[1] = xacc
    for i in range(n):
        base = P_POLES + POLE_FIELDS * i
        m = params[base]
        hl = params[base + 1]
        mu = params[base + 2]
        s = out[2 + 2 * i]
        c = out[3 + 2 * i]
        thd = state[3 + 2 * i]
        out[2 + 2 * i] = thd
        out[3 + 2 * i] = -0.75 / hl * (xacc * c + g * s + mu * thd / (m * hl))


@njit(cache=True)
def step(state: np.ndarray, params: np.ndarray, force: float, work: np.ndarray) -> None:
    """Advance ``state`` in place by one control step. ``work`` is float64[5, len(state)] scratch."""
    n = int(params[P_NPOLES])
    dim = state.shape[0]
    if n == 1 and dim == 4:
        c = consts1(params)
        state[0], state[1], state[2], state[3] = rk4_1(state[0], state[1], state[2], state[3], force, c)
    elif n == 2 and dim == 6:
        c = consts2(params)
        (state[0], state[1], state[2], state[3], state[4],
         state[5]) = rk4_2(state[0], state[1], state[2], state[3], state[4], state[5], force, c)
    else:
        step_generic(state, params, force, work)


@njit(cache=True)
def step_generic(state: np.ndarray, params: np.ndarray, force: float, work: np.ndarray) -> None:
    """Any number of poles, through :func:`derivative` (the 1- and 2-pole kernels give the same bits)."""
    dim = state.shape[0]
    dt = params[P_DT]
    for _ in range(int(params[P_SUBSTEPS])):
        derivative(state, params, force, work[0])
        for j in range(dim):
            work[4, j] = state[j] + 0.5 * dt * work[0, j]
        derivative(work[4], params, force, work[1])
        for j in range(dim):
            work[4, j] = state[j] + 0.5 * dt * work[1, j]
        derivative(work[4], params, force, work[2])
        for j in range(dim):
            work[4, j] = state[j] + dt * work[2, j]
        derivative(work[4], params, force, work[3])
        for j in range(dim):
            state[j] += dt / 6.0 * (work[0, j] + 2.0 * work[1, j] + 2.0 * work[2, j] + work[3, j])


# ---- 1- and 2-pole kernels ----------------------------------------------------------------------------------
# Scalars in registers instead of arrays, and the per-pole constants computed once (m l, 3/4 m, -3/(4 l)) instead
# of in every derivative. Every operation is the one :func:`derivative` and :func:`step_generic` perform, in the
# same order (products associate left to right: m * hl * thd is (m * hl) * thd), so the results are the same
# bits; mu * thd / (m l), used twice per pole, is computed once (the same value).
@njit(cache=True, error_model="numpy", _nrt=False)
def _pole(params: np.ndarray, i: int):
    base = P_POLES + POLE_FIELDS * i
    m = params[base]
    hl = params[base + 1]
    return m, m * hl, 0.75 * m, params[base + 2], -0.75 / hl


@njit(cache=True, error_model="numpy", _nrt=False)
def consts1(params: np.ndarray):
    """Constants of the single-pole kernel (a tuple: no allocation)."""
    m, mhl, q, mu, r = _pole(params, 0)
    return (m, mhl, q, mu, r, params[P_G], params[P_MU_C], params[P_CART_MASS], params[P_DT],
            float(int(params[P_SUBSTEPS])))


@njit(cache=True, error_model="numpy", _nrt=False)
def consts2(params: np.ndarray):
    """Constants of the double-pole kernel (a tuple: no allocation)."""
    m1, mhl1, q1, mu1, r1 = _pole(params, 0)
    m2, mhl2, q2, mu2, r2 = _pole(params, 1)
    return (m1, mhl1, q1, mu1, r1, m2, mhl2, q2, mu2, r2, params[P_G], params[P_MU_C], params[P_CART_MASS],
            params[P_DT], float(int(params[P_SUBSTEPS])))


@njit(cache=True, error_model="numpy", inline="always")
def _sgn(xdot: float) -> float:
    sgn = 0.0
    if xdot > 0.0:
        sgn = 1.0
    elif xdot < 0.0:
        sgn = -1.0
    return sgn


@njit(cache=True, error_model="numpy", inline="always")
def _acc1(xd, th, thd, force, c):
    """(x'', theta'') of one pole: :func:`derivative` with n = 1."""
    m, mhl, q, mu, r, g, mu_c, cart = c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]
    s = math.sin(th)
    co = math.cos(th)
    h = mu * thd / mhl
    f_sum = 0.0
    m_sum = 0.0
    f_sum += mhl * thd * thd * s + q * co * (h + g * s)
    m_sum += m * (1.0 - 0.75 * co * co)
    xacc = (force - mu_c * _sgn(xd) + f_sum) / (cart + m_sum)
    return xacc, r * (xacc * co + g * s + h)


@njit(cache=True, error_model="numpy", inline="always")
def _acc2(xd, th1, thd1, th2, thd2, force, c):
    """(x'', theta_1'', theta_2''): :func:`derivative` with n = 2."""
    m1, mhl1, q1, mu1, r1 = c[0], c[1], c[2], c[3], c[4]
    m2, mhl2, q2, mu2, r2 = c[5], c[6], c[7], c[8], c[9]
    g, mu_c, cart = c[10], c[11], c[12]
    s1 = math.sin(th1)
    c1 = math.cos(th1)
    s2 = math.sin(th2)
    c2 = math.cos(th2)
    h1 = mu1 * thd1 / mhl1
    h2 = mu2 * thd2 / mhl2
    f_sum = 0.0
    m_sum = 0.0
    f_sum += mhl1 * thd1 * thd1 * s1 + q1 * c1 * (h1 + g * s1)
    m_sum += m1 * (1.0 - 0.75 * c1 * c1)
    f_sum += mhl2 * thd2 * thd2 * s2 + q2 * c2 * (h2 + g * s2)
    m_sum += m2 * (1.0 - 0.75 * c2 * c2)
    xacc = (force - mu_c * _sgn(xd) + f_sum) / (cart + m_sum)
    return xacc, r1 * (xacc * c1 + g * s1 + h1), r2 * (xacc * c2 + g * s2 + h2)


@njit(cache=True, error_model="numpy", _nrt=False)
def rk4_1(x, xd, th, thd, force, c):
    """One control step of the single pole from (x, x', theta, theta'); returns the new state."""
    dt = c[8]
    hdt = 0.5 * dt
    dt6 = dt / 6.0
    for _ in range(int(c[9])):
        a0, a1 = _acc1(xd, th, thd, force, c)
        b0, b1 = _acc1(xd + hdt * a0, th + hdt * thd, thd + hdt * a1, force, c)
        bxd = xd + hdt * a0
        bthd = thd + hdt * a1
        c0, c1 = _acc1(xd + hdt * b0, th + hdt * bthd, thd + hdt * b1, force, c)
        cxd = xd + hdt * b0
        cthd = thd + hdt * b1
        exd = xd + dt * c0
        ethd = thd + dt * c1
        e0, e1 = _acc1(exd, th + dt * cthd, ethd, force, c)
        x = x + dt6 * (xd + 2.0 * bxd + 2.0 * cxd + exd)
        xd = xd + dt6 * (a0 + 2.0 * b0 + 2.0 * c0 + e0)
        th = th + dt6 * (thd + 2.0 * bthd + 2.0 * cthd + ethd)
        thd = thd + dt6 * (a1 + 2.0 * b1 + 2.0 * c1 + e1)
    return x, xd, th, thd


@njit(cache=True, error_model="numpy", _nrt=False)
def rk4_2(x, xd, t1, w1, t2, w2, force, c):
    """One control step of the double pole from (x, x', theta_1, theta_1', theta_2, theta_2')."""
    dt = c[13]
    hdt = 0.5 * dt
    dt6 = dt / 6.0
    for _ in range(int(c[14])):
        a0, a1, a2 = _acc2(xd, t1, w1, t2, w2, force, c)
        bxd = xd + hdt * a0
        bw1 = w1 + hdt * a1
        bw2 = w2 + hdt * a2
        b0, b1, b2 = _acc2(bxd, t1 + hdt * w1, bw1, t2 + hdt * w2, bw2, force, c)
        cxd = xd + hdt * b0
        cw1 = w1 + hdt * b1
        cw2 = w2 + hdt * b2
        c0, c1, c2 = _acc2(cxd, t1 + hdt * bw1, cw1, t2 + hdt * bw2, cw2, force, c)
        exd = xd + dt * c0
        ew1 = w1 + dt * c1
        ew2 = w2 + dt * c2
        e0, e1, e2 = _acc2(exd, t1 + dt * cw1, ew1, t2 + dt * cw2, ew2, force, c)
        x = x + dt6 * (xd + 2.0 * bxd + 2.0 * cxd + exd)
        xd = xd + dt6 * (a0 + 2.0 * b0 + 2.0 * c0 + e0)
        t1 = t1 + dt6 * (w1 + 2.0 * bw1 + 2.0 * cw1 + ew1)
        w1 = w1 + dt6 * (a1 + 2.0 * b1 + 2.0 * c1 + e1)
        t2 = t2 + dt6 * (w2 + 2.0 * bw2 + 2.0 * cw2 + ew2)
        w2 = w2 + dt6 * (a2 + 2.0 * b2 + 2.0 * c2 + e2)
    return x, xd, t1, w1, t2, w2


# ---- the plant interface (plants/interface.py) --------------------------------------------------------------
@njit(cache=True, error_model="numpy", _nrt=False)
def _consts1(params: np.ndarray):
    return pad(consts1(params))


@njit(cache=True, error_model="numpy", _nrt=False)
def _consts2(params: np.ndarray):
    return pad(consts2(params))


@njit(cache=True, error_model="numpy", _nrt=False)
def _step1(state, s0, act, c, params, scratch) -> None:
    (state[s0], state[s0 + 1], state[s0 + 2],
     state[s0 + 3]) = rk4_1(state[s0], state[s0 + 1], state[s0 + 2], state[s0 + 3], act, c)


@njit(cache=True, error_model="numpy", _nrt=False)
def _step2(state, s0, act, c, params, scratch) -> None:
    (state[s0], state[s0 + 1], state[s0 + 2], state[s0 + 3], state[s0 + 4],
     state[s0 + 5]) = rk4_2(state[s0], state[s0 + 1], state[s0 + 2], state[s0 + 3], state[s0 + 4], state[s0 + 5],
                            act, c)


@njit(cache=True, error_model="numpy", _nrt=False)
def _step_n(state, s0, act, c, params, scratch) -> None:
    step_generic(state[s0:s0 + scratch.shape[1]], params, act, scratch)


KERNELS = ((_consts1, _step1), (_consts2, _step2), (padded_no_consts, _step_n))


@njit(cache=True, error_model="numpy", _nrt=False)
def kernel_for(params: np.ndarray, dim: int) -> int:
    """The register kernels for one and two poles; any other number through :func:`step_generic`."""
    n = int(params[P_NPOLES])
    if n == 1 and (dim == 4 or dim == 4 + DAMPING_SLOTS):
        return 0
    if n == 2 and (dim == 6 or dim == 6 + DAMPING_SLOTS):
        return 1
    return 2


@njit(cache=True, error_model="numpy", _nrt=False)
def check(state: np.ndarray, s0: int, dim: int, params: np.ndarray):
    """Failure once the cart leaves the track or a pole passes the failure angle; else +1 for the step."""
    if abs(state[s0]) > params[P_TRACK]:
        return STATUS_FAILED, 0.0
    lim = params[P_ANGLE]
    n = int(params[P_NPOLES])
    for i in range(n):
        if abs(state[s0 + 2 + 2 * i]) > lim:
            return STATUS_FAILED, 0.0
    if dim > 2 + 2 * n:
        _record_swing(state, s0, s0 + 2 + 2 * n)
    return STATUS_TIMEOUT, 1.0


@njit(cache=True, error_model="numpy", _nrt=False)
def _record_swing(state: np.ndarray, s0: int, w: int) -> None:
    """Damping fitness: |x| + |x'| + |theta_1| + |theta_1'| of a balanced step into the window ring, for the
    first DAMPING_STEPS steps (state[w] counts them; step k goes to slot (k - 1) mod DAMPING_WINDOW)."""
    k = state[w]
    if k < DAMPING_STEPS:
        slot = int(k) % DAMPING_WINDOW
        state[w + 1 + slot] = abs(state[s0]) + abs(state[s0 + 1]) + abs(state[s0 + 2]) + abs(state[s0 + 3])
        state[w] = k + 1.0


@njit(cache=True, error_model="numpy", _nrt=False)
def damping_fitness(state: np.ndarray, w: int, balanced_all: bool) -> float:
    """Gruau et al. (1996): 0.1 t/1000 + 0.9 * 0.75 / (the window's sum, oldest step first; no term before 100
    steps), capped at DAMPING_CAP, plus SOLVED_BONUS when every step of the evaluation was balanced."""
    k = int(state[w])
    f = 0.1 * k / DAMPING_STEPS
    if k >= DAMPING_WINDOW:
        total = 0.0
        for j in range(DAMPING_WINDOW):
            total += state[w + 1 + (k - DAMPING_WINDOW + j) % DAMPING_WINDOW]
        f += 0.9 * (0.75 / total)
    f = min(f, DAMPING_CAP)
    if balanced_all:
        f += SOLVED_BONUS
    return f


@njit(cache=True, error_model="numpy", _nrt=False)
def fitness(status: int, steps: int, matches: float, ret: float, target: np.ndarray, state: np.ndarray, s0: int,
            dim: int, params: np.ndarray):
    """Fitness = steps balanced (§2.1.2), or with the damping window in the state, :func:`damping_fitness`."""
    w = 2 + 2 * int(params[P_NPOLES])
    if dim > w:
        return damping_fitness(state, s0 + w, status == STATUS_TIMEOUT), status
    return float(steps), status


@njit(cache=True, error_model="numpy", _nrt=False)
def action_scale(params: np.ndarray) -> float:
    """The force magnitude (N)."""
    return params[P_FORCE]


def failed(state: np.ndarray, params: np.ndarray) -> bool:
    """True once the cart leaves the track or a pole passes the failure angle (a pure test: asked about the
    plant's own entries, ``check`` records no damping window)."""
    return check(state, 0, 2 + 2 * int(params[P_NPOLES]), params)[0] == STATUS_FAILED


def whitley_grid(n_poles: int) -> np.ndarray:
    """The 625 start states of §7.3 (values at 0.05 .. 0.95 of each random-start range)."""
    axes = []
    for lo, hi in RANDOM_START_RANGES:
        axes.append([lo + f * (hi - lo) for f in WHITLEY_FRACTIONS])
    rows = []
    for x in axes[0]:
        for v in axes[1]:
            for t in axes[2]:
                for w in axes[3]:
                    s = np.zeros(2 + 2 * n_poles)
                    s[:4] = (x, v, math.radians(t), math.radians(w))
                    rows.append(s)
    return np.array(rows)


def build_task(spec: PoleSpec) -> Task:
    """Single pole (0.1 kg, failure at 12 deg) or double pole (1 m / 0.1 kg and 0.1 m / 0.01 kg, 36 deg)."""
    if spec.name == "single-pole":
        lengths, masses, limit = (spec.pole_length,), (0.1,), 12.0
    else:
        lengths, masses, limit = (1.0, 0.1), (0.1, 0.01), 36.0
    params = make_params(lengths, masses, limit)
    idx, scale = observation_scales(len(lengths), spec.velocities, limit)
    a, b = (1.0, 0.0) if spec.input_range == "symmetric" else (0.5, 0.5)
    obs = np.stack([np.zeros_like(idx), idx, scale * a, np.full_like(idx, b)], axis=1)
    start = np.zeros(2 + 2 * len(lengths) + (DAMPING_SLOTS if spec.fitness == "damping" else 0))
    if spec.name == "double-pole":
        start[2] = math.radians(4.0)  # the long pole starts at 4 degrees (§2.1.2; Gruau et al. used 4.5)
    mode = ACTION_REAL if spec.output == "real" else ACTION_BANG_BANG
    grid = whitley_grid(len(lengths)) if spec.generalisation else None
    return Task(CODE, params, obs, mode, len(idx), 1, spec.output == "real", spec.steps, start,
                spec.start == "random", grid=grid, grid_steps=GENERALISATION_STEPS, rules=RULES)


def draw_start(task: Task, rng: np.random.Generator) -> np.ndarray:
    """§7.3: x, x', theta, theta' uniform over :data:`RANDOM_START_RANGES` (drawn in that order); the short
    pole keeps its fixed start."""
    s = task.fixed_start.copy()
    (x0, x1), (v0, v1), (t0, t1), (w0, w1) = RANDOM_START_RANGES
    s[0] = rng.uniform(x0, x1)
    s[1] = rng.uniform(v0, v1)
    s[2] = math.radians(rng.uniform(t0, t1))
    s[3] = math.radians(rng.uniform(w0, w1))
    return s


def damping(task: Task) -> bool:
    """The task scores with Gruau's damping fitness (its state carries the window)."""
    return task.fixed_start.shape[0] > 2 + 2 * int(task.params[P_NPOLES])


def solved(task: Task, fitness: np.ndarray) -> np.ndarray:
    """Balanced ``max_steps`` steps (with the damping fitness: the SOLVED_BONUS it then carries)."""
    return fitness >= (SOLVED_BONUS if damping(task) else task.max_steps)


def steps_of(task: Task, fitness: np.ndarray) -> np.ndarray:
    """The fitness is the number of steps. The damping fitness tells the steps of a success (``max_steps``)
    and of a fall within 100 steps (F = t / 10,000); otherwise -1, not known from the fitness (0 for -inf)."""
    finite = np.isfinite(fitness)
    if not damping(task):
        return np.where(finite, fitness, 0).astype(np.int64)
    known = np.where(finite, fitness, 0.0)
    early = finite & (known < 0.1 * DAMPING_WINDOW / DAMPING_STEPS)
    return np.select([~finite, known >= SOLVED_BONUS, early],
                     [0, task.max_steps, np.rint(known * 10 * DAMPING_STEPS)], -1).astype(np.int64)


def grid_solved(task: Task, steps: np.ndarray, status: np.ndarray) -> np.ndarray:
    """A grid state is solved when balanced for the grid's 1,000 steps (§7.3)."""
    return steps >= task.grid_steps


RULES = Rules(draw_start, solved, steps_of, grid_solved)


def observation_scales(n_poles: int, velocities: bool, angle_limit_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """State indices observed and their scalings (Tables 4.1-4.4)."""
    ang = 1.0 / math.radians(angle_limit_deg)
    idx = [0]
    scale = [1.0 / TRACK_LIMIT]
    if velocities:
        idx.append(1)
        scale.append(1.0 / 6.0)
    for i in range(n_poles):
        idx.append(2 + 2 * i)
        scale.append(ang)
        if velocities:
            idx.append(3 + 2 * i)
            scale.append(1.0 / 6.0 if i == 0 else 1.0 / 24.0)
    return np.array(idx, dtype=np.float64), np.array(scale)

Spec = PoleSpec   # the [plant] model of this module (plants/interface.py)
