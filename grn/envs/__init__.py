"""The thesis's plants as Gymnasium environments (docs/gymnasium-envs.md). Importing this package registers
them under the ``grn/`` namespace:

    import gymnasium as gym
    import grn.envs
    env = gym.make("grn/SinglePole-v0", pole_length=0.5)

(``gym.make("grn.envs:grn/SinglePole-v0")`` imports it on the way.) The dynamics are the compiled plant
functions of plants/*.py, so an episode is step for step the trajectory ``grn simulate`` prints.
"""
from __future__ import annotations

try:
    import gymnasium
except ModuleNotFoundError:
    raise ModuleNotFoundError("grn.envs needs gymnasium: pip install 'grn-control[gym]'") from None

from grn.envs.acrobot_env import TORQUES, AcrobotEnv
from grn.envs.mountain_car_env import PUSHES, MountainCarEnv
from grn.envs.plant_env import PlantEnv
from grn.envs.pole_env import DoublePoleEnv, PoleEnv, SinglePoleEnv
from protocol.spec import AcrobotSpec, MountainCarSpec, PoleSpec

__all__ = ["ENV_IDS", "PlantEnv", "PoleEnv", "SinglePoleEnv", "DoublePoleEnv", "AcrobotEnv", "MountainCarEnv",
           "TORQUES", "PUSHES"]

_FIXED = PoleSpec(name="single-pole").steps                  # 100,000: the success length (§2.1.2)
_RANDOM = PoleSpec(name="single-pole", start="random").steps  # 120,000 with random starts (§7.3)
_ACROBOT = AcrobotSpec(name="acrobot").max_steps              # 4,000 (§6.4)
_MOUNTAIN_CAR = MountainCarSpec(name="mountain-car").max_steps  # 1,000 (§2.1.4)

# id: (class, default kwargs, max_episode_steps, reward_threshold = the return of a success)
_ENVS: dict[str, tuple[type[PlantEnv], dict, int, float]] = {
    "grn/SinglePole-v0": (SinglePoleEnv, {}, _FIXED, _FIXED),
    "grn/SinglePoleNoVelocities-v0": (SinglePoleEnv, {"velocities": False}, _FIXED, _FIXED),
    "grn/SinglePoleRandomStart-v0": (SinglePoleEnv, {"start": "random"}, _RANDOM, _RANDOM),
    "grn/DoublePole-v0": (DoublePoleEnv, {}, _FIXED, _FIXED),
    "grn/DoublePoleNoVelocities-v0": (DoublePoleEnv, {"velocities": False}, _FIXED, _FIXED),
    "grn/Acrobot20Hz-v0": (AcrobotEnv, {}, _ACROBOT, -(_ACROBOT - 1)),
    "grn/MountainCar-v0": (MountainCarEnv, {}, _MOUNTAIN_CAR, -(_MOUNTAIN_CAR - 1)),
}

ENV_IDS: tuple[str, ...] = tuple(_ENVS)
"""The registered ids."""

for _id, (_cls, _kwargs, _steps, _threshold) in _ENVS.items():
    gymnasium.register(id=_id, entry_point=f"{_cls.__module__}:{_cls.__name__}", kwargs=_kwargs,
                       max_episode_steps=_steps, reward_threshold=_threshold)
