"""The compiled rollout loop: reset -> (observe -> controller step -> plant step -> check)*.

Everything here runs under numba: no Python call and no allocation per step. A rollout is described by
plain arrays so that it can be built from a batch received over the bus:

- ``model`` (MODEL_*), ``genome`` float64[G], ``dims`` int64[...] (see each model module);
- ``plant`` (PLANT_*), ``params`` float64[...] (the plant module's parameter vector);
- ``obs_spec`` float64[n_obs, 4]: rows (kind, state index, scale, offset); kind 0 = state*scale+offset,
  1 = sin(state), 2 = cos(state);
- ``action_mode`` (ACTION_*), ``start`` float64[S], ``max_steps``;
- ``target`` float64[n_out, T] for the activation-pattern tasks (empty otherwise).

Returns (fitness, steps, status) with status STATUS_*. A non-finite plant state ends the evaluation with
fitness -inf and STATUS_NAN.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from models import imro, rnn
from models.registry import MODEL_IMRO
from plants import acrobot, cartpole, mountain_car
from plants.kinds import (ACTION_ARGMAX3, ACTION_BANG_BANG, ACTION_PATTERN, ACTION_REAL, PLANT_ACROBOT,
                         PLANT_CARTPOLE, PLANT_MOUNTAIN_CAR, PLANT_PATTERN, STATUS_FAILED, STATUS_GOAL,
                         STATUS_NAN, STATUS_TIMEOUT)

TRACE_EXTRA = 2        # trace row: state, observation, action, reward


@njit(cache=True)
def work_size(model: int, genome: np.ndarray, dims: np.ndarray) -> int:
    if model == MODEL_IMRO:
        return imro.work_size(genome, dims)
    return rnn.work_size(genome, dims)


@njit(cache=True)
def controller_reset(model: int, genome: np.ndarray, dims: np.ndarray, work: np.ndarray) -> None:
    if model == MODEL_IMRO:
        imro.reset(genome, dims, work)
    else:
        rnn.reset(genome, dims, work)


@njit(cache=True)
def controller_step(model: int, genome, dims, work, obs, outputs) -> None:
    if model == MODEL_IMRO:
        imro.step(genome, dims, work, obs, outputs)
    else:
        rnn.step(genome, dims, work, obs, outputs)


@njit(cache=True)
def observe(state: np.ndarray, obs_spec: np.ndarray, obs: np.ndarray) -> None:
    for k in range(obs_spec.shape[0]):
        kind = obs_spec[k, 0]
        v = state[int(obs_spec[k, 1])]
        if kind == 0.0:
            obs[k] = v * obs_spec[k, 2] + obs_spec[k, 3]
        elif kind == 1.0:
            obs[k] = math.sin(v)
        else:
            obs[k] = math.cos(v)


@njit(cache=True)
def action_value(mode: int, outputs: np.ndarray, magnitude: float) -> float:
    if mode == ACTION_BANG_BANG:
        return magnitude if outputs[0] > 0.5 else -magnitude
    if mode == ACTION_REAL:
        r = min(max(outputs[0], 0.0), 1.0)
        return (2.0 * r - 1.0) * magnitude
    best = 0
    for k in range(1, 3):
        if outputs[k] > outputs[best]:
            best = k
    if best == 0:
        return 0.0
    return -magnitude if best == 1 else magnitude


@njit(cache=True)
def _finite(state: np.ndarray) -> bool:
    for v in state:
        if not math.isfinite(v):
            return False
    return True


@njit(cache=True)
def rollout(model, genome, dims, plant, params, obs_spec, action_mode, start, max_steps, target, trace):
    """Run one evaluation; see the module docstring. ``trace`` float64[max_steps, S + n_obs + 2] or empty."""
    state = start.copy()
    dim = state.shape[0]
    n_obs = obs_spec.shape[0]
    obs = np.zeros(n_obs)
    outputs = np.zeros(max(dims[2], 3))
    work = np.zeros(work_size(model, genome, dims))
    controller_reset(model, genome, dims, work)
    scratch = np.zeros((5, max(dim, 1)))
    record = trace.shape[0] >= max_steps and max_steps > 0
    magnitude = params[cartpole.P_FORCE] if plant == PLANT_CARTPOLE else 1.0
    steps = 0
    status = STATUS_TIMEOUT
    matches = 0.0
    for t in range(max_steps):
        observe(state, obs_spec, obs)
        controller_step(model, genome, dims, work, obs, outputs)
        reward = 0.0
        act = 0.0
        if action_mode == ACTION_PATTERN:
            for k in range(target.shape[0]):
                if (outputs[k] > 0.5) == (target[k, t] > 0.5):
                    matches += 1.0
                    reward += 1.0
        else:
            act = action_value(action_mode, outputs, magnitude)
            if plant == PLANT_CARTPOLE:
                cartpole.step(state, params, act, scratch)
            elif plant == PLANT_ACROBOT:
                acrobot.step(state, params, act, scratch)
            else:
                mountain_car.step(state, act)
        steps = t + 1
        if not _finite(state):
            status = STATUS_NAN
        elif plant == PLANT_CARTPOLE:
            if cartpole.failed(state, params):
                status = STATUS_FAILED
                steps = t  # the failing step earns no reward
            else:
                reward = 1.0
        elif plant == PLANT_ACROBOT:
            if acrobot.goal_reached(state):
                status = STATUS_GOAL
            else:
                reward = -1.0
        elif plant == PLANT_MOUNTAIN_CAR:
            if mountain_car.goal_reached(state):
                status = STATUS_GOAL
            else:
                reward = -1.0
        if record:
            for j in range(dim):
                trace[t, j] = state[j]
            for k in range(n_obs):
                trace[t, dim + k] = obs[k]
            trace[t, dim + n_obs] = act
            trace[t, dim + n_obs + 1] = reward
        if status != STATUS_TIMEOUT:
            break
    if status == STATUS_NAN:
        return -np.inf, steps, status
    if plant == PLANT_CARTPOLE:
        return float(steps), steps, status
    if plant == PLANT_PATTERN:
        if matches == target.shape[0] * target.shape[1]:
            status = STATUS_GOAL
        return matches, steps, status
    # reward -1 per step before the goal, 0 on it (§2.1.3, §2.1.4)
    return -float(steps - 1) if status == STATUS_GOAL else -float(steps), steps, status


@njit(cache=True)
def rollout_batch(model, genomes, dims, plant, params, obs_spec, action_mode, starts, max_steps, target):
    """Evaluate every row of ``genomes`` (float64[B, G]) from the matching row of ``starts`` (float64[B, S])."""
    b = genomes.shape[0]
    fitness = np.empty(b)
    steps = np.empty(b, dtype=np.int64)
    status = np.empty(b, dtype=np.int64)
    no_trace = np.zeros((0, 0))
    for i in range(b):
        f, s, st = rollout(model, genomes[i], dims, plant, params, obs_spec, action_mode, starts[i],
                           max_steps, target, no_trace)
        fitness[i] = f
        steps[i] = s
        status[i] = st
    return fitness, steps, status
