"""Any Gymnasium environment as a plant: the spec -> environment adapter and the observation / action mappings.

The environment is stepped in Python (:mod:`workers.gym_rollout`); the controller is the compiled one. What the
compiled rollout calls a start state is here the evaluation's reset seeds (one per episode, exact in float64),
drawn like the built-in plants' start states from ``SeedSequence([seed, run, evaluation index])`` (``start =
"random"``: every evaluation new episodes) or, with ``start = "fixed"``, from the run alone (every evaluation of
a run the same episodes: the same genome scores the same, so ALPS keeps elites and re-uses known fitness).

Observations: flattened, each dimension mapped affinely from its range onto the models' input range ([-1, 1]
as the thesis's pole and acrobot inputs, or [0, 1]); the range is ``[-s, s]`` for a spec ``obs_scale`` entry
``s > 0``, else the observation space's bounds (bounds beyond +-1e30 count as infinite). Actions: Discrete(n)
-> n real output genes, the highest wins (ties to the first, as §6.3.4), or for n = 2 the thesis's single
bang-bang gene (output > 0.5 -> action 1); Box -> one real output per dimension, [0, 1] onto [low, high].

The environment is the one the spec's validation made and kept (:mod:`plants.gymnasium_env`: one instance
per process and (id, kwargs, step limit)).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from plants.kinds import STATUS_ENV_ERROR
from plants.task import Task
from plants import gymnasium_env
from plants.gymnasium_env import action_space, environment, observation_range
from plants.spec_base import FrozenSpec

__all__ = ["PLANT_GYMNASIUM", "GymnasiumSpec",
           "GYM_ARGMAX", "GYM_BANG_BANG", "GYM_BOX", "STATUS_ENV_ERROR", "ActionLayout",
           "GymTask", "build_gym_task", "observation_rows", "action_layout"]

# beside the codes of plants.kinds: a plant stepped in Python, never by the compiled rollout
PLANT_GYMNASIUM = 100
GYM_ARGMAX = 100       # Discrete(n): argmax of n real outputs -> start + k
GYM_BANG_BANG = 101    # Discrete(2): one boolean output, > 0.5 -> start + 1
GYM_BOX = 102          # Box: real outputs clipped to [0, 1] -> [low, high]

_FIXED_KEY = 2**63     # SeedSequence word of the per-run ("fixed") reset seeds: no evaluation index equals it
CODE = PLANT_GYMNASIUM
NAME = "gymnasium"


class GymnasiumSpec(FrozenSpec):
    """Any Gymnasium environment (plants/gymnasium_plant.py): fitness = the mean return of ``episodes`` episodes.
    Validating makes the environment once per process (plants/gymnasium_env.py): an unknown id, a missing
    package or an unmappable space is refused here."""

    name: Literal["gymnasium"]
    id: str = Field(min_length=1, description="registered id (CartPole-v1), module:Env-v0 or module:Class")
    kwargs: dict[str, Any] = Field(default_factory=dict, description="keyword arguments of gymnasium.make")
    episodes: int = Field(1, ge=1, le=1000, description="episodes per evaluation; fitness is their mean return")
    success_return: float | None = Field(None, allow_inf_nan=False,
                                         description="mean return that counts as solved (default: the "
                                                     "environment's reward_threshold; none: never solved)")
    max_episode_steps: int | None = Field(None, gt=0, description="episode step limit (default: the env's)")
    start: Literal["random", "fixed"] = Field(
        "random", description="random: each evaluation new reset seeds (as §7.3's random starts); fixed: the same "
                              "reset seeds for every evaluation of a run (the same genome scores the same)")
    obs_scale: list[Annotated[float, Field(ge=0, allow_inf_nan=False)]] | None = Field(
        None, description="per observation dimension: s > 0 maps [-s, s] onto the input range, 0 keeps the "
                          "space's bounds (needed where they are infinite)")
    input_range: Literal["symmetric", "unit"] = Field("symmetric", description="inputs in [-1, 1] or [0, 1]")
    action: Literal["argmax", "bang-bang"] = Field(
        "argmax", description="Discrete(n): argmax of n output genes, or (n = 2) one bang-bang gene")

    @field_validator("id")
    @classmethod
    def _known(cls, value: str) -> str:
        gymnasium_env.resolve(value)
        return value

    @model_validator(mode="after")
    def _mappable(self) -> "GymnasiumSpec":
        gymnasium_env.check(self)
        return self


def observation_rows(space, obs_scale: list[float] | None, input_range: str, what: str = "") -> np.ndarray:
    """obs_spec rows (0, i, scale, offset) mapping each flattened observation dimension i affinely from its
    range (:func:`plants.gymnasium_env.observation_range`) onto [-1, 1] (``symmetric``) or [0, 1] (``unit``)."""
    lo, hi = observation_range(space, obs_scale, what)
    n = lo.size
    span = hi - lo
    with np.errstate(divide="ignore", invalid="ignore"):
        unit = np.where(span > 0, 1.0 / span, 0.0)
    if input_range == "symmetric":   # x -> 2 (x - lo) / (hi - lo) - 1; a constant dimension -> 0
        scale, offset = 2.0 * unit, np.where(span > 0, -2.0 * lo * unit - 1.0, 0.0)
    else:                            # x -> (x - lo) / (hi - lo); a constant dimension -> 0.5
        scale, offset = unit, np.where(span > 0, -lo * unit, 0.5)
    return np.stack([np.zeros(n), np.arange(n, dtype=np.float64), scale, offset], axis=1)


@dataclass(frozen=True)
class ActionLayout:
    """How outputs become an action: mode (GYM_*), output genes, real outputs, Discrete start, Box bounds."""

    mode: int
    n_outputs: int
    real_outputs: bool
    start: int = 0
    low: np.ndarray = field(default_factory=lambda: np.zeros(0))
    span: np.ndarray = field(default_factory=lambda: np.zeros(0))
    shape: tuple[int, ...] = ()
    dtype: Any = np.float32


def action_layout(space, action: str, what: str = "") -> ActionLayout:
    """The mapping of a Discrete or Box action space (``action``: argmax or bang-bang, Discrete(2) only)."""
    a = action_space(space, action, what)
    if a.discrete:
        if action == "bang-bang":
            return ActionLayout(GYM_BANG_BANG, 1, False, a.start)
        return ActionLayout(GYM_ARGMAX, a.n, True, a.start)
    return ActionLayout(GYM_BOX, a.n, True, 0, a.low, a.high - a.low, a.shape, a.dtype)


@dataclass(frozen=True, eq=False)
class GymTask(Task):
    """A Task whose plant is a Gymnasium environment; ``fixed_start`` has one entry per episode (reset seeds)."""

    spec: Any = None                 # GymnasiumSpec
    layout: ActionLayout | None = None
    success_return: float = math.inf
    episodes: int = 1
    nondeterministic: bool = False   # the env spec says: the same seed may not give the same episode

    @property
    def deterministic(self) -> bool:
        """Fixed reset seeds and an environment that honours them: the same genome scores the same."""
        return not self.random_start and not self.nondeterministic

    def env(self):
        """The process's instance of this task's environment."""
        return environment(self.spec)

    def starts(self, seed: int, run: int, indices: np.ndarray) -> np.ndarray:
        """Reset seeds float64[len(indices), episodes] (uint32 values): per evaluation, or per run when fixed."""
        out = np.empty((len(indices), self.episodes))
        if not self.random_start:
            out[:] = np.random.SeedSequence([seed, run, _FIXED_KEY]).generate_state(self.episodes, np.uint32)
            return out
        for row, idx in enumerate(indices):
            out[row] = np.random.SeedSequence([seed, run, int(idx)]).generate_state(self.episodes, np.uint32)
        return out

    def solved(self, fitness: np.ndarray) -> np.ndarray:
        """Mean return at or above ``success_return`` (the env spec's reward_threshold by default)."""
        return np.asarray(fitness, dtype=np.float64) >= self.success_return

    def steps_of(self, fitness: np.ndarray) -> np.ndarray:
        """Steps are not a function of the return for an arbitrary environment: 0 (unknown)."""
        return np.zeros(np.shape(fitness), dtype=np.int64)


def build_gym_task(spec: GymnasiumSpec) -> GymTask:
    """The task of a :class:`GymnasiumSpec` (makes or re-uses the process's environment)."""
    env = environment(spec)
    rows = observation_rows(env.observation_space, spec.obs_scale, spec.input_range, f"{spec.id}: ")
    layout = action_layout(env.action_space, spec.action, f"{spec.id}: ")
    env_spec = env.spec
    threshold = spec.success_return if spec.success_return is not None else getattr(env_spec, "reward_threshold",
                                                                                     None)
    steps = spec.max_episode_steps or env_spec.max_episode_steps
    return GymTask(PLANT_GYMNASIUM, np.zeros(1), rows, layout.mode, rows.shape[0], layout.n_outputs,
                   layout.real_outputs, int(steps), np.zeros(spec.episodes), spec.start == "random",
                   spec=spec, layout=layout, success_return=math.inf if threshold is None else float(threshold),
                   episodes=spec.episodes, nondeterministic=bool(getattr(env_spec, "nondeterministic", False)))


Spec = GymnasiumSpec      # the [plant] model of this module (plants/interface.py)
build_task = build_gym_task
