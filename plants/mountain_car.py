"""Mountain car (thesis §2.1.4, §7.4; Sutton & Barto 1998).

    v_{t+1} = bound_v[v_t + 0.001 a_t - 0.0025 cos(3 x_t)]
    x_{t+1} = bound_x[x_t + v_{t+1}]

a in {+1, -1, 0}; x in [-1.2, 0.5], v in [-0.07, 0.07]; on reaching the left bound the velocity is reset to 0.
§2.1.4 prints "+ 0.0025 cos 3x": a sign slip, the cited source (and its Figure 2.6 hill) has the minus sign.

State (float64[2]): [x, v]. Start: uniform over the full ranges (each evaluation its own draw).
Observation: [(x + 1.2) / 1.7, (v + 0.07) / 0.14], both in [0, 1].
Goal: x >= 0.5. Reward -1 per step before the goal, 0 on it; at most 1,000 steps.
Actions: bang-zero-bang, argmax of three outputs mapped to [0, -1, +1] (as the acrobot).
Generalisation grid (§7.4): 10 x 10 start states at 0.05, 0.15, ..., 0.95 of each normalised range.
"""
from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numba import njit
from pydantic import Field

from plants.interface import (
    Rules,
    goal_fitness,
    goal_grid_solved,
    goal_solved,
    goal_steps,
    one_kernel,
    padded_no_consts,
    unit_scale,
)
from plants.kinds import ACTION_ARGMAX3, PLANT_MOUNTAIN_CAR, STATUS_GOAL, STATUS_TIMEOUT
from plants.spec_base import FrozenSpec
from plants.task import Task

CODE = PLANT_MOUNTAIN_CAR
NAME = "mountain car"

X_MIN, X_MAX = -1.2, 0.5
V_MAX = 0.07
MAX_STEPS = 1000


class MountainCarSpec(FrozenSpec):
    """Mountain car (§2.1.4) from a random start; optional 10 x 10 generalisation grid (§7.4)."""

    name: Literal["mountain-car"]
    max_steps: int = Field(MAX_STEPS, gt=0)
    generalisation: bool = False


@njit(cache=True)
def step(state: np.ndarray, action: float) -> None:
    """Advance ``state`` in place by one step."""
    step_at(state, 0, action)


@njit(cache=True, error_model="numpy", _nrt=False)
def step_at(state: np.ndarray, s0: int, action: float) -> None:
    """:func:`step` on ``state[s0:s0 + 2]`` (no array view in the compiled rollout)."""
    x = state[s0]
    v = state[s0 + 1] + 0.001 * action - 0.0025 * math.cos(3.0 * x)
    v = min(max(v, -V_MAX), V_MAX)
    x = x + v
    if x <= X_MIN:
        x = X_MIN
        v = 0.0
    elif x > X_MAX:
        x = X_MAX
    state[s0] = x
    state[s0 + 1] = v


# ---- the plant interface (plants/interface.py) --------------------------------------------------------------
@njit(cache=True, error_model="numpy", _nrt=False)
def _step(state, s0, act, c, params, scratch) -> None:
    step_at(state, s0, act)


KERNELS = ((padded_no_consts, _step),)
kernel_for = one_kernel
fitness = goal_fitness
action_scale = unit_scale


@njit(cache=True, error_model="numpy", _nrt=False)
def check(state: np.ndarray, s0: int, dim: int, params: np.ndarray):
    """Goal: x >= 0.5; -1 for every step before it."""
    if state[s0] >= X_MAX:
        return STATUS_GOAL, 0.0
    return STATUS_TIMEOUT, -1.0


def goal_reached(state: np.ndarray) -> bool:
    return check(state, 0, 2, np.zeros(1))[0] == STATUS_GOAL


def build_task(spec: MountainCarSpec) -> Task:
    """Inputs [(x + 1.2) / 1.7, (v + 0.07) / 0.14]; three outputs, argmax -> [0, -1, +1]; random starts."""
    span = X_MAX - X_MIN
    obs = np.array([[0, 0, 1 / span, -X_MIN / span], [0, 1, 1 / (2 * V_MAX), 0.5]])
    grid = grid_states() if spec.generalisation else None
    return Task(CODE, np.zeros(1), obs, ACTION_ARGMAX3, 2, 3, True, spec.max_steps, np.zeros(2), True, grid=grid,
                grid_steps=spec.max_steps, rules=RULES)


def draw_start(task: Task, rng: np.random.Generator) -> np.ndarray:
    """x then v, uniform over their full ranges."""
    return np.array([rng.uniform(X_MIN, X_MAX), rng.uniform(-V_MAX, V_MAX)])


RULES = Rules(draw_start, goal_solved, goal_steps, goal_grid_solved)


def grid_states(n: int = 10) -> np.ndarray:
    """The §7.4 generalisation start states, float64[n*n, 2], position-major."""
    fr = 0.05 + 0.9 * np.arange(n) / (n - 1)
    xs = X_MIN + fr * (X_MAX - X_MIN)
    vs = -V_MAX + fr * 2 * V_MAX
    return np.array([[x, v] for x in xs for v in vs])

Spec = MountainCarSpec   # the [plant] model of this module (plants/interface.py)
