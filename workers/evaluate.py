"""evaluate(...) -> fitness: the pure, bus-free side of a worker (compiled rollouts over a batch)."""
from __future__ import annotations

import numpy as np

from models.registry import Model
from plants.gymnasium_plant import GymTask
from plants.kinds import STATUS_FAILED, STATUS_NAN
from plants.registry import Task
from workers.evaluation import Evaluation
from workers.gym_rollout import evaluate_gym, trace_gym
from workers.rollout import TRACE_EXTRA, rollout, rollout_batch

__all__ = ["Evaluation", "evaluate", "generalisation", "grid_inputs", "grid_rows", "grid_summary", "trace"]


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
        return evaluate_gym(task, model, genomes, starts, seeds)
    fitness, steps, status = rollout_batch(model.kind, genomes, model.dims, task.plant, task.params, task.obs_spec,
                                           task.action_mode, starts, task.max_steps, task.target, seeds)
    # a genome with NaN parameters gives NaN outputs; whatever the plant then does, the evaluation is void
    bad = ~np.isfinite(genomes).all(axis=1)
    fitness[bad] = -np.inf
    status[bad] = STATUS_NAN
    return Evaluation(fitness, steps, status, task.solved(fitness))


def grid_inputs(task: Task, genome: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rows of the task's generalisation grid for one controller: genomes float64[N, G] (``genome`` on every
    row), starts float64[N, S] (the grid states) and random-stream seeds int64[N] (``seed + k`` for state k)."""
    if task.grid is None:
        raise ValueError("this task has no generalisation grid")
    n = task.grid.shape[0]
    genomes = np.repeat(np.asarray(genome, dtype=np.float64)[None, :], n, axis=0)
    return genomes, np.array(task.grid, dtype=np.float64), seed + np.arange(n, dtype=np.int64)


def grid_rows(task: Task, model: Model, genomes: np.ndarray, starts: np.ndarray, seeds: np.ndarray,
              max_steps: int | None = None) -> Evaluation:
    """Rollouts of generalisation-grid rows (any subset of :func:`grid_inputs`' rows) for ``max_steps`` steps
    (default the task's ``grid_steps``); ``success`` is the plant's grid test (``Task.grid_solved``). A worker
    runs these for a grid work item. Raises ValueError on bad shapes or a task without a grid."""
    if task.grid is None:
        raise ValueError("this task has no generalisation grid")
    genomes = np.ascontiguousarray(genomes, dtype=np.float64)
    starts = np.ascontiguousarray(starts, dtype=np.float64)
    seeds = np.ascontiguousarray(seeds, dtype=np.int64)
    b = genomes.shape[0]
    if genomes.ndim != 2 or genomes.shape[1] != model.layout.size:
        raise ValueError(f"genomes must be float64[B, {model.layout.size}], got {genomes.shape}")
    if starts.shape != (b, task.grid.shape[1]):
        raise ValueError(f"starts must be float64[{b}, {task.grid.shape[1]}], got {starts.shape}")
    if seeds.shape != (b,) or (seeds < 0).any():
        raise ValueError(f"seeds must be int64[{b}] >= 0, got shape {seeds.shape}")
    steps_cap = task.grid_steps if max_steps is None else int(max_steps)
    fitness, steps, status = rollout_batch(model.kind, genomes, model.dims, task.plant, task.params, task.obs_spec,
                                           task.action_mode, starts, steps_cap, task.target, seeds)
    return Evaluation(fitness, steps, status, task.grid_solved(steps, status))


def grid_summary(task: Task, steps: np.ndarray, status: np.ndarray) -> dict:
    """The generalisation record of a controller from its grid rows' steps and status (all N rows, in grid
    order): score = states solved, states, mean_length (of the solved states' rollouts; None if none), and per
    state solved (0/1) and steps. Pure: the same dict in-process and from a worker's rows."""
    if task.grid is None:
        raise ValueError("this task has no generalisation grid")
    steps, status = np.asarray(steps, dtype=np.int64), np.asarray(status, dtype=np.int64)
    if steps.shape != (task.grid.shape[0],) or status.shape != steps.shape:
        raise ValueError(f"a grid summary needs the {task.grid.shape[0]} rows' steps and status, got shapes "
                         f"{steps.shape} and {status.shape}")
    solved = task.grid_solved(steps, status)
    lengths = steps[solved]
    return {"score": int(solved.sum()), "states": int(task.grid.shape[0]),
            "mean_length": float(lengths.mean()) if lengths.size else None,
            "solved": solved.astype(int).tolist(), "steps": steps.tolist()}


def generalisation(task: Task, model: Model, genome: np.ndarray, seed: int = 0) -> dict:
    """Run the task's generalisation grid (§7.3: 625 states x 1,000 steps; §7.4: 10 x 10 states x 1,000
    steps) in this process: :func:`grid_summary` of :func:`grid_rows` of :func:`grid_inputs`. Score = number
    of grid states solved. A stochastic model draws grid state k's stream from ``seed + k``."""
    genomes, starts, seeds = grid_inputs(task, genome, seed)
    ev = grid_rows(task, model, genomes, starts, seeds)
    return grid_summary(task, ev.steps, ev.status)


def trace(task: Task, model: Model, genome: np.ndarray, start: np.ndarray | None = None,
          max_steps: int | None = None, seed: int = 0) -> tuple[np.ndarray, float, int, int]:
    """Record one rollout: float64[steps, S + n_obs + 2] rows of (state, observation, action, reward)."""
    if isinstance(task, GymTask):
        return trace_gym(task, model, genome, start, max_steps, seed)
    n = max_steps or task.max_steps
    s0 = task.fixed_start if start is None else np.asarray(start, dtype=np.float64)
    buf = np.zeros((n, s0.shape[0] + task.obs_spec.shape[0] + TRACE_EXTRA))
    f, steps, status = rollout(model.kind, np.ascontiguousarray(genome, dtype=np.float64), model.dims, task.plant,
                               task.params, task.obs_spec, task.action_mode, s0, n, task.target, buf, seed)
    return buf[:steps + 1 if status == STATUS_FAILED else steps], f, steps, status
