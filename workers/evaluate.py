"""evaluate(...) -> fitness: the pure, bus-free side of a worker (compiled rollouts over a batch)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models.registry import Model
from plants.kinds import PLANT_CARTPOLE, STATUS_FAILED, STATUS_GOAL, STATUS_NAMES, STATUS_NAN
from plants.gymnasium_plant import GymTask
from plants.registry import Task
from workers.rollout import TRACE_EXTRA, rollout, rollout_batch

__all__ = ["Evaluation", "evaluate", "generalisation", "trace"]


@dataclass(frozen=True)
class Evaluation:
    """Per genome: fitness (maximised; -inf on a non-finite state), steps run, status code, success."""

    fitness: np.ndarray
    steps: np.ndarray
    status: np.ndarray
    success: np.ndarray

    def reasons(self) -> list[str | None]:
        """Why an evaluation was void (None where it was not)."""
        return [STATUS_NAMES[s] if s == STATUS_NAN else None for s in self.status]


def evaluate(task: Task, model: Model, genomes: np.ndarray, starts: np.ndarray,
             seeds: np.ndarray | None = None) -> Evaluation:
    """Evaluate float64[B, G] genomes from float64[B, S] start states, with random-stream seeds int64[B] >= 0
    (default 0; only stochastic models use them). Raises ValueError on bad shapes."""
    genomes = np.ascontiguousarray(genomes, dtype=np.float64)
    starts = np.ascontiguousarray(starts, dtype=np.float64)
    if genomes.ndim != 2 or genomes.shape[1] != model.layout.size:
        raise ValueError(f"genomes must be float64[B, {model.layout.size}], got {genomes.shape}")
    if starts.shape != (genomes.shape[0], task.fixed_start.shape[0]):
        raise ValueError(f"starts must be float64[{genomes.shape[0]}, {task.fixed_start.shape[0]}], got {starts.shape}")
    seeds = np.zeros(genomes.shape[0], dtype=np.int64) if seeds is None else np.ascontiguousarray(seeds, np.int64)
    if seeds.shape != (genomes.shape[0],) or (seeds < 0).any():
        raise ValueError(f"seeds must be int64[{genomes.shape[0]}] >= 0, got shape {seeds.shape}")
    if isinstance(task, GymTask):   # a Gymnasium environment, stepped in Python
        from workers.gym_rollout import evaluate_gym   # a cycle: gym_rollout builds on Evaluation
        return evaluate_gym(task, model, genomes, starts, seeds)
    fitness, steps, status = rollout_batch(model.kind, genomes, model.dims, task.plant, task.params, task.obs_spec,
                                           task.action_mode, starts, task.max_steps, task.target, seeds)
    # a genome with NaN parameters gives NaN outputs; whatever the plant then does, the evaluation is void
    bad = ~np.isfinite(genomes).all(axis=1)
    fitness[bad] = -np.inf
    status[bad] = STATUS_NAN
    return Evaluation(fitness, steps, status, task.solved(fitness))


def generalisation(task: Task, model: Model, genome: np.ndarray, seed: int = 0) -> dict:
    """Run the task's generalisation grid (§7.3: 625 states x 1,000 steps; §7.4: 10 x 10 states x 1,000
    steps). Score = number of grid states solved (balanced for all steps / goal reached). A stochastic model
    draws grid state k's stream from ``seed + k``."""
    if task.grid is None:
        raise ValueError("this task has no generalisation grid")
    grid = task.grid
    genomes = np.repeat(genome[None, :], grid.shape[0], axis=0)
    seeds = seed + np.arange(grid.shape[0], dtype=np.int64)
    fitness, steps, status = rollout_batch(model.kind, genomes, model.dims, task.plant, task.params, task.obs_spec,
                                           task.action_mode, grid, task.grid_steps, task.target, seeds)
    solved = steps >= task.grid_steps if task.plant == PLANT_CARTPOLE else status == STATUS_GOAL
    lengths = steps[solved]
    return {"score": int(solved.sum()), "states": int(grid.shape[0]),
            "mean_length": float(lengths.mean()) if lengths.size else None,
            "solved": solved.astype(int).tolist(), "steps": steps.tolist()}


def trace(task: Task, model: Model, genome: np.ndarray, start: np.ndarray | None = None,
          max_steps: int | None = None, seed: int = 0) -> tuple[np.ndarray, float, int, int]:
    """Record one rollout: float64[steps, S + n_obs + 2] rows of (state, observation, action, reward)."""
    if isinstance(task, GymTask):
        from workers.gym_rollout import trace_gym   # a cycle, as in evaluate
        return trace_gym(task, model, genome, start, max_steps, seed)
    n = max_steps or task.max_steps
    s0 = task.fixed_start if start is None else np.asarray(start, dtype=np.float64)
    buf = np.zeros((n, s0.shape[0] + task.obs_spec.shape[0] + TRACE_EXTRA))
    f, steps, status = rollout(model.kind, np.ascontiguousarray(genome, dtype=np.float64), model.dims, task.plant,
                               task.params, task.obs_spec, task.action_mode, s0, n, task.target, buf, seed)
    return buf[:steps + 1 if status == STATUS_FAILED else steps], f, steps, status
