"""Single and double pole balancing (thesis §2.1.2, §4.4, §7.2, §7.3) on the compiled cart-pole of
plants/cartpole.py: RK4, two 0.01 s sub-steps per 0.02 s control step, Table 2.2 constants.

Observation: Tables 4.1-4.4 (x/2.4, x'/6, theta/limit, theta'/6 or /24), so the failure limits are +-1.
Its Box bounds position and angles at twice the failure limits (as Gymnasium's CartPole): the observation
of the failing step, just past a limit, still lies inside; velocities are unbounded.
Action: bang-bang Discrete(2), 0 = push left (-10 N), 1 = push right (+10 N); or, with ``output="real"``,
Box([-1], [1]) times 10 N (values outside are clipped, as the thesis clips real outputs, §7.2).
Reward +1 per step balanced, 0 for the failing step: the return is the thesis's fitness (steps balanced).
"""
from __future__ import annotations

import numpy as np
from gymnasium import spaces

from grn.envs.plant_env import PlantEnv, discrete_index, unit_value, validated
from plants import cartpole
from protocol.spec import PoleSpec


class PoleEnv(PlantEnv[int | np.ndarray]):
    """A cart with one or two poles, configured by a :class:`protocol.spec.PoleSpec`."""

    def __init__(self, plant: PoleSpec, render_mode: str | None = None) -> None:
        action_space: spaces.Space = (spaces.Box(-1.0, 1.0, (1,), dtype=np.float64) if plant.output == "real"
                                      else spaces.Discrete(2))
        super().__init__(plant, action_space, render_mode)
        self.force = float(self.task.params[cartpole.P_FORCE])

    def _state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        params = self.task.params
        high = np.full(2 + 2 * int(params[cartpole.P_NPOLES]), np.inf)
        high[0] = 2.0 * params[cartpole.P_TRACK]
        high[2::2] = 2.0 * params[cartpole.P_ANGLE]
        return -high, high

    def _control(self, action: int | np.ndarray) -> float:
        if isinstance(self.action_space, spaces.Discrete):
            return self.force if discrete_index(self.action_space, action) == 1 else -self.force
        return unit_value(action) * self.force


class SinglePoleEnv(PoleEnv):
    """Single pole balancing: a pole of full length ``pole_length`` (m; the thesis: 0.5, 1 or 2), failure at
    12 deg or 2.4 m. ``start="random"`` draws x, x', theta, theta' from the §7.3 ranges at every reset; the
    episode limit ``success_steps`` defaults to 100,000 (120,000 with random starts, §7.3)."""

    def __init__(self, pole_length: float = 1.0, velocities: bool = True, output: str = "bang-bang",
                 start: str = "fixed", input_range: str = "symmetric", success_steps: int | None = None,
                 render_mode: str | None = None) -> None:
        super().__init__(validated(PoleSpec, "SinglePoleEnv", name="single-pole", pole_length=pole_length,
                                   velocities=velocities, output=output, start=start, input_range=input_range,
                                   success_steps=success_steps), render_mode)


class DoublePoleEnv(PoleEnv):
    """Double pole balancing: 1 m and 0.1 m poles, the long one starting at 4 deg, failure at 36 deg or 2.4 m;
    ``success_steps`` defaults to 100,000 (120,000 with random starts)."""

    def __init__(self, velocities: bool = True, output: str = "bang-bang", start: str = "fixed",
                 input_range: str = "symmetric", success_steps: int | None = None,
                 render_mode: str | None = None) -> None:
        super().__init__(validated(PoleSpec, "DoublePoleEnv", name="double-pole", velocities=velocities,
                                   output=output, start=start, input_range=input_range,
                                   success_steps=success_steps), render_mode)
