"""The plants: one module each (plants/interface.py says what a module defines). Adding a plant is its module
and one line of :data:`PLANTS`, then ``python -m plants.codegen`` to regenerate the compiled dispatch.

Also here: the evaluations' random-stream seeds, a pure function of (seed, run, evaluation index) like the start
states (:meth:`plants.task.Task.starts`).
"""
from __future__ import annotations

import functools
from types import ModuleType

import numpy as np
from numba import njit

from plants import acrobot, cartpole, gymnasium_plant, mountain_car, patterns, pendulum, pi
from plants.cartpole import GENERALISATION_STEPS, RANDOM_START_RANGES, WHITLEY_FRACTIONS, whitley_grid
from plants.task import Task

__all__ = ["PLANTS", "Task", "build_task", "compiled_plants", "evaluation_seeds", "plant_module", "plant_specs",
           "GENERALISATION_STEPS", "RANDOM_START_RANGES", "WHITLEY_FRACTIONS", "whitley_grid"]

PLANTS: tuple[ModuleType, ...] = (
    cartpole,
    acrobot,
    mountain_car,
    patterns,
    pi,
    pendulum,
    gymnasium_plant,   # stepped in Python by the workers (workers/gym_rollout.py), no compiled kernels
)


def compiled_plants() -> tuple[ModuleType, ...]:
    """The plants the compiled rollout steps (those with KERNELS), in registry order."""
    return tuple(m for m in PLANTS if hasattr(m, "KERNELS"))


def plant_specs() -> tuple[type, ...]:
    """The ``[plant]`` models, one per plant module (protocol/spec.py makes them one discriminated union)."""
    return tuple(m.Spec for m in PLANTS)


@functools.cache
def _by_spec() -> dict[type, ModuleType]:
    return {m.Spec: m for m in PLANTS}


def plant_module(code: int) -> ModuleType:
    """The module of a plant code; ValueError for an unknown one."""
    for m in PLANTS:
        if m.CODE == code:
            return m
    raise ValueError(f"unknown plant code {code}")


def build_task(spec) -> Task:
    """Task for a validated plant spec (the plant module's ``build_task``)."""
    module = _by_spec().get(type(spec))
    if module is None:
        raise TypeError(f"unknown plant spec {type(spec).__name__}")
    return module.build_task(spec)


def evaluation_seeds(seed: int, run: int, indices: np.ndarray) -> np.ndarray:
    """int64[len(indices)] seeds of the evaluations' own random streams (stochastic gene activation, §3.1.4):
    a pure function of (experiment seed, run, evaluation index), like the start states: the splitmix64 finaliser
    of (a per-run key from SeedSequence([seed, run, 1])) + index, shifted right by one (the coordinator derives
    one per evaluation, so a SeedSequence per row would cost more than dispatching it)."""
    return _splitmix64(_run_key(seed, run), np.asarray(indices, dtype=np.int64))


@njit(cache=True, nogil=True)
def _splitmix64(key: np.uint64, indices: np.ndarray) -> np.ndarray:
    out = np.empty(indices.shape[0], dtype=np.int64)
    for i in range(indices.shape[0]):
        z = key + np.uint64(indices[i]) * np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
        out[i] = np.int64(z >> np.uint64(1))
    return out


@functools.lru_cache(maxsize=4096)
def _run_key(seed: int, run: int) -> np.uint64:
    return np.random.SeedSequence([seed, run, 1]).generate_state(1, np.uint64)[0]
