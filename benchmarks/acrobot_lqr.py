"""Can the thesis's acrobot hold a handstand at all? A linear-quadratic regulator on the compiled plant.

The acrobot of §2.1.3 (plants/acrobot.py: Sutton's constants, RK4, velocity bounds) is linearised around the
handstand (t1 = pi, t2 = 0, at rest) as the map of one control step, by central differences of the plant's own
RK4 step; a discrete LQR (scipy's Riccati solver, Q = diag(10, 10, 1, 1), R = 1) is then run in closed loop on the
nonlinear plant with its torque clipped to the bound (or rounded to the bang-zero-bang torques {-b, 0, +b} of
the thesis's controllers). From every start on a grid of angle offsets at rest, a start is held when both links
stay above the horizontal for 20 s and end within 0.01 rad of vertical (the underactuated correction swings the
second link well away from vertical on the way: from dt1 = 0.05 rad it passes 0.5 rad); with bang-zero-bang
torques, which chatter in a limit cycle and never settle, when both links stay within 0.3 rad for 20 s: the
success rule of the handstand task (`[plant] task = "handstand"`). Printed: per control rate and torque bound, the
largest offset d such that every start with |dt1|, |dt2| <= d is held.

    python benchmarks/acrobot_lqr.py
"""
from __future__ import annotations

import argparse
import math

import numpy as np
from scipy.linalg import solve_discrete_are

from plants import acrobot

UPRIGHT = np.array([math.pi, 0.0, 0.0, 0.0])
HOLD_S = 20.0
BAND = math.pi / 2   # rad: both links above the horizontal all the time
SETTLE = 0.01        # rad: and within this of vertical at the end
HOLD_BAND = 0.3      # rad: bang-zero-bang: both links within this of vertical all the time


def params_at(rate_hz: float) -> np.ndarray:
    """The acrobot's parameters with a control step of 1 / rate_hz (two RK4 sub-steps, as at 20 Hz)."""
    p = acrobot.make_params()
    p[acrobot.P_DT] = 1.0 / rate_hz / acrobot.SUBSTEPS
    return p


def step(x: np.ndarray, u: float, c) -> np.ndarray:
    return np.array(acrobot.rk4(x[0], x[1], x[2], x[3], u, c))


def linearise(c, eps: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of one control step around the handstand, by central differences of the RK4 step."""
    a = np.zeros((4, 4))
    for j in range(4):
        d = np.zeros(4)
        d[j] = eps
        a[:, j] = (step(UPRIGHT + d, 0.0, c) - step(UPRIGHT - d, 0.0, c)) / (2 * eps)
    b = ((step(UPRIGHT, eps, c) - step(UPRIGHT, -eps, c)) / (2 * eps))[:, None]
    return a, b


def lqr_gain(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    q, r = np.diag([10.0, 10.0, 1.0, 1.0]), np.array([[1.0]])
    p = solve_discrete_are(a, b, q, r)
    return np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)[0]


def held(x0: np.ndarray, k: np.ndarray, c, bound: float, steps: int, bang: bool) -> bool:
    """Real torque: both links above the horizontal throughout and within SETTLE of vertical at the end.
    Bang-zero-bang (it cannot settle: it chatters in a limit cycle): both links within HOLD_BAND throughout."""
    x = x0.copy()
    band = HOLD_BAND if bang else BAND
    for _ in range(steps):
        e = x - UPRIGHT
        u = float(np.clip(-k @ e, -bound, bound))
        if bang:
            u = bound * round(u / bound)    # the nearest of -b, 0, +b
        x = step(x, u, c)
        if not acrobot.upright(x[0], x[1], band):     # the handstand task's test (plants/acrobot.py)
            return False
    return bang or (abs(x[0] - math.pi) < SETTLE and abs(x[1]) < SETTLE)


def balance_region(rate: float, bound: float, bang: bool, grid: np.ndarray) -> float:
    """The largest d of ``grid`` with every start |dt1|, |dt2| <= d (7 x 7 points, at rest) held."""
    c = acrobot.consts(params_at(rate))
    k = lqr_gain(*linearise(c))
    steps = int(round(HOLD_S * rate))
    best = 0.0
    for d in grid:
        offsets = np.linspace(-d, d, 7)
        if all(held(UPRIGHT + np.array([o1, o2, 0.0, 0.0]), k, c, bound, steps, bang)
               for o1 in offsets for o2 in offsets):
            best = float(d)
        else:
            break
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rates", type=float, nargs="+", default=[20.0, 50.0])
    ap.add_argument("--bounds", type=float, nargs="+", default=[1.0, 2.0, 4.0])
    args = ap.parse_args(argv)
    grid = np.array([0.0025, 0.005, 0.01, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4])
    print("| control rate | torque bound (N m) | real torque: held from d (rad) | bang-zero-bang: held from d (rad) |")
    print("|---:|---:|---:|---:|")
    for rate in args.rates:
        for bound in args.bounds:
            real = balance_region(rate, bound, False, grid)
            bang = balance_region(rate, bound, True, grid)
            print(f"| {rate:.0f} Hz | {bound:g} | {real:g} | {bang:g} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
