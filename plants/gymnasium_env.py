"""The Gymnasium side of a ``[plant] name = "gymnasium"`` spec: resolve the id, make (and keep) the environment,
check that its spaces can be mapped onto a controller's inputs and outputs.

The spec's validators call :func:`check`, so an unknown id, a missing gymnasium or third-party package, bad
``kwargs``, a missing step limit or an unmappable space is refused when the spec is loaded, in one line. The
environment made then is kept (one instance per process and (id, kwargs, step limit)): the plant
(plants/gymnasium_plant.py) steps that same instance. gymnasium is optional and ~0.1 s to import: it is
imported when a gymnasium spec is first validated.
"""
from __future__ import annotations

import difflib
import importlib
import json
from typing import Any, NamedTuple

import numpy as np

__all__ = ["INFINITE", "ActionSpace", "action_space", "check", "discard_environment", "environment",
           "observation_range", "resolve"]

INFINITE = 1e30        # a bound at or beyond this magnitude counts as infinite (float32 max is used so)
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
        return gym.envs.registration.EnvSpec(id=attr, entry_point=target)
    if env_id in registry:
        return registry[env_id]
    match = difflib.get_close_matches(env_id, list(registry), n=1, cutoff=0.6)
    hint = f" (did you mean {match[0]}?)" if match else ""
    raise ValueError(f"unknown Gymnasium environment {env_id!r}{hint}; expected a registered id such as "
                     "CartPole-v1, module:Env-v0 to import the package that registers it, or module:Class")


def _key(spec) -> str:
    return json.dumps([spec.id, spec.kwargs, spec.max_episode_steps], sort_keys=True, default=str)


def environment(spec):
    """The process's environment instance for a gymnasium plant spec (made on first use and kept; ValueError in
    one line when it cannot be made or has no step limit)."""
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


def _finite(a: np.ndarray) -> np.ndarray:
    return np.isfinite(a) & (np.abs(a) < INFINITE)


def _bounds(space) -> tuple[np.ndarray, np.ndarray]:
    """Flattened (low, high) of an observation space (Box, Discrete, MultiDiscrete, MultiBinary)."""
    spaces = _gymnasium().spaces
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


def observation_range(space, obs_scale: list[float] | None, what: str = "") -> tuple[np.ndarray, np.ndarray]:
    """Finite (lo, hi) per flattened observation dimension: ``[-s, s]`` where ``obs_scale`` gives s > 0, else the
    space's bounds. ValueError naming the dimensions that have neither."""
    low, high = _bounds(space)
    n = low.size
    if obs_scale is not None and len(obs_scale) != n:
        raise ValueError(f"{what}obs_scale has {len(obs_scale)} entries; the observation has {n} dimensions")
    scales = np.zeros(n) if obs_scale is None else np.asarray(obs_scale, np.float64)
    lo = np.where(scales > 0, -scales, low)
    hi = np.where(scales > 0, scales, high)
    finite = _finite(lo) & _finite(hi)
    if not finite.all():
        dims = ", ".join(str(i) for i in np.flatnonzero(~finite))
        raise ValueError(f"{what}observation dimension(s) {dims} have infinite bounds: give obs_scale (one number "
                         f"per dimension, s > 0 maps [-s, s]; 0 keeps the space's bounds)")
    return lo, hi


class ActionSpace(NamedTuple):
    """A mappable action space: Discrete (n, start) or Box (low, high flattened; shape; dtype)."""

    discrete: bool
    n: int
    start: int = 0
    low: np.ndarray | None = None
    high: np.ndarray | None = None
    shape: tuple[int, ...] = ()
    dtype: Any = None


def action_space(space, action: str, what: str = "") -> ActionSpace:
    """The action space as :class:`ActionSpace`; ValueError when it cannot take ``action`` (argmax, bang-bang)."""
    spaces = _gymnasium().spaces
    if isinstance(space, spaces.Discrete):
        n = int(space.n)
        if action == "bang-bang" and n != 2:
            raise ValueError(f"{what}action = \"bang-bang\" needs Discrete(2) actions, not Discrete({n})")
        return ActionSpace(True, n, int(space.start))
    if isinstance(space, spaces.Box):
        if action == "bang-bang":
            raise ValueError(f"{what}action = \"bang-bang\" needs Discrete(2) actions, not a Box")
        low = np.asarray(space.low, np.float64).reshape(-1)
        high = np.asarray(space.high, np.float64).reshape(-1)
        finite = _finite(low) & _finite(high)
        if not finite.all():
            dims = ", ".join(str(i) for i in np.flatnonzero(~finite))
            raise ValueError(f"{what}action dimension(s) {dims} have infinite bounds (a Box action needs finite "
                             "low and high)")
        return ActionSpace(False, low.size, 0, low, high, tuple(space.shape), space.dtype)
    raise ValueError(f"{what}action space {type(space).__name__} is not supported (Discrete or Box are)")


def check(spec) -> None:
    """Raise ValueError in one line unless the spec's environment can be made and its spaces mapped."""
    env = environment(spec)
    observation_range(env.observation_space, spec.obs_scale, f"{spec.id}: ")
    action_space(env.action_space, spec.action, f"{spec.id}: ")
