"""Evaluations on a Gymnasium plant: the environment stepped in Python, the compiled controller one step a call.

Per step one compiled call (:func:`gym_act`: scale the observation, run the controller, decode the action) and
one ``env.step``. An evaluation is ``episodes`` episodes, each ``env.reset(seed=...)`` with the reset seed its
start row carries (see :mod:`plants.gymnasium_plant`) and a fresh controller state; fitness is the mean return.
An environment that raises, or returns a non-finite observation or reward, ends that evaluation with fitness
-inf and a reason; the next evaluation goes on (after a raise, on a freshly made environment).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from models.registry import Model
from plants.gymnasium_env import discard_environment
from plants.gymnasium_plant import GYM_ARGMAX, GYM_BANG_BANG, STATUS_ENV_ERROR, GymTask
from plants.kinds import STATUS_NAN, STATUS_TIMEOUT
from workers.evaluation import Evaluation
from workers.rollout import TRACE_EXTRA, controller_reset, controller_step, observe, output_size, work_size

__all__ = ["GymEvaluation", "Controller", "evaluate_gym", "trace_gym", "gym_act", "as_raw", "warm_up_gym"]

_SEED_MASK = (1 << 63) - 1


@njit(cache=True)
def gym_act(model: int, genome: np.ndarray, dims: np.ndarray, work: np.ndarray, raw: np.ndarray,
            obs_spec: np.ndarray, obs: np.ndarray, outputs: np.ndarray, mode: int, n_act: int, low: np.ndarray,
            span: np.ndarray, action: np.ndarray) -> int:
    """One control step from the raw observation: the Discrete action's index (0 .. n_act - 1), or for a Box 0
    with ``action`` written; -1 when an input is not finite (the controller is not stepped then)."""
    observe(raw, obs_spec, obs)
    for k in range(obs.shape[0]):
        if not math.isfinite(obs[k]):
            return -1
    controller_step(model, genome, dims, work, obs, outputs)
    if mode == GYM_BANG_BANG:
        return 1 if outputs[0] > 0.5 else 0
    if mode == GYM_ARGMAX:   # the highest output wins, ties to the first (§6.3.4)
        best = 0
        for k in range(1, n_act):
            if outputs[k] > outputs[best]:
                best = k
        return best
    for k in range(n_act):
        action[k] = low[k] + min(max(outputs[k], 0.0), 1.0) * span[k]
    return 0


def warm_up_gym(model: Model, genome: np.ndarray, n_obs: int) -> None:
    """Compile (or load) the per-step functions the Gymnasium loop calls, for float64 and float32 observations
    (Gymnasium's classic-control environments return float32), so a worker's first gymnasium batch does not
    stall on compilation."""
    g = np.ascontiguousarray(genome, dtype=np.float64)
    work = np.zeros(max(int(work_size(model.kind, g, model.dims)), 1))
    outputs = np.zeros(output_size(model.kind, model.dims))
    obs_spec = np.zeros((n_obs, 4))
    obs_spec[:, 1] = np.arange(n_obs)
    obs_spec[:, 2] = 1.0
    controller_reset(model.kind, g, model.dims, work, 0)
    for dtype in (np.float64, np.float32):
        gym_act(model.kind, g, model.dims, work, np.zeros(n_obs, dtype=dtype), obs_spec, np.zeros(n_obs), outputs,
                GYM_ARGMAX, 2, np.zeros(2), np.ones(2), np.zeros(0))


def as_raw(observation) -> np.ndarray:
    """The observation as a flat float array the compiled step reads (no copy for a flat float32/64 array)."""
    if type(observation) is np.ndarray and observation.ndim == 1 and observation.dtype.kind == "f":
        return observation
    return np.asarray(observation, dtype=np.float64).reshape(-1)


class Controller:
    """One genome's compiled controller with its buffers, stepped from Python against a GymTask's mapping."""

    def __init__(self, task: GymTask, model: Model, genome: np.ndarray) -> None:
        self.task, self.model = task, model
        self.genome = np.ascontiguousarray(genome, dtype=np.float64)
        self.work = np.zeros(max(int(work_size(model.kind, self.genome, model.dims)), 1))
        self.outputs = np.zeros(output_size(model.kind, model.dims))
        self.obs = np.zeros(task.obs_spec.shape[0])
        lay = task.layout
        self.box = lay.mode not in (GYM_ARGMAX, GYM_BANG_BANG)
        self.action = np.zeros(lay.n_outputs if self.box else 0)

    def reset(self, seed: int = 0) -> None:
        """A fresh protein state; ``seed`` is the controller's random stream (only the FGRN draws from it)."""
        controller_reset(self.model.kind, self.genome, self.model.dims, self.work, int(seed) & _SEED_MASK)

    def step(self, observation):
        """The action for ``observation`` (int for Discrete, an array of the space's dtype for Box), or None when
        the observation is not finite."""
        lay = self.task.layout
        k = gym_act(self.model.kind, self.genome, self.model.dims, self.work, as_raw(observation),
                    self.task.obs_spec, self.obs, self.outputs, lay.mode, lay.n_outputs, lay.low, lay.span,
                    self.action)
        if k < 0:
            return None
        if self.box:
            return self.action.reshape(lay.shape).astype(lay.dtype)
        return lay.start + k


@dataclass(frozen=True)
class GymEvaluation(Evaluation):
    """An Evaluation whose void rows carry their own reason (what the environment did)."""

    why: tuple[str | None, ...] = ()

    def reasons(self) -> list[str | None]:
        return list(self.why)


def _episode(env, ctl: Controller, reset_seed: int, max_steps: int) -> tuple[float, int, str | None]:
    """(return, steps, None) or (nan, steps, reason) for a non-finite observation or reward."""
    observation, _ = env.reset(seed=reset_seed)
    total = 0.0
    for t in range(max_steps):
        action = ctl.step(observation)
        if action is None:
            return math.nan, t, f"non-finite observation at step {t}"
        observation, reward, terminated, truncated, _ = env.step(action)
        if not math.isfinite(reward):
            return math.nan, t + 1, f"non-finite reward at step {t + 1}"
        total += float(reward)
        if terminated or truncated:
            return total, t + 1, None
    return total, max_steps, None


def evaluate_gym(task: GymTask, model: Model, genomes: np.ndarray, starts: np.ndarray,
                 seeds: np.ndarray) -> GymEvaluation:
    """Evaluate float64[B, G] genomes; ``starts`` float64[B, episodes] are the reset seeds, ``seeds`` int64[B]
    the controllers' random streams (episode k of row i draws from seeds[i] + k)."""
    b = genomes.shape[0]
    fitness = np.empty(b)
    steps = np.zeros(b, dtype=np.int64)
    status = np.full(b, STATUS_TIMEOUT, dtype=np.int64)
    why: list[str | None] = [None] * b
    name = task.spec.id
    for i in range(b):
        if not np.isfinite(genomes[i]).all():
            fitness[i], status[i], why[i] = -np.inf, STATUS_NAN, "non-finite genome"
            continue
        ctl = Controller(task, model, genomes[i])
        total = 0.0
        for k in range(task.episodes):
            try:
                env = task.env()
                ctl.reset(int(seeds[i]) + k)
                ret, n, bad = _episode(env, ctl, int(starts[i, k]), task.max_steps)
            except Exception as exc:  # noqa: BLE001 - whatever the environment raises voids this evaluation only
                discard_environment(task.spec)
                first = (str(exc).strip().splitlines() or [""])[0][:200]
                fitness[i], status[i] = -np.inf, STATUS_ENV_ERROR
                why[i] = f"{name} raised {type(exc).__name__}: {first} (episode {k})"
                break
            steps[i] += n
            if bad is not None:
                fitness[i], status[i], why[i] = -np.inf, STATUS_NAN, f"{name}: {bad} of episode {k}"
                break
            total += ret
        else:
            fitness[i] = total / task.episodes
    return GymEvaluation(fitness, steps, status, task.solved(fitness), tuple(why))


def trace_gym(task: GymTask, model: Model, genome: np.ndarray, start: np.ndarray | None = None,
              max_steps: int | None = None, seed: int = 0) -> tuple[np.ndarray, float, int, int]:
    """One episode (reset seed ``start[0]``, default 0) as float64[steps, 2 n_obs + 2] rows of (observation before
    the step, controller inputs, action (a Box's first component), reward); returns (rows, return, steps,
    status)."""
    env = task.env()
    ctl = Controller(task, model, genome)
    ctl.reset(seed)
    n = max_steps or task.max_steps
    n_obs = task.obs_spec.shape[0]
    rows = np.zeros((n, 2 * n_obs + TRACE_EXTRA))
    observation, _ = env.reset(seed=0 if start is None else int(start[0]))
    total, t = 0.0, 0
    while t < n:
        raw = as_raw(observation)
        action = ctl.step(observation)
        if action is None:
            return rows[:t], -np.inf, t, STATUS_NAN
        observation, reward, terminated, truncated, _ = env.step(action)
        rows[t, :n_obs] = raw
        rows[t, n_obs:2 * n_obs] = ctl.obs
        rows[t, 2 * n_obs] = float(np.asarray(action).reshape(-1)[0])
        rows[t, 2 * n_obs + 1] = float(reward)
        total += float(reward)
        t += 1
        if terminated or truncated:
            break
    return rows[:t], total, t, STATUS_TIMEOUT
