"""Pendulum swing-up: Gymnasium's Pendulum-v1, compiled (the worked example of docs/plants.md).

Not a thesis task: the classic-control pendulum with the constants and equations of Gymnasium's Pendulum-v1
(g = 10 m/s^2, m = 1 kg, l = 1 m, dt = 0.05 s, |theta'| <= 8 rad/s, |u| <= 2 N m), theta = 0 upright:

    theta'_{t+1} = clip(theta'_t + (3 g / (2 l) sin theta_t + 3 / (m l^2) u_t) dt, -8, 8)
    theta_{t+1}  = theta_t + theta'_{t+1} dt                        (semi-implicit Euler, one step per 0.05 s)
    reward_t     = -(norm(theta_t)^2 + 0.1 theta'_t^2 + 0.001 u_t^2),  norm(a) = ((a + pi) mod 2 pi) - pi

The reward is the cost of the transition, so of the state *before* the step: the step stores it in the state's
third slot. State (float64[3]): [theta (rad), theta' (rad/s), the last step's cost].

Start: hanging at rest (theta = pi, theta' = 0: the swing-up), or ``start = "random"``: Pendulum-v1's reset,
theta uniform in [-pi, pi], theta' in [-1, 1]. An episode is 200 steps (Pendulum-v1's time limit); nothing ends
it early. Fitness = the return (sum of rewards, <= 0); solved at ``success_return`` or above.
Observation: [sin theta, cos theta, theta'/8] in [-1, 1]. Action: one real output in [0, 1] -> [-2, 2] N m
(§7.2's mapping), or the argmax of three outputs -> [0, -2, +2] N m.
"""
from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numba import njit
from pydantic import Field

from plants.interface import Rules, full_length, one_kernel, pad
from plants.kinds import ACTION_ARGMAX3, ACTION_REAL, PLANT_PENDULUM, STATUS_TIMEOUT
from plants.spec_base import FrozenSpec
from plants.task import Task

CODE = PLANT_PENDULUM
NAME = "pendulum"

GRAVITY = 10.0        # m/s^2 (Pendulum-v1's default g)
MASS = 1.0            # kg
LENGTH = 1.0          # m
DT = 0.05             # s
MAX_SPEED = 8.0       # rad/s
MAX_TORQUE = 2.0      # N m
EPISODE_STEPS = 200   # Pendulum-v1's TimeLimit
# Success: a return a controller reaches only by swinging up soon and then holding the pendulum upright. An
# energy-pumping swing-up (u = +-2 along theta') handing over to linear feedback near the top scores -372 from the
# hanging start and stays up; hanging still scores -200 pi^2 = -1,974 (tests/test_pendulum.py).
SUCCESS_RETURN = -400.0

P_G, P_M, P_L, P_DT, P_MAX_SPEED, P_MAX_TORQUE, P_SUCCESS = range(7)


class PendulumSpec(FrozenSpec):
    """Pendulum swing-up (Gymnasium's Pendulum-v1 dynamics and reward, compiled)."""

    name: Literal["pendulum"]
    start: Literal["down", "random"] = Field(
        "down", description="down: hanging at rest; random: theta in [-pi, pi], theta' in [-1, 1] (Pendulum-v1)")
    output: Literal["real", "argmax"] = Field("real", description="one real torque output, or argmax of three")
    max_steps: int = Field(EPISODE_STEPS, gt=0, description="steps per episode (Pendulum-v1: 200)")
    success_return: float = Field(SUCCESS_RETURN, le=0, allow_inf_nan=False,
                                  description="an episode return at or above it solves the run")


def make_params(success_return: float = SUCCESS_RETURN) -> np.ndarray:
    return np.array([GRAVITY, MASS, LENGTH, DT, MAX_SPEED, MAX_TORQUE, success_return])


@njit(cache=True, error_model="numpy", _nrt=False)
def angle_normalize(a: float) -> float:
    """The angle in [-pi, pi) (Python's float modulo, as Pendulum-v1's NumPy one)."""
    return ((a + math.pi) % (2.0 * math.pi)) - math.pi


# ---- the plant interface (plants/interface.py) --------------------------------------------------------------
@njit(cache=True, error_model="numpy", _nrt=False)
def _consts(params: np.ndarray):
    g, m, length, dt = params[P_G], params[P_M], params[P_L], params[P_DT]
    return pad((3.0 * g / (2.0 * length), 3.0 / (m * length ** 2), dt, params[P_MAX_SPEED], params[P_MAX_TORQUE]))


@njit(cache=True, error_model="numpy", _nrt=False)
def _step(state, s0, act, c, params, scratch) -> None:
    """One 0.05 s step; the transition's cost goes to ``state[s0 + 2]``."""
    th = state[s0]
    thdot = state[s0 + 1]
    u = min(max(act, -c[4]), c[4])
    a = angle_normalize(th)
    state[s0 + 2] = a ** 2 + 0.1 * thdot ** 2 + 0.001 * (u ** 2)
    thdot = min(max(thdot + (c[0] * math.sin(th) + c[1] * u) * c[2], -c[3]), c[3])
    state[s0] = th + thdot * c[2]
    state[s0 + 1] = thdot


KERNELS = ((_consts, _step),)
kernel_for = one_kernel


@njit(cache=True, error_model="numpy", _nrt=False)
def check(state: np.ndarray, s0: int, dim: int, params: np.ndarray):
    """Nothing ends an episode early; the reward is minus the step's cost."""
    return STATUS_TIMEOUT, -state[s0 + 2]


@njit(cache=True, error_model="numpy", _nrt=False)
def fitness(status: int, steps: int, matches: float, ret: float, target: np.ndarray):
    """The episode's return."""
    return ret, status


@njit(cache=True, error_model="numpy", _nrt=False)
def action_scale(params: np.ndarray) -> float:
    """The torque bound (N m)."""
    return params[P_MAX_TORQUE]


def step(state: np.ndarray, torque: float) -> float:
    """Advance ``state`` (float64[3]) in place by one step; returns the step's reward."""
    params = make_params()
    _step(state, 0, float(torque), _consts(params), params, np.zeros((5, 3)))
    return float(-state[2])


def build_task(spec: PendulumSpec) -> Task:
    """Inputs [sin theta, cos theta, theta'/8]; a real torque output (or argmax of three); 200 steps."""
    obs = np.array([[1, 0, 0, 0], [2, 0, 0, 0], [0, 1, 1.0 / MAX_SPEED, 0]], dtype=np.float64)
    real = spec.output == "real"
    start = np.array([math.pi, 0.0, 0.0])
    return Task(CODE, make_params(spec.success_return), obs, ACTION_REAL if real else ACTION_ARGMAX3, 3,
                1 if real else 3, True, spec.max_steps, start, spec.start == "random", rules=RULES)


def draw_start(task: Task, rng: np.random.Generator) -> np.ndarray:
    """Pendulum-v1's reset: theta then theta', uniform over [-pi, pi] and [-1, 1]."""
    return np.array([rng.uniform(-math.pi, math.pi), rng.uniform(-1.0, 1.0), 0.0])


def solved(task: Task, fitness: np.ndarray) -> np.ndarray:
    """A return at or above the spec's ``success_return``."""
    return fitness >= task.params[P_SUCCESS]


RULES = Rules(draw_start, solved, full_length)

Spec = PendulumSpec   # the [plant] model of this module (plants/interface.py)
