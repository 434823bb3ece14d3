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

A spec is data: validating one checks its form and imports nothing. The environment is made where it lives:
the submitting client makes it, checks its spaces and writes what it found into the spec's ``environment``
(:func:`described`), which is all the coordinator needs (it builds its task from that, with no Gymnasium
installed); each worker makes its own instance (:mod:`plants.gymnasium_env`: one per process and (id, kwargs,
step limit)) and refuses the batch when it differs from the submitter's (:meth:`GymTask.verify`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, ValidationInfo, field_validator, model_validator

from plants import gymnasium_env
from plants.gymnasium_env import ActionSpace, action_space, check_id_form, environment, observation_range
from plants.kinds import STATUS_ENV_ERROR
from plants.spec_base import FrozenSpec
from plants.task import Task

__all__ = ["PLANT_GYMNASIUM", "GymnasiumSpec", "GymEnvironment", "described", "describe",
           "GYM_ARGMAX", "GYM_BANG_BANG", "GYM_BOX", "STATUS_ENV_ERROR", "ActionLayout",
           "GymTask", "build_gym_task", "range_rows", "action_layout"]

# beside the codes of plants.kinds: a plant stepped in Python, never by the compiled rollout
PLANT_GYMNASIUM = 100
GYM_ARGMAX = 100       # Discrete(n): argmax of n real outputs -> start + k
GYM_BANG_BANG = 101    # Discrete(2): one boolean output, > 0.5 -> start + 1
GYM_BOX = 102          # Box: real outputs clipped to [0, 1] -> [low, high]

_FIXED_KEY = 2**63     # SeedSequence word of the per-run ("fixed") reset seeds: no evaluation index equals it
CODE = PLANT_GYMNASIUM
NAME = "gymnasium"


_MAX_DIMS = 4096   # observation or action dimensions a described environment may have
Bound = Annotated[float, Field(allow_inf_nan=False)]


class GymEnvironment(FrozenSpec):
    """What the submitting client found when it made the environment: the observation range per flattened
    dimension (after ``obs_scale``), the action space, the step limit and the success threshold. The coordinator
    builds its task from this alone; a worker checks its own environment against it."""

    observation_low: list[Bound] = Field(min_length=1, max_length=_MAX_DIMS)
    observation_high: list[Bound] = Field(min_length=1, max_length=_MAX_DIMS)
    discrete: bool
    action_n: int = Field(ge=1, le=_MAX_DIMS, description="Discrete: n actions; Box: flattened dimensions")
    action_start: int = 0
    action_low: list[Bound] = Field(default_factory=list, max_length=_MAX_DIMS)
    action_high: list[Bound] = Field(default_factory=list, max_length=_MAX_DIMS)
    action_shape: list[Annotated[int, Field(ge=1, le=_MAX_DIMS)]] = Field(default_factory=list, max_length=8)
    action_dtype: Literal["float16", "float32", "float64", "int8", "int16", "int32", "int64", "uint8", "uint16",
                          "uint32", "uint64"] = "float32"
    max_episode_steps: int = Field(gt=0, le=10**8)
    reward_threshold: Bound | None = None
    nondeterministic: bool = False

    @model_validator(mode="after")
    def _consistent(self) -> GymEnvironment:
        if len(self.observation_low) != len(self.observation_high):
            raise ValueError("observation_low and observation_high differ in length")
        if not self.discrete and not (len(self.action_low) == len(self.action_high) == self.action_n
                                      == int(np.prod(self.action_shape or [0]))):
            raise ValueError("a Box action needs action_low, action_high and action_shape of action_n values")
        return self


class GymnasiumSpec(FrozenSpec):
    """Any Gymnasium environment (plants/gymnasium_plant.py): fitness = the mean return of ``episodes`` episodes.
    Validating checks the id's form and the host's import policy only (plants/gymnasium_env.py); an unknown
    id, a missing package or an unmappable space is refused where the environment is made (:func:`described`)."""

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

    environment: GymEnvironment | None = Field(
        None, description="filled in by the submitting client from the environment it made (not part of the "
                          "experiment's identity)")

    @field_validator("id")
    @classmethod
    def _known_form(cls, value: str, info: ValidationInfo) -> str:
        # a stored spec is read (reports, exports, a resume), never made: the host's import policy applies where
        # an environment is made (resolve) and to what is submitted or run
        return check_id_form(value, policy=not (info.context or {}).get("stored", False))


def describe(spec: GymnasiumSpec) -> GymEnvironment:
    """Make (or re-use) this process's environment of ``spec`` and describe it; ValueError in one line when it
    cannot be made or its spaces cannot be mapped."""
    env = environment(spec)
    what = f"{spec.id}: "
    lo, hi = observation_range(env.observation_space, spec.obs_scale, what)
    a = action_space(env.action_space, spec.action, what)
    env_spec = env.spec
    threshold = getattr(env_spec, "reward_threshold", None)
    box: dict[str, Any] = {}
    if not a.discrete:
        assert a.low is not None and a.high is not None   # a Box's bounds (action_space)
        box = {"action_low": a.low.tolist(), "action_high": a.high.tolist(), "action_shape": list(a.shape),
               "action_dtype": np.dtype(a.dtype).name}
    return GymEnvironment(observation_low=lo.tolist(), observation_high=hi.tolist(), discrete=a.discrete,
                          action_n=a.n, action_start=a.start, **box,
                          max_episode_steps=int(spec.max_episode_steps or env_spec.max_episode_steps),
                          reward_threshold=None if threshold is None else float(threshold),
                          nondeterministic=bool(getattr(env_spec, "nondeterministic", False)))


def described(spec: GymnasiumSpec) -> GymnasiumSpec:
    """``spec`` with its ``environment`` made here and described (the submitting client's step). ValueError in
    one line, starting with the field (``plant.id: ...``, ``plant: ...``), when it cannot be."""
    try:
        gymnasium_env.resolve(spec.id)   # the id's form and this host's import policy first
    except ValueError as exc:
        raise ValueError(f"plant.id: {exc}") from None
    try:
        return spec.model_copy(update={"environment": describe(spec)})
    except ValueError as exc:
        raise ValueError(f"plant: {exc}") from None


def range_rows(lo: np.ndarray, hi: np.ndarray, input_range: str) -> np.ndarray:
    """obs_spec rows (0, i, scale, offset) mapping each flattened observation dimension i affinely from its range
    [lo_i, hi_i] (:func:`plants.gymnasium_env.observation_range`) onto [-1, 1] (``symmetric``) or [0, 1]
    (``unit``)."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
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


def _described_action(d: GymEnvironment) -> ActionSpace:
    if d.discrete:
        return ActionSpace(True, d.action_n, d.action_start)
    return ActionSpace(False, d.action_n, 0, np.asarray(d.action_low, np.float64),
                       np.asarray(d.action_high, np.float64), tuple(d.action_shape), np.dtype(d.action_dtype))


def action_layout(a: ActionSpace, action: str) -> ActionLayout:
    """How outputs become an action of a mapped action space (:func:`plants.gymnasium_env.action_space`, or a
    described one); ``action``: argmax, or bang-bang (Discrete(2) only)."""
    if a.discrete:
        if action == "bang-bang":
            return ActionLayout(GYM_BANG_BANG, 1, False, a.start)
        return ActionLayout(GYM_ARGMAX, a.n, True, a.start)
    assert a.low is not None and a.high is not None   # a Box's bounds (action_space)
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

    def verify(self) -> None:
        """On a worker: make this host's environment and refuse (ValueError, one line) when it is not the one the
        submitting client described (another version of the package, say)."""
        if self.spec.environment is None:
            raise ValueError("plant.environment: missing (the submitting client describes the environment)")
        here = described(self.spec).environment   # this host's, in place of the submitter's
        if here != self.spec.environment:
            theirs = self.spec.environment
            diff = [k for k in GymEnvironment.model_fields if getattr(here, k) != getattr(theirs, k)]
            raise ValueError(f"plant.environment: {self.spec.id} on this host differs from the submitter's "
                             f"({', '.join(diff)})")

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
    """The task of a :class:`GymnasiumSpec`, from its ``environment`` description (none: the environment is made
    here and described first; the coordinator is never given such a spec)."""
    d = spec.environment if spec.environment is not None else describe(spec)
    rows = range_rows(np.asarray(d.observation_low), np.asarray(d.observation_high), spec.input_range)
    layout = action_layout(_described_action(d), spec.action)
    threshold = spec.success_return if spec.success_return is not None else d.reward_threshold
    return GymTask(PLANT_GYMNASIUM, np.zeros(1), rows, layout.mode, rows.shape[0], layout.n_outputs,
                   layout.real_outputs, int(d.max_episode_steps), np.zeros(spec.episodes), spec.start == "random",
                   spec=spec, layout=layout, success_return=math.inf if threshold is None else float(threshold),
                   episodes=spec.episodes, nondeterministic=d.nondeterministic)


Spec = GymnasiumSpec      # the [plant] model of this module (plants/interface.py)
build_task = build_gym_task
