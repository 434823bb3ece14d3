"""An evolved controller as a policy for a plain control loop: ``act(observation) -> action``, state kept.

    from grn import policy
    pi = policy.load("genome.json")          # `grn genome EXP > genome.json`, or an experiment id (run=, db=)
    env = gymnasium.make(pi.plant.id)
    obs, _ = env.reset(seed=1)
    pi.reset()
    while True:
        obs, reward, terminated, truncated, _ = env.step(pi.act(obs))
        if terminated or truncated:
            break

For a Gymnasium plant, ``act`` takes the environment's observation and returns its action (an int for
Discrete, an array for Box), scaled and mapped as in evaluation. For the thesis plants it takes the plant's
state (e.g. the cart-pole's x, x', theta1, theta1', ...; the observation rows pick and scale what the controller
sees) and returns the force (N) or the torque / push in {-1, 0, 1}. The controller's protein state is kept
between calls until ``reset``. :meth:`Policy.stored_start` gives the reset seeds (or start state) and the
controller seed of the evaluation that earned the stored fitness, for an exact replay.
"""
from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit
from pydantic import ValidationError

from grn.defaults import DEFAULT_DB
from plants import dispatch
from plants.gymnasium_plant import GymTask
from plants.kinds import ACTION_PATTERN, ACTION_PI_BITS, ACTION_PI_SERIES
from plants.registry import evaluation_seeds
from protocol.spec import parse_spec
from protocol.spec_errors import format_errors
from workers.gym_rollout import Controller
from workers.rollout import _action, controller_reset, controller_step, observe, output_size, work_size
from workers.setup import setup

__all__ = ["Policy", "load", "genome_record"]


@njit(cache=True)
def thesis_act(model: int, genome: np.ndarray, dims: np.ndarray, work: np.ndarray, state: np.ndarray,
               obs_spec: np.ndarray, obs: np.ndarray, outputs: np.ndarray, mode: int, magnitude: float) -> float:
    """One control step of a thesis plant from its state: observation rows, controller step, action."""
    observe(state, obs_spec, obs)
    controller_step(model, genome, dims, work, obs, outputs)
    return _action(mode, outputs, 0, magnitude)


@dataclass
class Policy:
    """A stored controller bound to its plant: ``reset(seed=None)``, then ``act(observation)`` per step."""

    plant: Any            # the plant spec (protocol.spec)
    model_spec: Any
    genome: np.ndarray
    experiment: str | None = None
    run: int | None = None
    seed: int | None = None        # the experiment's seed
    evaluation: int | None = None  # 1-based index of the evaluation that scored the stored genome, if known

    def __post_init__(self) -> None:
        spec = parse_spec({"plant": self.plant.model_dump(mode="json"),
                           "model": self.model_spec.model_dump(mode="json")})
        self.task, self.model = setup(spec)
        if self.task.action_mode in (ACTION_PATTERN, ACTION_PI_BITS, ACTION_PI_SERIES):
            raise ValueError(f"a {self.plant.name} controller has no plant to act on (no observations)")
        self.genome = np.ascontiguousarray(self.genome, dtype=np.float64)
        if self.genome.shape != (self.model.layout.size,):
            raise ValueError(f"the genome has {self.genome.size} values; {self.model_spec.name} on this plant needs "
                             f"{self.model.layout.size}")
        if isinstance(self.task, GymTask):
            self._gym = Controller(self.task, self.model, self.genome)
        else:
            self._gym = None
            m = self.model
            self._work = np.zeros(max(int(work_size(m.kind, self.genome, m.dims)), 1))
            self._outputs = np.zeros(output_size(m.kind, m.dims))
            self._obs = np.zeros(self.task.obs_spec.shape[0])
            self._magnitude = float(dispatch.action_scale(self.task.plant, self.task.params))
            self._state_size = self.task.fixed_start.shape[0]
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """A fresh controller (protein state as at the start of an evaluation). ``seed``: the controller's random
        stream (only the FGRN draws from it; default 0)."""
        s = 0 if seed is None else int(seed)
        if self._gym is not None:
            self._gym.reset(s)
        else:
            controller_reset(self.model.kind, self.genome, self.model.dims, self._work, s)

    def act(self, observation):
        """The action for this step's observation (Gymnasium) or plant state (thesis plants); ValueError for a
        non-finite observation or a state of the wrong size."""
        if self._gym is not None:
            action = self._gym.step(observation)
            if action is None:
                raise ValueError("the observation is not finite")
            return action
        state = np.asarray(observation, dtype=np.float64)
        if state.shape != (self._state_size,):
            raise ValueError(f"expected the plant's state of {self._state_size} values, got shape {state.shape}")
        return thesis_act(self.model.kind, self.genome, self.model.dims, self._work, state, self.task.obs_spec,
                          self._obs, self._outputs, self.task.action_mode, self._magnitude)

    @property
    def inputs(self) -> np.ndarray:
        """The controller's inputs of the last step (the scaled observation)."""
        return (self._gym.obs if self._gym is not None else self._obs).copy()

    def stored_start(self) -> tuple[np.ndarray, int]:
        """(start row, controller seed) of the evaluation that scored the stored genome: for a Gymnasium plant the
        reset seeds (one per episode, as ints), else the plant's start state. ValueError when not known."""
        if self.seed is None or self.run is None or self.evaluation is None:
            raise ValueError("the stored evaluation is not known (a genome record without seed, run and evaluation)")
        index = np.array([self.evaluation - 1])
        start = self.task.starts(self.seed, self.run, index)[0]
        seed = int(evaluation_seeds(self.seed, self.run, index)[0])
        return (start.astype(np.int64) if isinstance(self.task, GymTask) else start), seed


def genome_record(spec, result) -> dict:
    """What ``grn genome`` prints for a stored run: experiment-independent model and plant specs, the final
    genome, the experiment's seed and the 1-based index of the evaluation that scored the genome (None when the
    run went on after its first success, which leaves it unknown)."""
    budget = spec.budget
    if result.solved:
        known = budget.stop_at_success and budget.after_success == 0
        evaluation = result.evaluations_to_success if known else None
    else:
        evaluation = result.curve[-1][0] if result.curve else None
    return {"run": result.run, "model": spec.model.model_dump(mode="json"),
            "plant": spec.plant.model_dump(mode="json"), "genome": list(result.final_genome), "seed": spec.seed,
            "evaluation": evaluation}


def _from_store(eid: str, run: int | None, db: str | Path | None) -> dict:
    from coordinator.store import Store  # the store is only needed for an experiment id
    if db is None:
        db = DEFAULT_DB
    store = Store(db, create=False)
    try:
        try:
            spec, runs = store.spec(eid), store.runs(eid)
        except KeyError as exc:
            raise ValueError(str(exc.args[0])) from None
    finally:
        store.close()
    pick = [r for r in runs if r.run == run] if run is not None else sorted(runs, key=lambda r: (-r.best_fitness,
                                                                                               r.run))[:1]
    if not pick:
        raise ValueError(f"no run {run} in {eid}" if run is not None else f"no stored run in {eid}")
    return {"experiment": eid, **genome_record(spec, pick[0])}


def _record(source, run: int | None, db) -> tuple[dict, str]:
    """The genome record of ``source`` and a name for it in errors."""
    if isinstance(source, Mapping):
        return dict(source), "genome record"
    text = str(source)
    if isinstance(source, Path) or os.path.isfile(text) or text.endswith(".json"):
        try:
            return json.loads(Path(text).read_text(encoding="utf-8")), text
        except FileNotFoundError:
            raise ValueError(f"{text}: no such file (write one with `grn genome EXPERIMENT > {text}`)") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"{text}: cannot read: {exc}") from None
        except json.JSONDecodeError as exc:
            raise ValueError(f"{text}: not JSON (line {exc.lineno}: {exc.msg}); expected `grn genome` output") from None
    if text.lstrip().startswith("{"):
        try:
            return json.loads(text), "genome JSON"
        except json.JSONDecodeError as exc:
            raise ValueError(f"genome JSON: line {exc.lineno}: {exc.msg}") from None
    return _from_store(text, run, db), text


def parse_genome(value: Any, what: str) -> np.ndarray:
    """The ``genome`` of a ``grn genome`` record as float64[G]; ValueError in one line naming ``what``."""
    try:
        genome = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: \"genome\" must be a list of numbers") from None
    if genome.ndim != 1 or not np.isfinite(genome).all():
        raise ValueError(f"{what}: \"genome\" must be a flat list of finite numbers")
    return genome


def load(source: str | Path | Mapping, run: int | None = None, db: str | Path | None = None) -> Policy:
    """A :class:`Policy` from ``grn genome`` output (a dict, JSON text or a .json file) or from an experiment id
    in the results database ``db`` (default: the CLI's), run ``run`` (default: the best). ValueError in one line
    naming what is wrong."""
    data, what = _record(source, run, db)
    if not isinstance(data, dict) or not {"model", "plant", "genome"} <= data.keys():
        raise ValueError(f"{what}: expected an object with \"plant\", \"model\" and \"genome\" (`grn genome` output)")
    try:
        spec = parse_spec({"plant": data["plant"], "model": data["model"]})
    except ValidationError as exc:
        raise ValueError(format_errors(exc, what)[0]) from None
    genome = parse_genome(data["genome"], what)
    try:
        return Policy(spec.plant, spec.model, genome, data.get("experiment"), data.get("run"), data.get("seed"),
                      data.get("evaluation"))
    except ValueError as exc:
        raise ValueError(f"{what}: {exc}") from None
