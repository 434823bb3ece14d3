"""Mountain car (thesis §2.1.4, §7.4) on the compiled plant of plants/mountain_car.py: Sutton and Barto's
dynamics, x in [-1.2, 0.5], v in [-0.07, 0.07], the velocity reset to 0 at the left wall.

Start: uniform over both ranges at every reset (each thesis evaluation draws its own).
Observation: [(x + 1.2) / 1.7, (v + 0.07) / 0.14], both in [0, 1].
Action: Discrete(3), the index of the winning output of the thesis's three-output controller: 0 = no push,
1 = push left (-1), 2 = push right (+1).
Reward -1 per step before the goal (x >= 0.5), 0 on it: the return is the thesis's fitness, -(k - 1) for a
goal at step k, -max_steps when the goal is never reached.
"""
from __future__ import annotations

import numpy as np
from gymnasium import spaces

from grn.envs.plant_env import PlantEnv, discrete_index, validated
from plants import mountain_car
from protocol.spec import MountainCarSpec

PUSHES = (0.0, -1.0, 1.0)
"""Engine action a_t of each action, in the output order of the thesis's controllers."""


class MountainCarEnv(PlantEnv[int]):
    """Mountain car from a random start; an episode ends at the goal or after ``max_steps`` (1,000) steps."""

    def __init__(self, max_steps: int = mountain_car.MAX_STEPS, render_mode: str | None = None) -> None:
        super().__init__(validated(MountainCarSpec, "MountainCarEnv", name="mountain-car", max_steps=max_steps),
                         spaces.Discrete(3), render_mode)

    def _state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return (np.array([mountain_car.X_MIN, -mountain_car.V_MAX]),
                np.array([mountain_car.X_MAX, mountain_car.V_MAX]))

    def _control(self, action: int) -> float:
        return PUSHES[discrete_index(self.action_space, action)]
