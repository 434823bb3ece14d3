"""Acrobot swing-up at 20 Hz (thesis §2.1.3, Table 2.4; Sutton 1996; da Motta Salles Barreto & Anderson 2008).

Dynamics, with torque tau in {+1, -1, 0} N m on the hip joint (Sutton's 1996 paper form, as printed in §2.1.3):

    d1   = m1 lc1^2 + m2 (l1^2 + lc2^2 + 2 l1 lc2 cos t2) + I1 + I2
    d2   = m2 (lc2^2 + l1 lc2 cos t2) + I2
    phi2 = m2 lc2 g cos(t1 + t2 - pi/2)
    phi1 = -m2 l1 lc2 t2'^2 sin t2 - 2 m2 l1 lc2 t2' t1' sin t2 + (m1 lc1 + m2 l1) g cos(t1 - pi/2) + phi2
    t2'' = (tau + d2/d1 phi1 - phi2) / (m2 lc2^2 + I2 - d2^2/d1)
    t1'' = -(d2 t2'' + phi1) / d1

m1 = m2 = 1 kg, l1 = l2 = 1 m, lc1 = lc2 = 0.5 m, I1 = I2 = 1 kg m^2, g = 9.8 m/s^2.
Velocities are bounded to t1' in [-4 pi, 4 pi], t2' in [-9 pi, 9 pi], both inside the derivative and after
every integration step. Integration: RK4, one 0.05 s control step (20 Hz) = two 0.025 s sub-steps.

State (float64[4]): [t1, t2, t1', t2'] (rad, rad/s); start at rest hanging down, all zero. Angles are not
wrapped (the inputs are sin/cos; the original code's wrap subtracted pi, a bug).

Observation: [sin t1, cos t1, sin t2, cos t2, t1'/(4 pi), t2'/(9 pi)] (velocity scalings of the original
code; §2.1.3 lists the raw velocities).
Goal: tip more than one link above the bar, -(cos t1 + cos(t1 + t2)) > 1, checked after each step.
Reward -1 per step before the goal; an evaluation ends at the goal or after 4,000 steps (§6.4).
Actions: bang-zero-bang, argmax of three real outputs mapped to torques [0, -1, +1] (ties to the first; the
output order of the original code).

Option ``task = "handstand"`` (not in the thesis; §8.2 names it): swing up, then hold both links upright, the
task of Spong (1995) and Sutton and Barto (1998, §11.3). Upright: link 1 and link 2 (its absolute angle
t1 + t2) both within ``handstand_tolerance`` (0.3 rad) of vertical; success: upright for ``handstand_steps``
consecutive steps (400 = 20 s), which ends the evaluation. benchmarks/acrobot_lqr.py shows the task feasible: a
linear-quadratic regulator with the same 20 Hz bang-zero-bang torques holds it from starts within 0.005 rad of the
handstand at rest (per N m of ``torque``). The state gains (current hold, longest hold, highest tip) after the
plant's four entries; fitness: the longest hold plus (highest tip + 2) / 8 (the swing-up's shaping, below one
step), and a success scores HANDSTAND_SOLVED - k for a hold completed at step k.
"""
from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numba import njit
from pydantic import Field

from plants.interface import Rules, fixed_start, goal_fitness, goal_solved, goal_steps, one_kernel, pad
from plants.kinds import ACTION_ARGMAX3, PLANT_ACROBOT, STATUS_GOAL, STATUS_TIMEOUT
from plants.spec_base import FrozenSpec
from plants.task import Task

CODE = PLANT_ACROBOT
NAME = "acrobot"

(P_M1, P_M2, P_L1, P_LC1, P_LC2, P_I1, P_I2, P_G, P_DT, P_SUBSTEPS, P_V1MAX, P_V2MAX, P_TORQUE, P_TOLERANCE,
 P_HOLD) = range(15)
CONTROL_DT = 0.05  # s (20 Hz)
SUBSTEPS = 2
MAX_STEPS = 4000
HANDSTAND_SLOTS = 3            # state entries after the plant's: current hold, longest hold, highest tip (m)
HANDSTAND_SOLVED = 1e6         # a success scores this minus its step (>= 900,000); any other, below hold + 1


class AcrobotSpec(FrozenSpec):
    """Acrobot swing-up at 20 Hz (§2.1.3), or swing-up then handstand (§8.2)."""

    name: Literal["acrobot"]
    max_steps: int = Field(MAX_STEPS, gt=0, le=100_000)
    task: Literal["swing-up", "handstand"] = Field("swing-up", description="the thesis's swing-up, or swing-up "
                                                   "then handstand (§8.2; not in the thesis)")
    torque: float = Field(1.0, gt=0, le=10, description="torque magnitude (N m); the thesis's is 1")
    handstand_tolerance: float = Field(0.3, gt=0, le=math.pi / 2, description="rad from vertical, both links")
    handstand_steps: int = Field(400, gt=0, le=100_000, description="consecutive upright steps for success")


def make_params(torque: float = 1.0, tolerance: float = 0.3, hold: int = 400) -> np.ndarray:
    """Table 2.4 constants, the torque magnitude, and the handstand's tolerance (rad) and hold (steps)."""
    return np.array([1.0, 1.0, 1.0, 0.5, 0.5, 1.0, 1.0, 9.8, CONTROL_DT / SUBSTEPS, SUBSTEPS,
                     4.0 * math.pi, 9.0 * math.pi, torque, tolerance, hold])


@njit(cache=True)
def _bound(v: float, lim: float) -> float:
    return min(max(v, -lim), lim)


@njit(cache=True)
def derivative(state: np.ndarray, params: np.ndarray, tau: float, out: np.ndarray) -> None:
    """Write d(state)/dt into ``out`` (§2.1.3 equations, evaluated by the kernel's :func:`_acc`)."""
    out[0], out[1], out[2], out[3] = _acc(state[0], state[1], state[2], state[3], tau, consts(params))


@njit(cache=True)
def step(state: np.ndarray, params: np.ndarray, tau: float, work: np.ndarray) -> None:
    """Advance ``state`` in place by one 0.05 s control step. ``work`` is float64[5, 4] scratch (unused: the
    kernel keeps the state in registers)."""
    c = consts(params)
    state[0], state[1], state[2], state[3] = rk4(state[0], state[1], state[2], state[3], tau, c)


# ---- kernel -------------------------------------------------------------------------------------------------
# The state in scalars and the products of constants formed once; every operation is the one of
# :func:`derivative` and of the RK4 loop above it, in the same order (products associate left to right:
# m1 * lc1 * lc1 is (m1 * lc1) * lc1), so the results are the same bits.
@njit(cache=True, error_model="numpy", _nrt=False)
def consts(params: np.ndarray):
    """Constants of :func:`rk4` (a tuple: no allocation)."""
    m1 = params[P_M1]
    m2 = params[P_M2]
    l1 = params[P_L1]
    lc1 = params[P_LC1]
    lc2 = params[P_LC2]
    i1 = params[P_I1]
    i2 = params[P_I2]
    g = params[P_G]
    return (m1 * lc1 * lc1,                       # 0  d1: m1 lc1^2
            l1 * l1 + lc2 * lc2,                  # 1  d1: l1^2 + lc2^2
            2.0 * l1 * lc2,                       # 2  d1: 2 l1 lc2
            lc2 * lc2,                            # 3  d2: lc2^2
            l1 * lc2,                             # 4  d2: l1 lc2
            m2, i1, i2,                           # 5, 6, 7
            m2 * lc2 * g,                         # 8  phi2
            -m2 * l1 * lc2,                       # 9  phi1, first term
            2.0 * m2 * l1 * lc2,                  # 10 phi1, second term
            (m1 * lc1 + m2 * l1) * g,             # 11 phi1, third term
            m2 * lc2 * lc2 + i2,                  # 12 t2'' denominator
            params[P_V1MAX], params[P_V2MAX], params[P_DT], float(int(params[P_SUBSTEPS])))


@njit(cache=True, error_model="numpy", inline="always")
def _acc(t1, t2, w1, w2, tau, c):
    """(t1', t2', t1'', t2''): :func:`derivative`."""
    d1t = _bound(w1, c[13])
    d2t = _bound(w2, c[14])
    c2 = math.cos(t2)
    s2 = math.sin(t2)
    m2 = c[5]
    d1 = c[0] + m2 * (c[1] + c[2] * c2) + c[6] + c[7]
    d2 = m2 * (c[3] + c[4] * c2) + c[7]
    phi2 = c[8] * math.cos(t1 + t2 - 0.5 * math.pi)
    phi1 = c[9] * d2t * d2t * s2 - c[10] * d2t * d1t * s2 + c[11] * math.cos(t1 - 0.5 * math.pi) + phi2
    acc2 = (tau + d2 / d1 * phi1 - phi2) / (c[12] - d2 * d2 / d1)
    acc1 = -(d2 * acc2 + phi1) / d1
    return d1t, d2t, acc1, acc2


@njit(cache=True, error_model="numpy", _nrt=False)
def rk4(t1, t2, w1, w2, tau, c):
    """One control step from (t1, t2, t1', t2'); returns the new state."""
    dt = c[15]
    hdt = 0.5 * dt
    dt6 = dt / 6.0
    for _ in range(int(c[16])):
        a0, a1, a2, a3 = _acc(t1, t2, w1, w2, tau, c)
        b0, b1, b2, b3 = _acc(t1 + hdt * a0, t2 + hdt * a1, w1 + hdt * a2, w2 + hdt * a3, tau, c)
        c0, c1, c2, c3 = _acc(t1 + hdt * b0, t2 + hdt * b1, w1 + hdt * b2, w2 + hdt * b3, tau, c)
        e0, e1, e2, e3 = _acc(t1 + dt * c0, t2 + dt * c1, w1 + dt * c2, w2 + dt * c3, tau, c)
        t1 = t1 + dt6 * (a0 + 2.0 * b0 + 2.0 * c0 + e0)
        t2 = t2 + dt6 * (a1 + 2.0 * b1 + 2.0 * c1 + e1)
        w1 = _bound(w1 + dt6 * (a2 + 2.0 * b2 + 2.0 * c2 + e2), c[13])
        w2 = _bound(w2 + dt6 * (a3 + 2.0 * b3 + 2.0 * c3 + e3), c[14])
    return t1, t2, w1, w2


# ---- the plant interface (plants/interface.py) --------------------------------------------------------------
@njit(cache=True, error_model="numpy", _nrt=False)
def _consts(params: np.ndarray):
    return pad(consts(params))


@njit(cache=True, error_model="numpy", _nrt=False)
def _step(state, s0, act, c, params, scratch) -> None:
    (state[s0], state[s0 + 1], state[s0 + 2],
     state[s0 + 3]) = rk4(state[s0], state[s0 + 1], state[s0 + 2], state[s0 + 3], act, c)


KERNELS = ((_consts, _step),)
kernel_for = one_kernel


@njit(cache=True, error_model="numpy", _nrt=False)
def action_scale(params: np.ndarray) -> float:
    """The torque magnitude (N m)."""
    return params[P_TORQUE]


@njit(cache=True, error_model="numpy", _nrt=False)
def _off_vertical(angle: float) -> float:
    """|angle - pi| wrapped into [0, pi]: how far a link of this absolute angle is from upright (rad)."""
    d = (angle - math.pi) % (2.0 * math.pi)
    return min(d, 2.0 * math.pi - d)


@njit(cache=True, error_model="numpy", _nrt=False)
def upright(t1: float, t2: float, tolerance: float) -> bool:
    """Both links within ``tolerance`` of vertical: link 1 at t1, link 2 at t1 + t2 (absolute)."""
    return _off_vertical(t1) <= tolerance and _off_vertical(t1 + t2) <= tolerance


@njit(cache=True, error_model="numpy", _nrt=False)
def check(state: np.ndarray, s0: int, dim: int, params: np.ndarray):
    """Swing-up: the goal is the tip more than one link length (1 m) above the bar; -1 for every step before it.
    Handstand (the state has its three extra entries): +1 for an upright step; the goal is a hold of
    ``P_HOLD`` consecutive upright steps."""
    height = -(math.cos(state[s0]) + math.cos(state[s0] + state[s0 + 1]))
    if dim == 4:
        if height > 1.0:
            return STATUS_GOAL, 0.0
        return STATUS_TIMEOUT, -1.0
    h = s0 + 4
    up = upright(state[s0], state[s0 + 1], params[P_TOLERANCE])
    state[h] = state[h] + 1.0 if up else 0.0
    state[h + 1] = max(state[h + 1], state[h])
    state[h + 2] = max(state[h + 2], height)
    if state[h] >= params[P_HOLD]:
        return STATUS_GOAL, 1.0
    return STATUS_TIMEOUT, 1.0 if up else 0.0


@njit(cache=True, error_model="numpy", _nrt=False)
def fitness(status: int, steps: int, matches: float, ret: float, target: np.ndarray, state: np.ndarray, s0: int,
            dim: int, params: np.ndarray):
    """Swing-up: :func:`plants.interface.goal_fitness`. Handstand: HANDSTAND_SOLVED - k for a hold completed at
    step k; else the longest hold (steps) + (highest tip + 2) / 8."""
    if dim == 4:
        return goal_fitness(status, steps, matches, ret, target)
    if status == STATUS_GOAL:
        return HANDSTAND_SOLVED - float(steps), status
    return state[s0 + 5] + (state[s0 + 6] + 2.0) / 8.0, status


def goal_reached(state: np.ndarray) -> bool:
    """Tip more than one link length (1 m) above the bar."""
    return check(state, 0, 4, np.zeros(1))[0] == STATUS_GOAL


def build_task(spec: AcrobotSpec) -> Task:
    """Inputs [sin t1, cos t1, sin t2, cos t2, t1'/(4 pi), t2'/(9 pi)]; three outputs, argmax -> [0, -T, +T]."""
    obs = np.array([[1, 0, 0, 0], [2, 0, 0, 0], [1, 1, 0, 0], [2, 1, 0, 0],
                    [0, 2, 1 / (4 * math.pi), 0], [0, 3, 1 / (9 * math.pi), 0]], dtype=np.float64)
    start = np.zeros(4)
    if spec.task == "handstand":
        start = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -2.0])   # holds 0, 0; the tip hangs 2 m below the bar
    params = make_params(spec.torque, spec.handstand_tolerance, spec.handstand_steps)
    return Task(CODE, params, obs, ACTION_ARGMAX3, 6, 3, True, spec.max_steps, start, False, rules=RULES)


def handstand(task: Task) -> bool:
    """The task is the handstand (its state carries the hold counters)."""
    return task.fixed_start.shape[0] > 4


def solved(task: Task, fitness: np.ndarray) -> np.ndarray:
    """Swing-up: the goal reached. Handstand: the hold completed (fitness HANDSTAND_SOLVED - k, k <= max_steps)."""
    if not handstand(task):
        return goal_solved(task, fitness)
    return np.isfinite(fitness) & (fitness >= HANDSTAND_SOLVED - task.max_steps)


def steps_of(task: Task, fitness: np.ndarray) -> np.ndarray:
    """The trajectory length: k for a goal (or a completed hold) at step k, max_steps otherwise."""
    if not handstand(task):
        return goal_steps(task, fitness)
    done = solved(task, fitness)
    return np.where(done, HANDSTAND_SOLVED - np.where(done, fitness, 0), task.max_steps).astype(np.int64)


RULES = Rules(fixed_start, solved, steps_of)


def tip_height(state: np.ndarray) -> float:
    """Height of the tip above the bar (m), for plots."""
    return float(-(math.cos(state[0]) + math.cos(state[0] + state[1])))

Spec = AcrobotSpec   # the [plant] model of this module (plants/interface.py)
