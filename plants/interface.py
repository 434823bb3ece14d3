"""What a plant module defines, and the helpers it shares (docs/plants.md walks through adding one).

A plant module owns its whole definition, the way a Gymnasium environment does:

- ``CODE``: its integer code on the wire (plants.kinds), and ``NAME`` for messages;
- ``Spec``: the pydantic model of its ``[plant]`` table (``name`` is the discriminator);
- ``build_task(spec) -> Task``: parameters, observation rows, action mode, start state, step limit, grid;
- ``RULES``: :class:`Rules`, the Python side of start states and success;
- compiled (numba ``njit(cache=True, error_model="numpy", _nrt=False)``), reached by the rollout through the
  generated dispatch of plants/dispatch.py:
  - ``KERNELS``: ``((consts, step), ...)``, one pair per integration kernel; ``consts(params)`` returns a
    tuple of floats (decoded once per batch; at most :data:`CONSTS_WIDTH`), ``step(state, s0, act, c, params,
    scratch)`` advances ``state[s0:s0 + dim]`` in place by one control step (``c`` the padded consts,
    ``scratch`` float64[5, dim]);
  - ``kernel_for(params, dim) -> int``: which of ``KERNELS`` a task uses;
  - ``check(state, s0, dim, params) -> (status, reward)``: after a step whose state is finite: STATUS_FAILED
    (the step earns no reward), STATUS_GOAL, or STATUS_TIMEOUT (go on), and the step's reward;
  - ``fitness(status, steps, matches, ret, target[, state, s0, dim, params]) -> (fitness, status)``: the
    evaluation's fitness from its final status, steps taken, pattern matches, return (sum of rewards) and target,
    and (when it takes nine arguments) its final state ``state[s0:s0 + dim]`` and the parameters;
  - ``action_scale(params) -> float``: the magnitude actions are scaled to (force, torque).

The rollout itself (workers/rollout.py) handles what is common: a non-finite state ends the evaluation with
fitness -inf (STATUS_NAN) before ``check`` is asked; observations; the controller; the action mapping.
"""
from __future__ import annotations

import numpy as np
from numba import njit
from numba.extending import overload

from plants.kinds import STATUS_GOAL, STATUS_TIMEOUT
from plants.task import Rules, Task

__all__ = ["CONSTS_WIDTH", "Rules", "Task", "pad", "no_consts", "padded_no_consts", "no_step", "one_kernel",
           "unit_scale", "never_ends", "match_fitness", "fixed_start", "full_length", "goal_fitness", "goal_solved",
           "goal_steps", "goal_grid_solved"]

CONSTS_WIDTH = 24   # every kernel's consts tuple is padded to this many floats, so that the dispatch's types agree


def pad(consts: tuple) -> tuple:
    """``consts`` followed by zeros up to :data:`CONSTS_WIDTH` floats (compiled: :func:`_pad`)."""
    return tuple(consts) + (0.0,) * (CONSTS_WIDTH - len(consts))


@overload(pad, jit_options={"cache": True})
def _pad(consts):
    zeros = (0.0,) * (CONSTS_WIDTH - len(consts))

    def impl(consts):
        return consts + zeros
    return impl


@njit(cache=True, error_model="numpy", _nrt=False)
def no_consts(params: np.ndarray):
    """The consts of a kernel that needs none."""
    return (0.0,)


@njit(cache=True, error_model="numpy", _nrt=False)
def padded_no_consts(params: np.ndarray):
    """``consts`` of a kernel that needs none, padded."""
    return pad(no_consts(params))


@njit(cache=True, error_model="numpy", _nrt=False)
def no_step(state: np.ndarray, s0: int, act: float, c, params: np.ndarray, scratch: np.ndarray) -> None:
    """The step of a task without dynamics (the developmental tasks: the controller's outputs are the result)."""


@njit(cache=True, error_model="numpy", _nrt=False)
def one_kernel(params: np.ndarray, dim: int) -> int:
    """``kernel_for`` of a plant with a single kernel."""
    return 0


@njit(cache=True, error_model="numpy", _nrt=False)
def unit_scale(params: np.ndarray) -> float:
    """``action_scale`` of a plant whose actions are -1, 0, +1 (acrobot torque, mountain car push)."""
    return 1.0


@njit(cache=True, error_model="numpy", _nrt=False)
def never_ends(state: np.ndarray, s0: int, dim: int, params: np.ndarray):
    """``check`` of a developmental task: nothing ends it early, the rollout counts the step's matches."""
    return STATUS_TIMEOUT, 0.0


@njit(cache=True, error_model="numpy", _nrt=False)
def match_fitness(status: int, steps: int, matches: float, ret: float, target: np.ndarray):
    """``fitness`` of a developmental task: the matching activations or bits; the goal when all match."""
    if matches == target.shape[0] * target.shape[1]:
        status = STATUS_GOAL
    return matches, status


def fixed_start(task: Task, rng: np.random.Generator) -> np.ndarray:
    """``draw_start`` of a plant that always starts from the task's fixed state."""
    return task.fixed_start.copy()


def full_length(task: Task, fitness: np.ndarray) -> np.ndarray:
    """``steps_of`` of a task that always runs ``max_steps`` (the developmental tasks)."""
    return np.full(np.shape(fitness), task.max_steps, dtype=np.int64)


# ---- goal tasks (acrobot, mountain car): reward -1 per step before the goal, 0 on it (§2.1.3, §2.1.4) -------
@njit(cache=True, error_model="numpy", _nrt=False)
def goal_fitness(status: int, steps: int, matches: float, ret: float, target: np.ndarray):
    """-(k - 1) for a goal reached at step k, -steps when never reached."""
    return (-float(steps - 1) if status == STATUS_GOAL else -float(steps)), status


def goal_solved(task: Task, fitness: np.ndarray) -> np.ndarray:
    """Goal reached: fitness -(k - 1) for a goal at step k, -max_steps when never reached."""
    fitness = np.asarray(fitness, dtype=np.float64)
    return np.isfinite(fitness) & (fitness > -task.max_steps)


def goal_steps(task: Task, fitness: np.ndarray) -> np.ndarray:
    """The trajectory length: k for a goal at step k, max_steps otherwise."""
    fitness = np.asarray(fitness, dtype=np.float64)
    return np.where(goal_solved(task, fitness), 1 - np.where(np.isfinite(fitness), fitness, 0),
                    task.max_steps).astype(np.int64)


def goal_grid_solved(task: Task, steps: np.ndarray, status: np.ndarray) -> np.ndarray:
    """A grid state is solved when the goal is reached within the grid's steps."""
    return np.asarray(status) == STATUS_GOAL
