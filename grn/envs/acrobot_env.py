"""Acrobot swing-up at 20 Hz (thesis §2.1.3, §6.4) on the compiled plant of plants/acrobot.py: Sutton's
equations, Table 2.4 constants, RK4 with two 0.025 s sub-steps per 0.05 s control step, velocities bounded to
[-4 pi, 4 pi] and [-9 pi, 9 pi], start hanging at rest.

Observation: [sin t1, cos t1, sin t2, cos t2, t1'/(4 pi), t2'/(9 pi)], all in [-1, 1].
Action: Discrete(3), the index of the winning output of the thesis's three-output controller: 0 = no torque,
1 = -1 N m, 2 = +1 N m (bang-zero-bang, §6.3.4).
Reward -1 per step before the goal (tip more than one link above the bar), 0 on it: the return is the
thesis's fitness, -(k - 1) for a goal at step k, -max_steps when the goal is never reached.
"""
from __future__ import annotations

import numpy as np
from gymnasium import spaces

from grn.envs.plant_env import PlantEnv, discrete_index, validated
from plants import acrobot
from protocol.spec import AcrobotSpec

TORQUES = (0.0, -1.0, 1.0)
"""Torque (N m) of each action, in the output order of the thesis's controllers."""


class AcrobotEnv(PlantEnv[int]):
    """The 20 Hz acrobot; an episode ends at the goal or after ``max_steps`` steps (4,000, §6.4)."""

    def __init__(self, max_steps: int = acrobot.MAX_STEPS, render_mode: str | None = None) -> None:
        super().__init__(validated(AcrobotSpec, "AcrobotEnv", name="acrobot", max_steps=max_steps),
                         spaces.Discrete(3), render_mode)

    def _state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        v1, v2 = self.task.params[acrobot.P_V1MAX], self.task.params[acrobot.P_V2MAX]
        return np.array([-np.inf, -np.inf, -v1, -v2]), np.array([np.inf, np.inf, v1, v2])

    def _control(self, action: int) -> float:
        return TORQUES[discrete_index(self.action_space, action)]
