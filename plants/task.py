"""The task a rollout runs: the plant's arrays, its start states, and success as a function of fitness."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Rules:
    """The Python side of a plant: random start states and what counts as solved.

    - ``draw_start(task, rng)``: one random start state (used when ``task.random_start``);
    - ``solved(task, fitness)``: bool[N], success as a function of fitness alone;
    - ``steps_of(task, fitness)``: int64[N], the control steps of evaluations with these fitnesses;
    - ``grid_solved(task, steps, status)``: bool[N], which generalisation-grid rows pass (None: no grid).
    """

    draw_start: Callable[[Task, np.random.Generator], np.ndarray]
    solved: Callable[[Task, np.ndarray], np.ndarray]
    steps_of: Callable[[Task, np.ndarray], np.ndarray]
    grid_solved: Callable[[Task, np.ndarray, np.ndarray], np.ndarray] | None = None


@dataclass(frozen=True, eq=False)
class Task:
    """Everything a worker needs to evaluate genomes on one plant configuration (built by the plant module's
    ``build_task``; ``rules`` are its start-state and success rules)."""

    plant: int
    params: np.ndarray
    obs_spec: np.ndarray
    action_mode: int
    n_inputs: int
    n_outputs: int
    real_outputs: bool
    max_steps: int
    fixed_start: np.ndarray
    random_start: bool
    target: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    grid: np.ndarray | None = None
    grid_steps: int = 0
    rules: Rules | None = None

    @property
    def deterministic(self) -> bool:
        """Same genome, same fitness: elites need no re-evaluation."""
        return not self.random_start

    def starts(self, seed: int, run: int, indices: np.ndarray) -> np.ndarray:
        """Start states float64[len(indices), S] for the given evaluation indices: a pure function of (seed,
        run, evaluation index), each random one drawn from ``SeedSequence([seed, run, index])``."""
        out = self.fixed_start[None, :].repeat(len(indices), axis=0)
        if self.random_start:
            for row, idx in enumerate(indices):
                rng = np.random.default_rng(np.random.SeedSequence([seed, run, int(idx)]))
                out[row] = self.rules.draw_start(self, rng)
        return out

    def solved(self, fitness: np.ndarray) -> np.ndarray:
        """bool[N]: which evaluations solve the task (a function of fitness alone; see the plant module)."""
        return self.rules.solved(self, np.asarray(fitness, dtype=np.float64))

    def steps_of(self, fitness: np.ndarray) -> np.ndarray:
        """Control steps of an evaluation with this fitness (the trajectory length for goal tasks)."""
        return self.rules.steps_of(self, np.asarray(fitness, dtype=np.float64))

    def grid_solved(self, steps: np.ndarray, status: np.ndarray) -> np.ndarray:
        """bool[N]: which generalisation-grid rows pass the plant's grid test."""
        if self.rules is None or self.rules.grid_solved is None:
            raise ValueError("this task has no generalisation grid")
        return self.rules.grid_solved(self, np.asarray(steps), np.asarray(status))
