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

gymnasium is imported when a gymnasium plant is first used (it is an optional dependency, ~0.1 s to import).
One environment instance per process and (id, kwargs, step limit) is made and kept (:func:`environment`).
"""
from __future__ import annotations

import difflib
import importlib
import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from plants.registry import Task

__all__ = ["PLANT_GYMNASIUM", "GYM_ARGMAX", "GYM_BANG_BANG", "GYM_BOX", "STATUS_ENV_ERROR", "GymTask",
           "build_gym_task", "check_spec", "environment", "discard_environment", "resolve", "observation_rows",
           "action_layout"]

# beside the codes of plants.kinds: a plant stepped in Python, never by the compiled rollout
PLANT_GYMNASIUM = 100
GYM_ARGMAX = 100       # Discrete(n): argmax of n real outputs -> start + k
GYM_BANG_BANG = 101    # Discrete(2): one boolean output, > 0.5 -> start + 1
GYM_BOX = 102          # Box: real outputs clipped to [0, 1] -> [low, high]
STATUS_ENV_ERROR = 5   # the environment raised: fitness -inf, the reason names the exception

INFINITE = 1e30        # a bound at or beyond this magnitude counts as infinite (float32 max is used so)
_FIXED_KEY = 2**63     # SeedSequence word of the per-run ("fixed") reset seeds: no evaluation index equals it
_CACHE_SIZE = 8

_ENVS: dict[str, Any] = {}


def _gymnasium():
    """The gymnasium module; a one-line ValueError when it is not installed."""
    try:
        return importlib.import_module("gymnasium")
    except ImportError:
        raise ValueError("gymnasium is not installed (pip install gymnasium, or the package's gym extra)") from None


def resolve(env_id: str):
    """The EnvSpec of ``env_id``: a registered id (``CartPole-v1``), ``module:Env-v0`` (the module is imported
    first, to register it) or ``module:Class`` (an Env subclass or factory, made unregistered). ValueError in
    one line when it names nothing."""
    gym = _gymnasium()
    from gymnasium.envs.registration import EnvSpec   # gymnasium is optional: imported with it
    registry = gym.envs.registry
    if ":" in env_id:
        module_name, _, attr = env_id.partition(":")
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:
            raise ValueError(f"{env_id}: cannot import module {module_name!r} ({exc})") from None
        if attr in registry:
            return registry[attr]
        target = getattr(module, attr, None)
        if target is None or not callable(target):
            raise ValueError(f"{env_id}: module {module_name!r} neither registers {attr!r} nor defines it "
                             "(expected module:Env-v0 or module:Class)")
        return EnvSpec(id=attr, entry_point=target)
    if env_id in registry:
        return registry[env_id]
    known = list(registry)
    match = difflib.get_close_matches(env_id, known, n=1, cutoff=0.6)
    hint = f" (did you mean {match[0]}?)" if match else ""
    raise ValueError(f"unknown Gymnasium environment {env_id!r}{hint}; expected a registered id such as "
                     "CartPole-v1, module:Env-v0 to import the package that registers it, or module:Class")


def _key(spec) -> str:
    return json.dumps([spec.id, spec.kwargs, spec.max_episode_steps], sort_keys=True, default=str)


def environment(spec):
    """The process's environment instance for a :class:`protocol.spec.GymnasiumSpec` (made on first use and
    kept; ValueError in one line when it cannot be made or has no step limit)."""
    key = _key(spec)
    env = _ENVS.get(key)
    if env is None:
        env_spec = resolve(spec.id)
        steps = spec.max_episode_steps or env_spec.max_episode_steps
        if not steps:
            raise ValueError(f"{spec.id} has no episode step limit: give max_episode_steps")
        gym = _gymnasium()
        try:
            env = gym.make(env_spec, max_episode_steps=steps, **spec.kwargs)
        except Exception as exc:  # noqa: BLE001 - whatever the constructor raises, one line naming it
            first = (str(exc).strip().splitlines() or [""])[0]
            raise ValueError(f"{spec.id}: cannot make the environment: {type(exc).__name__}: {first}") from None
        while len(_ENVS) >= _CACHE_SIZE:
            _ENVS.pop(next(iter(_ENVS))).close()
        _ENVS[key] = env
    return env


def discard_environment(spec) -> None:
    """Close and forget the kept instance (after it raised: the next evaluation gets a fresh one)."""
    env = _ENVS.pop(_key(spec), None)
    if env is not None:
        try:
            env.close()
        except Exception:  # noqa: BLE001 - a broken environment may fail to close too; it is dropped anyway
            pass


def _bounds(space) -> tuple[np.ndarray, np.ndarray]:
    """Flattened (low, high) of an observation space (Box, Discrete, MultiDiscrete, MultiBinary)."""
    from gymnasium import spaces   # gymnasium is optional: imported with it
    if isinstance(space, spaces.Box):
        return (np.asarray(space.low, np.float64).reshape(-1), np.asarray(space.high, np.float64).reshape(-1))
    if isinstance(space, spaces.Discrete):
        return np.array([float(space.start)]), np.array([float(space.start + space.n - 1)])
    if isinstance(space, spaces.MultiDiscrete):
        start = np.asarray(space.start, np.float64).reshape(-1)
        return start, start + np.asarray(space.nvec, np.float64).reshape(-1) - 1
    if isinstance(space, spaces.MultiBinary):
        n = int(np.prod(space.shape))
        return np.zeros(n), np.ones(n)
    raise ValueError(f"observation space {type(space).__name__} is not supported (Box, Discrete, MultiDiscrete "
                     "or MultiBinary are)")


def observation_rows(space, obs_scale: list[float] | None, input_range: str, what: str = "") -> np.ndarray:
    """obs_spec rows (0, i, scale, offset) mapping each flattened observation dimension i affinely from its
    range onto [-1, 1] (``symmetric``) or [0, 1] (``unit``). ValueError naming the dimensions without a range."""
    low, high = _bounds(space)
    n = low.size
    if obs_scale is not None and len(obs_scale) != n:
        raise ValueError(f"obs_scale has {len(obs_scale)} entries; the observation has {n} dimensions")
    scales = np.zeros(n) if obs_scale is None else np.asarray(obs_scale, np.float64)
    given = scales > 0
    lo = np.where(given, -scales, low)
    hi = np.where(given, scales, high)
    finite = np.isfinite(lo) & np.isfinite(hi) & (np.abs(lo) < INFINITE) & (np.abs(hi) < INFINITE)
    if not finite.all():
        dims = ", ".join(str(i) for i in np.flatnonzero(~finite))
        raise ValueError(f"{what}observation dimension(s) {dims} have infinite bounds: give obs_scale (one number "
                         f"per dimension, s > 0 maps [-s, s]; 0 keeps the space's bounds)")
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
    """The mapping of a Discrete or Box action space (``action``: argmax or bang-bang, Discrete only)."""
    from gymnasium import spaces   # gymnasium is optional: imported with it
    if isinstance(space, spaces.Discrete):
        n = int(space.n)
        if action == "bang-bang":
            if n != 2:
                raise ValueError(f"{what}action = \"bang-bang\" needs Discrete(2) actions, not Discrete({n})")
            return ActionLayout(GYM_BANG_BANG, 1, False, int(space.start))
        return ActionLayout(GYM_ARGMAX, n, True, int(space.start))
    if isinstance(space, spaces.Box):
        if action == "bang-bang":
            raise ValueError(f"{what}action = \"bang-bang\" needs Discrete(2) actions, not a Box")
        low = np.asarray(space.low, np.float64).reshape(-1)
        high = np.asarray(space.high, np.float64).reshape(-1)
        finite = np.isfinite(low) & np.isfinite(high) & (np.abs(low) < INFINITE) & (np.abs(high) < INFINITE)
        if not finite.all():
            dims = ", ".join(str(i) for i in np.flatnonzero(~finite))
            raise ValueError(f"{what}action dimension(s) {dims} have infinite bounds (a Box action needs finite "
                             "low and high)")
        return ActionLayout(GYM_BOX, low.size, True, 0, low, high - low, tuple(space.shape), space.dtype)
    raise ValueError(f"{what}action space {type(space).__name__} is not supported (Discrete or Box are)")


@dataclass(frozen=True, eq=False)
class GymTask(Task):
    """A Task whose plant is a Gymnasium environment; ``fixed_start`` has one entry per episode (reset seeds)."""

    spec: Any = None                 # protocol.spec.GymnasiumSpec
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


def build_gym_task(spec) -> GymTask:
    """The task of a :class:`protocol.spec.GymnasiumSpec` (makes or re-uses the process's environment)."""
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


def check_spec(spec) -> None:
    """Raise ValueError in one line if the spec's environment cannot be made or mapped (the spec's validator)."""
    build_gym_task(spec)
