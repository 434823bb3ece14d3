"""Plant spec -> Task: the arrays a rollout needs, the start states, success and the generalisation test.

Observation scalings follow Tables 4.1-4.4; the action mapping follows the plant's control scheme (bang-bang,
real force §7.2, bang-zero-bang argmax). Start states are a pure function of (seed, run, evaluation index).
"""
from __future__ import annotations

import functools
import math

import numpy as np

from plants import acrobot, cartpole, mountain_car, patterns, pi
from plants.gymnasium_plant import build_gym_task
from plants.kinds import (ACTION_ARGMAX3, ACTION_BANG_BANG, ACTION_PATTERN, ACTION_PI_BITS, ACTION_PI_SERIES,
                         ACTION_REAL, PLANT_ACROBOT, PLANT_CARTPOLE, PLANT_MOUNTAIN_CAR, PLANT_PATTERN, PLANT_PI)
from plants.task import RANDOM_START_RANGES, Task
from protocol.spec import AcrobotSpec, GymnasiumSpec, MountainCarSpec, PatternSpec, PiSpec, PoleSpec


WHITLEY_FRACTIONS = (0.05, 0.275, 0.5, 0.725, 0.95)
GENERALISATION_STEPS = 1000


def evaluation_seeds(seed: int, run: int, indices: np.ndarray) -> np.ndarray:
    """int64[len(indices)] seeds of the evaluations' own random streams (stochastic gene activation, §3.1.4):
    a pure function of (experiment seed, run, evaluation index), like the start states: the splitmix64 finaliser
    of (a per-run key from SeedSequence([seed, run, 1])) + index, vectorised (the coordinator derives one per
    evaluation, so a SeedSequence per row would cost more than dispatching it)."""
    z = _run_key(seed, run) + np.asarray(indices, dtype=np.uint64) * np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(1)).astype(np.int64)


@functools.lru_cache(maxsize=4096)
def _run_key(seed: int, run: int) -> np.uint64:
    return np.random.SeedSequence([seed, run, 1]).generate_state(1, np.uint64)[0]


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


def build_task(spec) -> Task:
    """Task for a validated plant spec (:mod:`protocol.spec`)."""
    if isinstance(spec, PoleSpec):
        return _pole_task(spec)
    if isinstance(spec, AcrobotSpec):
        obs = np.array([[1, 0, 0, 0], [2, 0, 0, 0], [1, 1, 0, 0], [2, 1, 0, 0],
                        [0, 2, 1 / (4 * math.pi), 0], [0, 3, 1 / (9 * math.pi), 0]], dtype=np.float64)
        return Task(PLANT_ACROBOT, acrobot.make_params(), obs, ACTION_ARGMAX3, 6, 3, True, spec.max_steps,
                    np.zeros(4), False)
    if isinstance(spec, MountainCarSpec):
        span = mountain_car.X_MAX - mountain_car.X_MIN
        obs = np.array([[0, 0, 1 / span, -mountain_car.X_MIN / span],
                        [0, 1, 1 / (2 * mountain_car.V_MAX), 0.5]])
        grid = mountain_car.grid_states() if spec.generalisation else None
        return Task(PLANT_MOUNTAIN_CAR, np.zeros(1), obs, ACTION_ARGMAX3, 2, 3, True, spec.max_steps,
                    np.zeros(2), True, grid=grid, grid_steps=spec.max_steps)
    if isinstance(spec, PatternSpec):
        tgt = patterns.target(spec.pattern)
        return Task(PLANT_PATTERN, np.zeros(1), np.zeros((0, 4)), ACTION_PATTERN, 0, tgt.shape[0], False,
                    tgt.shape[1], np.zeros(1), False, target=tgt)
    if isinstance(spec, PiSpec):
        binary = spec.mode == "binary"
        tgt = pi.binary_digits(spec.iterations)[None, :] if binary else np.zeros((0, 0))
        return Task(PLANT_PI, np.zeros(1), np.zeros((0, 4)), ACTION_PI_BITS if binary else ACTION_PI_SERIES, 0, 1,
                    not binary, spec.iterations, np.zeros(1), False, target=tgt)
    if isinstance(spec, GymnasiumSpec):
        return build_gym_task(spec)
    raise TypeError(f"unknown plant spec {type(spec).__name__}")


def _pole_task(spec: PoleSpec) -> Task:
    if spec.name == "single-pole":
        lengths, masses, limit = (spec.pole_length,), (0.1,), 12.0
    else:
        lengths, masses, limit = (1.0, 0.1), (0.1, 0.01), 36.0
    params = cartpole.make_params(lengths, masses, limit)
    idx, scale = cartpole.observation_scales(len(lengths), spec.velocities, limit)
    a, b = (1.0, 0.0) if spec.input_range == "symmetric" else (0.5, 0.5)
    obs = np.stack([np.zeros_like(idx), idx, scale * a, np.full_like(idx, b)], axis=1)
    start = np.zeros(2 + 2 * len(lengths))
    if spec.name == "double-pole":
        start[2] = math.radians(4.0)  # the long pole starts at 4 degrees (§2.1.2)
    mode = ACTION_REAL if spec.output == "real" else ACTION_BANG_BANG
    grid = whitley_grid(len(lengths)) if spec.generalisation else None
    return Task(PLANT_CARTPOLE, params, obs, mode, len(idx), 1, spec.output == "real", spec.steps, start,
                spec.start == "random", grid=grid, grid_steps=GENERALISATION_STEPS)
