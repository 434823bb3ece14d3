"""The compiled rollout loop: reset -> (observe -> controller step -> plant step -> check)*.

Everything here runs under numba: no Python call and no allocation per step. A rollout is described by
plain arrays so that it can be built from a batch received over the bus:

- ``model`` (MODEL_*), ``genome`` float64[G], ``dims`` int64[...] (see each model module);
- ``plant`` (PLANT_*), ``params`` float64[...] (the plant module's parameter vector); the plant's step,
  check and fitness are its module's (plants/interface.py), reached through plants/dispatch.py;
- ``obs_spec`` float64[n_obs, 4]: rows (kind, state index, scale, offset); kind 0 = state*scale+offset,
  1 = sin(state), 2 = cos(state);
- ``action_mode`` (ACTION_*), ``start`` float64[S], ``max_steps``;
- ``target`` float64[n_out, T] for the activation-pattern tasks (empty otherwise).

Returns (fitness, steps, status) with status STATUS_*. A non-finite plant state ends the evaluation with
fitness -inf and STATUS_NAN (before the plant's check is asked); a failing step (STATUS_FAILED) is not counted.

Speed (see benchmarks/throughput.py), with every result the same bits as the plain loops:

- a batch allocates its buffers once and every per-step function is compiled with ``_nrt=False`` and
  ``error_model="numpy"`` (no raise path; no division here can be by zero for valid parameters): no reference
  counting, whose atomic updates numba otherwise leaves around calls and array views and which also stall the
  out-of-order overlap of the serial RK4 chain;
- the plant constants and the observation rows are decoded once per batch; the plant's kernel is a
  predictable branch; a sin row followed by the cos row of the same state value is one sincos (glibc's sincos
  gives the bits of sin and cos);
- the 1- and 2-pole cart and the acrobot step through register kernels (plants/cartpole.py,
  plants/acrobot.py); IMRO runs a per-genome plan built at reset (models/imro.py) and the RNN column-wise
  weights (models/rnn.py).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from models import fgrn, imro, imro_landscape, rnn
from models.registry import MODEL_FGRN, MODEL_IMRO, MODEL_IMRO_LANDSCAPE
from plants import dispatch, pi
from plants.kinds import (
    ACTION_BANG_BANG,
    ACTION_PATTERN,
    ACTION_PI_BITS,
    ACTION_PI_SERIES,
    ACTION_REAL,
    STATUS_FAILED,
    STATUS_NAN,
    STATUS_TIMEOUT,
)

TRACE_EXTRA = 2        # trace row: state, observation, action, reward

# observation row kinds (internal)
_O_LINEAR = 0
_O_SIN = 1
_O_COS = 2
_O_SINCOS = 3          # a sin row followed by the cos row of the same state value: one sincos evaluation


@njit(cache=True)
def work_size(model: int, genome: np.ndarray, dims: np.ndarray) -> int:
    if model == MODEL_IMRO:
        return imro.work_size(genome, dims)
    if model == MODEL_FGRN:
        return fgrn._bound(genome, 0, dims)
    if model == MODEL_IMRO_LANDSCAPE:
        return imro_landscape._bound(genome, 0, dims)
    return rnn.work_size(genome, dims)


@njit(cache=True)
def controller_reset(model: int, genome: np.ndarray, dims: np.ndarray, work: np.ndarray, seed: int = 0) -> None:
    if model == MODEL_IMRO:
        imro.reset(genome, dims, work)
    elif model == MODEL_FGRN:
        fgrn._reset(genome, 0, dims, work, 0, seed)
    elif model == MODEL_IMRO_LANDSCAPE:
        imro_landscape._reset(genome, 0, dims, work, 0)
    else:
        rnn.reset(genome, dims, work)


@njit(cache=True)
def controller_step(model: int, genome, dims, work, obs, outputs) -> None:
    if model == MODEL_IMRO:
        imro.step(genome, dims, work, obs, outputs)
    elif model == MODEL_FGRN:
        fgrn._step(genome, 0, dims, work, 0, obs, 0, outputs, 0)
    elif model == MODEL_IMRO_LANDSCAPE:
        imro_landscape._step(genome, 0, dims, work, 0, obs, 0, outputs, 0)
    else:
        rnn.step(genome, dims, work, obs, outputs)


@njit(cache=True)
def output_size(model: int, dims: np.ndarray) -> int:
    """Length of the outputs buffer: the task's outputs (at least 3, for argmax), and for the FGRN every
    behavioural gene it may grow (the pi series reads them all)."""
    n = max(dims[2], 3)
    if model == MODEL_FGRN:
        n = max(n, dims[fgrn.D_MAX])
    return n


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


@njit(cache=True, error_model="numpy", _nrt=False)
def _action(mode: int, outputs: np.ndarray, u0: int, magnitude: float) -> float:
    if mode == ACTION_BANG_BANG:
        return magnitude if outputs[u0] > 0.5 else -magnitude
    if mode == ACTION_REAL:
        r = min(max(outputs[u0], 0.0), 1.0)
        return (2.0 * r - 1.0) * magnitude
    # ACTION_ARGMAX3: outputs (zero, minus, plus), the highest wins, ties to the first (§6.3.4)
    best = 0
    for k in range(1, 3):
        if outputs[u0 + k] > outputs[u0 + best]:
            best = k
    if best == 0:
        return 0.0
    return -magnitude if best == 1 else magnitude


# ---- set-up shared by a batch -------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy", _nrt=False)
def _work_bound(model: int, genomes: np.ndarray, g0: int, dims: np.ndarray) -> int:
    """A controller block size enough for the genome at ``genomes[g0:]``."""
    if model == MODEL_IMRO:
        return imro._bound(genomes, g0, dims)
    if model == MODEL_FGRN:
        return fgrn._bound(genomes, g0, dims)
    if model == MODEL_IMRO_LANDSCAPE:
        return imro_landscape._bound(genomes, g0, dims)
    return rnn.work_size(genomes, dims)


@njit(cache=True)
def _obs_rows(obs_spec: np.ndarray):
    """Row kinds (with sin/cos pairs of the same state value fused) and state indices as integers."""
    n = obs_spec.shape[0]
    kind = np.empty(n, dtype=np.int64)
    idx = np.empty(n, dtype=np.int64)
    for k in range(n):
        f = obs_spec[k, 0]
        kind[k] = _O_LINEAR if f == 0.0 else (_O_SIN if f == 1.0 else _O_COS)
        idx[k] = int(obs_spec[k, 1])
    for k in range(n - 1):
        if kind[k] == _O_SIN and kind[k + 1] == _O_COS and idx[k] == idx[k + 1]:
            kind[k] = _O_SINCOS
    return kind, idx


@njit(cache=True, error_model="numpy", _nrt=False)
def _observe(state, s0, obs_spec, okind, oidx, obs, o0) -> None:
    n = obs_spec.shape[0]
    k = 0
    while k < n:
        kd = okind[k]
        v = state[s0 + oidx[k]]
        if kd == _O_LINEAR:
            obs[o0 + k] = v * obs_spec[k, 2] + obs_spec[k, 3]
        elif kd == _O_SINCOS:
            obs[o0 + k] = math.sin(v)
            k += 1
            obs[o0 + k] = math.cos(v)
        elif kd == _O_SIN:
            obs[o0 + k] = math.sin(v)
        else:
            obs[o0 + k] = math.cos(v)
        k += 1


# ---- one rollout --------------------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy", _nrt=False)
def _episode(model, genomes, g0, dims, plant, kernel, params, c, obs_spec, okind, oidx, action_mode, magnitude,
             starts, s0, dim, max_steps, target, trace, record, state, obs, outputs, work, scratch, seed, table, slots,
             t0):
    """One rollout of the genome at ``genomes[g0:]`` from the start state ``starts[s0:s0 + dim]``, in the given
    buffers, with the evaluation's random stream ``seed`` (stochastic models); a trace is written when
    ``record``. FGRN bitmaps come from the batch's ``table`` (rows ``slots[t0:]``; empty slots: built here)."""
    n_obs = obs_spec.shape[0]
    for j in range(dim):
        state[j] = starts[s0 + j]
    if model == MODEL_IMRO:
        imro._reset(genomes, g0, dims, work, 0)
    elif model == MODEL_FGRN:
        fgrn._reset_from(genomes, g0, dims, work, 0, seed, table, slots, t0)
    elif model == MODEL_IMRO_LANDSCAPE:
        imro_landscape._reset(genomes, g0, dims, work, 0)
    else:
        rnn._reset(genomes, g0, dims, work, 0)
    steps = 0
    status = STATUS_TIMEOUT
    matches = 0.0
    ret = 0.0
    acc = (0.0, 0.0, 1.0, 0.0)  # the pi series: (p, product of scaling factors) in double-double
    for t in range(max_steps):
        _observe(state, 0, obs_spec, okind, oidx, obs, 0)
        if model == MODEL_IMRO:
            imro._step(genomes, g0, dims, work, 0, obs, 0, outputs, 0)
        elif model == MODEL_FGRN:
            fgrn._step(genomes, g0, dims, work, 0, obs, 0, outputs, 0)
        elif model == MODEL_IMRO_LANDSCAPE:
            imro_landscape._step(genomes, g0, dims, work, 0, obs, 0, outputs, 0)
        else:
            rnn._step(genomes, g0, dims, work, 0, obs, 0, outputs, 0)
        reward = 0.0
        act = 0.0
        if action_mode == ACTION_PATTERN:
            for k in range(target.shape[0]):
                if (outputs[k] > 0.5) == (target[k, t] > 0.5):
                    matches += 1.0
                    reward += 1.0
        elif action_mode == ACTION_PI_BITS:
            if (outputs[0] > 0.5) == (target[0, t] > 0.5):
                matches += 1.0
                reward = 1.0
            else:
                steps = t + 1
                status = STATUS_FAILED
                break
        elif action_mode == ACTION_PI_SERIES:
            n_beh = fgrn.behavioural_count(work, 0) if model == MODEL_FGRN else dims[2]
            acc = pi.series_term(acc, outputs, 0, n_beh)
        else:
            act = _action(action_mode, outputs, 0, magnitude)
            dispatch.step(kernel, state, 0, act, c, params, scratch)
        steps = t + 1
        status = STATUS_TIMEOUT
        for j in range(dim):
            if not math.isfinite(state[j]):
                status = STATUS_NAN
        if status != STATUS_NAN:
            status, r = dispatch.check(plant, state, 0, dim, params)
            reward += r
            if status == STATUS_FAILED:
                steps = t  # the failing step earns no reward
        ret += reward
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
    if action_mode == ACTION_PI_SERIES:
        return pi.series_fitness(acc[0], acc[1]), steps, status
    f, status = dispatch.fitness(plant, status, steps, matches, ret, target, state, 0, dim, params)
    return f, steps, status


@njit(cache=True)
def rollout(model, genome, dims, plant, params, obs_spec, action_mode, start, max_steps, target, trace, seed=0):
    """Run one evaluation; see the module docstring. ``trace`` float64[max_steps, S + n_obs + 2] or empty."""
    g = np.ascontiguousarray(genome)
    dim = start.shape[0]
    state = np.zeros(max(dim, 1))
    n_obs = obs_spec.shape[0]
    obs = np.zeros(n_obs)
    outputs = np.zeros(output_size(model, dims))
    work = np.zeros(work_size(model, g, dims))
    scratch = np.zeros((5, max(dim, 1)))
    record = trace.shape[0] >= max_steps and max_steps > 0
    magnitude = dispatch.action_scale(plant, params)
    kernel = dispatch.kernel_for(plant, params, dim)
    c = dispatch.consts(kernel, params)
    okind, oidx = _obs_rows(obs_spec)
    return _episode(model, g, 0, dims, plant, kernel, params, c, obs_spec, okind, oidx, action_mode, magnitude,
                    start, 0, dim, max_steps, target, trace, record, state, obs, outputs, work, scratch, seed,
                    np.zeros(0), np.zeros(0, dtype=np.int64), 0)


@njit(cache=True)
def rollout_batch(model, genomes, dims, plant, params, obs_spec, action_mode, starts, max_steps, target, seeds):
    """Evaluate every row of ``genomes`` (float64[B, G]) from the matching row of ``starts`` (float64[B, S]),
    each with its own random stream ``seeds`` (int64[B] >= 0; only stochastic models draw from it)."""
    b = genomes.shape[0]
    fitness = np.empty(b)
    steps = np.empty(b, dtype=np.int64)
    status = np.empty(b, dtype=np.int64)
    g_flat = np.ascontiguousarray(genomes).reshape(-1)
    s_flat = np.ascontiguousarray(starts).reshape(-1)
    n_g = genomes.shape[1]
    dim = starts.shape[1]
    ws = 1
    for i in range(b):
        ws = max(ws, _work_bound(model, g_flat, i * n_g, dims))
    state = np.zeros(max(dim, 1))
    obs = np.zeros(max(obs_spec.shape[0], 1))
    outputs = np.zeros(output_size(model, dims))
    work = np.zeros(ws)
    scratch = np.zeros((5, max(dim, 1)))
    no_trace = np.zeros((0, 0))
    magnitude = dispatch.action_scale(plant, params)
    kernel = dispatch.kernel_for(plant, params, dim)
    c = dispatch.consts(kernel, params)
    okind, oidx = _obs_rows(obs_spec)
    table = np.zeros(0)
    slots = np.zeros(0, dtype=np.int64)
    per_genome = 0
    if model == MODEL_FGRN:
        table, slots = fgrn.protein_table(g_flat, b, n_g, dims)
        per_genome = 2 * dims[fgrn.D_MAX]
    for i in range(b):
        f, s, st = _episode(model, g_flat, i * n_g, dims, plant, kernel, params, c, obs_spec, okind, oidx,
                            action_mode, magnitude, s_flat, i * dim, dim, max_steps, target, no_trace, False, state,
                            obs, outputs, work, scratch, seeds[i], table, slots, i * per_genome)
        fitness[i] = f
        steps[i] = s
        status[i] = st
    return fitness, steps, status
