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
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

P_M1, P_M2, P_L1, P_LC1, P_LC2, P_I1, P_I2, P_G, P_DT, P_SUBSTEPS, P_V1MAX, P_V2MAX = range(12)
CONTROL_DT = 0.05  # s (20 Hz)
SUBSTEPS = 2
MAX_STEPS = 4000


def make_params() -> np.ndarray:
    """Table 2.4 constants."""
    return np.array([1.0, 1.0, 1.0, 0.5, 0.5, 1.0, 1.0, 9.8, CONTROL_DT / SUBSTEPS, SUBSTEPS,
                     4.0 * math.pi, 9.0 * math.pi])


@njit(cache=True)
def _bound(v: float, lim: float) -> float:
    return min(max(v, -lim), lim)


@njit(cache=True)
def derivative(state: np.ndarray, params: np.ndarray, tau: float, out: np.ndarray) -> None:
    """Write d(state)/dt into ``out`` (§2.1.3 equations)."""
    m1 = params[P_M1]
    m2 = params[P_M2]
    l1 = params[P_L1]
    lc1 = params[P_LC1]
    lc2 = params[P_LC2]
    i1 = params[P_I1]
    i2 = params[P_I2]
    g = params[P_G]
    t1 = state[0]
    t2 = state[1]
    d1t = _bound(state[2], params[P_V1MAX])
    d2t = _bound(state[3], params[P_V2MAX])
    c2 = math.cos(t2)
    s2 = math.sin(t2)
    d1 = m1 * lc1 * lc1 + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * c2) + i1 + i2
    d2 = m2 * (lc2 * lc2 + l1 * lc2 * c2) + i2
    phi2 = m2 * lc2 * g * math.cos(t1 + t2 - 0.5 * math.pi)
    phi1 = (-m2 * l1 * lc2 * d2t * d2t * s2 - 2.0 * m2 * l1 * lc2 * d2t * d1t * s2
            + (m1 * lc1 + m2 * l1) * g * math.cos(t1 - 0.5 * math.pi) + phi2)
    acc2 = (tau + d2 / d1 * phi1 - phi2) / (m2 * lc2 * lc2 + i2 - d2 * d2 / d1)
    acc1 = -(d2 * acc2 + phi1) / d1
    out[0] = d1t
    out[1] = d2t
    out[2] = acc1
    out[3] = acc2


@njit(cache=True)
def step(state: np.ndarray, params: np.ndarray, tau: float, work: np.ndarray) -> None:
    """Advance ``state`` in place by one 0.05 s control step. ``work`` is float64[5, 4] scratch."""
    dt = params[P_DT]
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    tmp = work[4]
    for _ in range(int(params[P_SUBSTEPS])):
        derivative(state, params, tau, k1)
        for j in range(4):
            tmp[j] = state[j] + 0.5 * dt * k1[j]
        derivative(tmp, params, tau, k2)
        for j in range(4):
            tmp[j] = state[j] + 0.5 * dt * k2[j]
        derivative(tmp, params, tau, k3)
        for j in range(4):
            tmp[j] = state[j] + dt * k3[j]
        derivative(tmp, params, tau, k4)
        for j in range(4):
            state[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        state[2] = _bound(state[2], params[P_V1MAX])
        state[3] = _bound(state[3], params[P_V2MAX])


@njit(cache=True)
def goal_reached(state: np.ndarray) -> bool:
    """Tip more than one link length (1 m) above the bar."""
    return -(math.cos(state[0]) + math.cos(state[0] + state[1])) > 1.0


def tip_height(state: np.ndarray) -> float:
    """Height of the tip above the bar (m), for plots."""
    return float(-(math.cos(state[0]) + math.cos(state[0] + state[1])))
