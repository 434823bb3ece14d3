"""The part every plant environment shares: spaces from the task, seeded starts, the step bookkeeping.

A :class:`PlantEnv` holds a :class:`plants.registry.Task` (the arrays a worker evaluates genomes on) and drives
the compiled plant functions of ``plants/*.py`` one control step at a time; the observation is the task's
(``workers.rollout.observe``), so the agent sees exactly what an evolved controller sees.
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Any, Generic, TypeVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pydantic import BaseModel, ValidationError

from plants import dispatch
from plants.kinds import STATUS_TIMEOUT
from plants.registry import Task, build_task
from protocol.spec_errors import format_errors
from workers.rollout import observe

ActType = TypeVar("ActType")
Model = TypeVar("Model", bound=BaseModel)

_FIRST = np.zeros(1, dtype=np.int64)  # evaluation index 0: one start drawn per reset


def validated(model: type[Model], source: str, **fields: Any) -> Model:
    """``model(**fields)``; a ValueError in one line naming ``source`` and the field when they are refused."""
    try:
        return model(**fields)
    except ValidationError as exc:
        raise ValueError("; ".join(format_errors(exc, source, root=model))) from None


def observation_bounds(obs_spec: np.ndarray, state_low: np.ndarray,
                       state_high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the observation rows ``obs_spec`` over states in [state_low, state_high] (infinite allowed).

    Linear rows are evaluated by :func:`workers.rollout.observe` itself at both ends, so a bound is the very
    value an extreme state gives (no rounding makes a reachable observation fall outside); sin/cos rows are
    [-1, 1]."""
    n = obs_spec.shape[0]
    at_low, at_high = np.empty(n), np.empty(n)
    observe(np.asarray(state_low, dtype=np.float64), obs_spec, at_low)
    observe(np.asarray(state_high, dtype=np.float64), obs_spec, at_high)
    linear = obs_spec[:, 0] == 0.0
    return (np.where(linear, np.minimum(at_low, at_high), -1.0),
            np.where(linear, np.maximum(at_low, at_high), 1.0))


def discrete_index(space: spaces.Discrete, action: Any) -> int:
    """The index of a Discrete action; ValueError when it is not one of the space's."""
    if type(action) is int and space.start <= action < space.start + space.n:  # the common case, cheaply
        return action
    if not space.contains(action):
        raise ValueError(f"action {action!r} is not in {space} (expected an integer 0 .. {int(space.n) - 1})")
    return int(action)


def unit_value(action: Any) -> float:
    """One finite number from a real action, clipped to [-1, 1] (as the thesis clips real outputs, §7.2)."""
    try:
        u = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        u = np.array([np.nan])
    if u.size != 1 or not np.isfinite(u).all():
        raise ValueError(f"action {action!r}: expected one finite number in [-1, 1]")
    return min(max(float(u.reshape(-1)[0]), -1.0), 1.0)


class PlantEnv(gym.Env[np.ndarray, ActType], ABC, Generic[ActType]):
    """One plant of the thesis as a Gymnasium environment.

    Subclasses map an action to the plant's control value (:meth:`_control`) and bound the states observed
    (:meth:`_state_bounds`); the plant module's compiled step and check (through plants/dispatch.py, as in the
    rollout) advance the plant, end the episode (failure or goal) and give each step's reward.
    ``plant`` is the validated plant spec (:mod:`protocol.spec`) and ``task`` the arrays built from it.
    ``truncated`` comes at ``max_steps`` (the task's step limit). ``info["state"]`` is the raw plant state.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, plant: BaseModel, action_space: spaces.Space, render_mode: str | None = None) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r}: these environments do not render")
        self.plant = plant
        self.task: Task = build_task(plant)
        self.max_steps = self.task.max_steps
        self.action_space = action_space
        low, high = observation_bounds(self.task.obs_spec, *self._state_bounds())
        self.observation_space = spaces.Box(low, high, dtype=np.float64)
        self._state = self.task.fixed_start.astype(np.float64)
        self._work = np.zeros((5, self._state.shape[0]))
        self._kernel = dispatch.kernel_for(self.task.plant, self.task.params, self._state.shape[0])
        self._consts = dispatch.consts(self._kernel, self.task.params)
        self._steps = 0

    @property
    def state(self) -> np.ndarray:
        """A copy of the plant state (see the plant module for its layout)."""
        return self._state.copy()

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode: ``options={"state": [...]}`` starts from that plant state; otherwise the task's
        fixed start, or a random start drawn from the thesis's ranges with ``np_random``."""
        super().reset(seed=seed)
        self._state = self._start(options or {})
        self._steps = 0
        return self._observation(), {"state": self._state.copy()}

    def step(self, action: ActType) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        dispatch.step(self._kernel, self._state, 0, self._control(action), self._consts, self.task.params,
                      self._work)
        self._steps += 1
        info: dict[str, Any] = {"state": self._state.copy()}
        reward = 0.0
        if not all(map(math.isfinite, self._state.tolist())):
            info["error"] = "non-finite plant state"
            terminated = True
        else:
            status, reward = dispatch.check(self.task.plant, self._state, 0, self._state.shape[0], self.task.params)
            terminated = status != STATUS_TIMEOUT
        truncated = not terminated and self._steps >= self.max_steps
        return self._observation(), float(reward), terminated, truncated, info

    def _start(self, options: dict[str, Any]) -> np.ndarray:
        unknown = sorted(set(options) - {"state"})
        if unknown:
            raise ValueError(f"reset options: unknown key {unknown[0]!r} (known: 'state')")
        if options.get("state") is None:
            if self.task.random_start:
                return self.task.starts(int(self.np_random.integers(2**63)), 0, _FIRST)[0]
            return self.task.fixed_start.astype(np.float64)
        return self._given_state(options["state"])

    def _given_state(self, given: Any) -> np.ndarray:
        n = self.task.fixed_start.shape[0]
        try:
            state = np.array(given, dtype=np.float64)
        except (TypeError, ValueError):
            state = np.full(1, np.nan)
        if state.shape != (n,) or not np.isfinite(state).all():
            raise ValueError(f"reset options['state']: expected {n} finite numbers, got {given!r}")
        obs = np.empty(self.task.obs_spec.shape[0])
        observe(state, self.task.obs_spec, obs)
        if obs not in self.observation_space:
            raise ValueError(f"reset options['state']: {state.tolist()} lies outside the observation space")
        return state

    def _observation(self) -> np.ndarray:
        obs = np.empty(self.task.obs_spec.shape[0])
        observe(self._state, self.task.obs_spec, obs)
        return obs

    @abstractmethod
    def _state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the plant state an observation can come from (infinite where the task has none)."""

    @abstractmethod
    def _control(self, action: ActType) -> float:
        """The plant's control value (force, torque, push) for ``action``."""
