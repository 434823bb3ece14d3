"""The Gymnasium side of a ``[plant] name = "gymnasium"`` spec: the id's form and the host's import policy,
resolving the id, making (and keeping) the environment, checking that its spaces map onto a controller.

A spec is data: validating one (:func:`check_id_form`) imports nothing and makes nothing. An id is a registered
id (``CartPole-v1``) or ``module:Env-v0`` / ``module:Class``, where ``module`` must be one this host's operator
allows (:func:`allow_imports`, ``--allow-import``, ``GRN_ALLOW_IMPORT``; by default only ``grn.envs``): nothing
in a spec or message reaches importlib otherwise, and ``module:Class`` must name a ``gymnasium.Env`` subclass, never
any other callable. The environment is made only where it lives (the submitting client, the worker), by
:func:`environment`; one instance per process and (id, kwargs, step limit) is kept for the plant to step.
gymnasium is optional and ~0.1 s to import: it is imported when an environment is first made.
"""
from __future__ import annotations

import difflib
import importlib
import json
import os
import re
from collections.abc import Iterable
from typing import Any, NamedTuple

import numpy as np

__all__ = ["ALLOW_IMPORT_ENV", "DEFAULT_ALLOWED_IMPORTS", "INFINITE", "ActionSpace", "action_space",
           "allow_imports", "allowed_imports", "check_id_form", "discard_environment", "environment",
           "observation_range", "resolve"]

INFINITE = 1e30        # a bound at or beyond this magnitude counts as infinite (float32 max is used so)
_CACHE_SIZE = 8
DEFAULT_ALLOWED_IMPORTS = frozenset({"grn.envs"})   # the project's own envs (grn/SinglePole-v0, ...)
ALLOW_IMPORT_ENV = "GRN_ALLOW_IMPORT"               # comma-separated modules, read at import and by child processes

_MODULE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")
_REGISTERED = re.compile(r"([A-Za-z0-9_.-]+/)?[A-Za-z0-9_.-]+")   # Gymnasium's [namespace/]name[-vN]
_ID_MAX = 200
# keywords gymnasium.make takes for itself: a spec's kwargs go to the environment's entry point only
_MAKE_KEYWORDS = frozenset({"max_episode_steps", "disable_env_checker", "autoreset", "apply_api_compatibility"})

_ENVS: dict[str, Any] = {}


def _from_environ() -> frozenset[str]:
    text = os.environ.get(ALLOW_IMPORT_ENV, "")
    return frozenset(m.strip() for m in text.split(",") if m.strip())


_allowed: frozenset[str] = DEFAULT_ALLOWED_IMPORTS | _from_environ()


def allowed_imports() -> frozenset[str]:
    """The modules a spec's ``plant.id`` may make this process import."""
    return _allowed


def allow_imports(modules: Iterable[str]) -> frozenset[str]:
    """Let specs' ``module:Env-v0`` / ``module:Class`` ids import ``modules`` in this process (and, through
    ``GRN_ALLOW_IMPORT``, in the processes it starts). The operator's setting, never a spec's. Returns the set."""
    global _allowed
    names = [m.strip() for m in modules if m.strip()]
    for name in names:
        if not _MODULE.fullmatch(name):
            raise ValueError(f"--allow-import: {name!r} is not a module name (dotted Python identifiers)")
    _allowed = _allowed | frozenset(names)
    extra = sorted(_allowed - DEFAULT_ALLOWED_IMPORTS)
    if extra:
        os.environ[ALLOW_IMPORT_ENV] = ",".join(extra)
    return _allowed


def check_id_form(env_id: str, policy: bool = True) -> str:
    """``env_id`` if it is a registered id's form, or ``module:NAME`` of an allowed module (``policy``; without,
    the form only: a stored spec that is read, never made); imports nothing. ValueError in one line naming the
    module and the flag that would allow it."""
    if len(env_id) > _ID_MAX:
        raise ValueError(f"at most {_ID_MAX} characters, got {len(env_id)}")
    if ":" not in env_id:
        if not _REGISTERED.fullmatch(env_id):
            raise ValueError(f"{env_id!r} is not a Gymnasium id (letters, digits, '_', '.', '-', one "
                             "'namespace/'), nor module:Env-v0 or module:Class")
        return env_id
    module, _, name = env_id.partition(":")
    if not _MODULE.fullmatch(module) or not _REGISTERED.fullmatch(name):
        raise ValueError(f"{env_id!r} is not module:Env-v0 or module:Class (a dotted module name, a colon, an id)")
    if policy and module not in _allowed:
        raise ValueError(f"importing module {module!r} is not allowed on this host (its operator allows it with "
                         f"--allow-import {module}, or GRN_ALLOW_IMPORT={module})")
    return env_id


def _gymnasium():
    """The gymnasium module; a one-line ValueError when it is not installed."""
    try:
        return importlib.import_module("gymnasium")
    except ImportError:
        raise ValueError("gymnasium is not installed (pip install gymnasium, or the package's gym extra)") from None


def resolve(env_id: str):
    """The EnvSpec of ``env_id``: a registered id (``CartPole-v1``), ``module:Env-v0`` (the allowed module is
    imported first, to register it) or ``module:Class`` (a gymnasium.Env subclass, made unregistered). ValueError
    in one line when it names nothing or its module is not allowed (:func:`check_id_form`)."""
    check_id_form(env_id)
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
        if not (isinstance(target, type) and issubclass(target, gym.Env)):
            raise ValueError(f"{env_id}: module {module_name!r} neither registers {attr!r} nor defines it as a "
                             "gymnasium.Env subclass (expected module:Env-v0 or module:Class)")
        return gym.envs.registration.EnvSpec(id=attr, entry_point=target)
    if env_id in registry:
        return registry[env_id]
    match = difflib.get_close_matches(env_id, list(registry), n=1, cutoff=0.6)
    hint = f" (did you mean {match[0]}?)" if match else ""
    if env_id.startswith("grn/"):   # the project's own envs are registered by importing grn.envs
        hint = f" (the thesis's plants are registered by grn.envs: write grn.envs:{env_id})"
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
        taken = sorted(_MAKE_KEYWORDS & set(spec.kwargs))
        if taken:
            raise ValueError(f"{spec.id}: kwargs {', '.join(taken)}: gymnasium.make's own keyword, not the "
                             "environment's (give max_episode_steps as the plant's field)")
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
