"""The task a rollout runs: the plant's arrays, its start states, and success as a function of fitness."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from plants import mountain_car
from plants.kinds import ACTION_PI_BITS, PLANT_CARTPOLE, PLANT_MOUNTAIN_CAR, PLANT_PATTERN, PLANT_PI


# §7.3 random start ranges for a cart-pole: x (m), x' (m/s), theta (deg), theta' (deg/s, as printed).
RANDOM_START_RANGES = ((-2.4, 2.4), (-1.0, 1.0), (-12.0, 12.0), (-1.5, 1.5))


@dataclass(frozen=True, eq=False)
class Task:
    """Everything a worker needs to evaluate genomes on one plant configuration."""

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

    @property
    def deterministic(self) -> bool:
        """Same genome, same fitness: elites need no re-evaluation."""
        return not self.random_start

    def starts(self, seed: int, run: int, indices: np.ndarray) -> np.ndarray:
        """Start states float64[len(indices), S] for the given evaluation indices."""
        out = np.repeat(self.fixed_start[None, :], len(indices), axis=0)
        if self.random_start:
            for row, idx in enumerate(indices):
                rng = np.random.default_rng(np.random.SeedSequence([seed, run, int(idx)]))
                out[row] = self._draw(rng)
        return out

    def _draw(self, rng: np.random.Generator) -> np.ndarray:
        if self.plant == PLANT_MOUNTAIN_CAR:
            return np.array([rng.uniform(mountain_car.X_MIN, mountain_car.X_MAX),
                             rng.uniform(-mountain_car.V_MAX, mountain_car.V_MAX)])
        s = self.fixed_start.copy()
        (x0, x1), (v0, v1), (t0, t1), (w0, w1) = RANDOM_START_RANGES
        s[0] = rng.uniform(x0, x1)
        s[1] = rng.uniform(v0, v1)
        s[2] = math.radians(rng.uniform(t0, t1))
        s[3] = math.radians(rng.uniform(w0, w1))
        return s

    def solved(self, fitness: np.ndarray) -> np.ndarray:
        """Success is a function of fitness alone: balanced ``max_steps`` steps; every pattern activation
        matched; goal reached (fitness -(k - 1) for a goal at step k, -max_steps when never reached)."""
        fitness = np.asarray(fitness, dtype=np.float64)
        if self.plant == PLANT_CARTPOLE:
            return fitness >= self.max_steps
        if self.plant == PLANT_PATTERN:
            return fitness >= self.target.size
        if self.plant == PLANT_PI:  # all bits right; the series never "succeeds" (it is minimised to the end)
            return fitness >= (self.target.size if self.action_mode == ACTION_PI_BITS else np.inf)
        return np.isfinite(fitness) & (fitness > -self.max_steps)

    def steps_of(self, fitness: np.ndarray) -> np.ndarray:
        """Control steps of an evaluation with this fitness (the trajectory length for goal tasks)."""
        fitness = np.asarray(fitness, dtype=np.float64)
        if self.plant == PLANT_CARTPOLE:
            return np.where(np.isfinite(fitness), fitness, 0).astype(np.int64)
        if self.plant == PLANT_PATTERN or self.plant == PLANT_PI:
            return np.full(fitness.shape, self.max_steps, dtype=np.int64)
        return np.where(self.solved(fitness), 1 - np.where(np.isfinite(fitness), fitness, 0),
                        self.max_steps).astype(np.int64)
