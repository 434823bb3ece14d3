"""grn.envs: the thesis's plants as Gymnasium environments.

Each registered id is made and passes Gymnasium's env checker; a closed-loop episode of every variant, its
actions replayed through ``grn.simulate.replay_actions`` (what ``grn simulate --actions`` prints), gives the
same states to the last bit, the same observations and rewards, and ends at the same step; returns are the
thesis's fitness (steps balanced, -(k - 1) for a goal at step k); seeded resets are reproducible and random
starts lie in the thesis's ranges; bad actions, options and settings are refused in one line.
"""
from __future__ import annotations

import math
import warnings
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import grn.envs
from grn.envs import AcrobotEnv, DoublePoleEnv, MountainCarEnv, SinglePoleEnv
from grn.simulate import replay_actions, task_for
from plants import mountain_car
from plants.registry import RANDOM_START_RANGES, whitley_grid

INFINITE_BOUND_WARNINGS = {"A Box observation space minimum value is -infinity. This is probably too low.",
                           "A Box observation space maximum value is infinity. This is probably too high."}


def _balance(state: np.ndarray) -> int:
    """Push towards the side the pole falls to (keeps the single pole up for thousands of steps)."""
    return int(state[2] + 0.3 * state[3] + 0.1 * state[0] + 0.2 * state[1] > 0)


def _pattern(t: int) -> int:
    """A fixed +-1 pattern that lets the poles fall within some dozens of steps."""
    return int((t * 7) % 11 < 5)


def _plant_value(env: gym.Env, action) -> float:
    """The force (N) / torque / push an action means in the thesis (what ``grn simulate --actions`` takes)."""
    if isinstance(env.action_space, gym.spaces.Box):
        return float(np.clip(action[0], -1.0, 1.0)) * 10.0
    if env.action_space.n == 2:
        return 10.0 if action == 1 else -10.0
    return (0.0, -1.0, 1.0)[action]


def _episode(env: gym.Env, policy: Callable[[int, np.ndarray], object], seed: int, limit: int):
    """Run until the episode ends or ``limit`` steps; returns (start state, reset obs, actions, steps)."""
    obs, info = env.reset(seed=seed)
    start, first_obs = info["state"], obs
    state = info["state"]
    actions, steps = [], []
    for t in range(limit):
        action = policy(t, state)
        obs, reward, terminated, truncated, info = env.step(action)
        actions.append(action)
        steps.append((obs, reward, terminated, truncated, info["state"]))
        state = info["state"]
        if terminated or truncated:
            break
    return start, first_obs, actions, steps


def _bits(values) -> np.ndarray:
    return np.asarray(values, dtype=np.float64).view(np.uint64)


_rng = np.random.default_rng(7)
_REAL = [np.array([u]) for u in _rng.uniform(-1.2, 1.2, 2000)]  # some outside [-1, 1]: clipped like the thesis

CASES = {
    # name: (env id, make kwargs, spec dict for grn simulate, policy, seed, step limit, ends by failure or goal)
    "spb-1m": ("grn/SinglePole-v0", {}, {"name": "single-pole"}, lambda t, s: _pattern(t), 0, 500, True),
    "spb-0.5m-nv": ("grn/SinglePoleNoVelocities-v0", {"pole_length": 0.5},
                    {"name": "single-pole", "pole_length": 0.5, "velocities": False}, lambda t, s: _pattern(t), 0,
                    500, True),
    "spb-2m-balanced": ("grn/SinglePole-v0", {"pole_length": 2.0}, {"name": "single-pole", "pole_length": 2.0},
                        lambda t, s: _balance(s), 0, 400, False),
    "spb-real": ("grn/SinglePole-v0", {"output": "real"}, {"name": "single-pole", "output": "real"},
                 lambda t, s: _REAL[t], 0, 2000, True),
    "spb-random-start": ("grn/SinglePoleRandomStart-v0", {}, {"name": "single-pole", "start": "random"},
                         lambda t, s: _balance(s), 3, 400, False),
    "spb-unit-inputs": ("grn/SinglePole-v0", {"input_range": "unit"},
                        {"name": "single-pole", "input_range": "unit"}, lambda t, s: _pattern(t), 0, 500, True),
    "dpb": ("grn/DoublePole-v0", {}, {"name": "double-pole"}, lambda t, s: _pattern(t), 0, 500, True),
    "dpb-nv": ("grn/DoublePoleNoVelocities-v0", {}, {"name": "double-pole", "velocities": False},
               lambda t, s: 1 - _pattern(t), 0, 500, True),
    "acrobot-goal": ("grn/Acrobot20Hz-v0", {}, {"name": "acrobot"}, lambda t, s: 2 if s[3] > 0 else 1, 0, 4000,
                     True),
    "mountain-car-goal": ("grn/MountainCar-v0", {}, {"name": "mountain-car"},
                          lambda t, s: 2 if s[1] >= 0 else 1, 1, 1000, True),
}


@pytest.mark.parametrize("name", CASES)
def test_episode_is_the_grn_simulate_trajectory(name):
    env_id, kwargs, spec, policy, seed, limit, ends = CASES[name]
    env = gym.make(env_id, **kwargs)
    start, first_obs, actions, steps = _episode(env, policy, seed, limit)
    values = [_plant_value(env, a) for a in actions]
    rows = list(replay_actions(task_for(spec), values, start=start))
    assert len(rows) == len(steps)
    np.testing.assert_array_equal(_bits([r["state"] for r in rows]), _bits([s[4] for s in steps]))
    # grn simulate prints the observation the controller acted on: the env's previous one
    np.testing.assert_array_equal(_bits([r["observation"] for r in rows]),
                                  _bits([first_obs] + [s[0] for s in steps[:-1]]))
    assert [r["reward"] for r in rows] == [s[1] for s in steps]
    assert [r["done"] for r in rows] == [s[2] for s in steps]
    assert all(obs in env.observation_space for obs, *_ in steps)
    assert steps[-1][2] == ends  # failed / reached the goal, or still going at the step limit
    if not ends:
        assert len(steps) == limit


def test_registered_ids_and_limits():
    assert set(grn.envs.ENV_IDS) == {
        "grn/SinglePole-v0", "grn/SinglePoleNoVelocities-v0", "grn/SinglePoleRandomStart-v0", "grn/DoublePole-v0",
        "grn/DoublePoleNoVelocities-v0", "grn/Acrobot20Hz-v0", "grn/MountainCar-v0"}
    limits = {i: gym.spec(i).max_episode_steps for i in grn.envs.ENV_IDS}
    assert limits == {"grn/SinglePole-v0": 100_000, "grn/SinglePoleNoVelocities-v0": 100_000,
                      "grn/SinglePoleRandomStart-v0": 120_000, "grn/DoublePole-v0": 100_000,
                      "grn/DoublePoleNoVelocities-v0": 100_000, "grn/Acrobot20Hz-v0": 4000,
                      "grn/MountainCar-v0": 1000}
    for env_id, steps in limits.items():
        assert gym.make(env_id).unwrapped.max_steps == steps


@pytest.mark.parametrize("env_id, kwargs", [(i, {}) for i in grn.envs.ENV_IDS]
                         + [("grn/SinglePole-v0", {"output": "real"}),
                            ("grn/DoublePoleNoVelocities-v0", {"output": "real", "start": "random"})])
def test_check_env(env_id, kwargs):
    env = gym.make(env_id, **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    messages = {str(w.message).removeprefix("\x1b[33mWARN: ").removesuffix("\x1b[0m") for w in caught}
    unbounded = bool(np.isinf(env.observation_space.high).any())
    assert messages == (INFINITE_BOUND_WARNINGS if unbounded else set())
    assert unbounded == (env_id in ("grn/SinglePole-v0", "grn/SinglePoleRandomStart-v0", "grn/DoublePole-v0"))


def test_spaces():
    shapes = {"grn/SinglePole-v0": 4, "grn/SinglePoleNoVelocities-v0": 2, "grn/SinglePoleRandomStart-v0": 4,
              "grn/DoublePole-v0": 6, "grn/DoublePoleNoVelocities-v0": 3, "grn/Acrobot20Hz-v0": 6,
              "grn/MountainCar-v0": 2}
    for env_id, n in shapes.items():
        env = gym.make(env_id)
        assert env.observation_space.shape == (n,) and env.observation_space.dtype == np.float64
        assert env.action_space == gym.spaces.Discrete(3 if env_id.endswith(("Hz-v0", "Car-v0")) else 2)
    assert gym.make("grn/SinglePole-v0", output="real").action_space == gym.spaces.Box(-1.0, 1.0, (1,), np.float64)
    # failure limits are +-1 in the observation, the Box twice that for position and angles
    np.testing.assert_array_equal(SinglePoleEnv(velocities=False).observation_space.high, [2.0, 2.0])
    np.testing.assert_array_equal(SinglePoleEnv(velocities=False, input_range="unit").observation_space.low,
                                  [-0.5, -0.5])
    np.testing.assert_array_equal(AcrobotEnv().observation_space.high, np.ones(6))
    car = MountainCarEnv()
    np.testing.assert_array_equal(car.observation_space.low, [0.0, 0.0])
    np.testing.assert_array_equal(car.observation_space.high, [1.0, 1.0])


def test_bang_bang_actions_push_left_and_right():
    for action, sign in ((0, -1.0), (1, 1.0)):
        env = SinglePoleEnv()
        env.reset()
        _, _, _, _, info = env.step(action)
        assert np.sign(info["state"][1]) == sign  # the cart's velocity after one push
    assert grn.envs.TORQUES == grn.envs.PUSHES == (0.0, -1.0, 1.0)


def test_pole_return_is_the_steps_balanced():
    env = SinglePoleEnv()
    env.reset()
    rewards, t, terminated = [], 0, False
    while not terminated:
        _, reward, terminated, truncated, _ = env.step(_pattern(t))
        rewards.append(reward)
        t += 1
    assert rewards[-1] == 0.0 and set(rewards[:-1]) == {1.0}
    assert sum(rewards) == len(rewards) - 1  # the failing step earns nothing


def test_success_length_truncates_with_the_full_return():
    """The registered single pole, balanced by a simple rule, is truncated at 100,000 steps with return 100,000:
    a thesis success (about a second of stepping)."""
    env = gym.make("grn/SinglePole-v0")
    _, info = env.reset(seed=0)
    state, total, steps = info["state"], 0.0, 0
    while True:
        _, reward, terminated, truncated, info = env.step(_balance(state))
        state, total, steps = info["state"], total + reward, steps + 1
        if terminated or truncated:
            break
    assert (steps, total, terminated, truncated) == (100_000, 100_000.0, False, True)


def test_unwrapped_env_truncates_at_its_own_limit():
    env = SinglePoleEnv(success_steps=50)
    env.reset()
    out = [env.step(_balance(env.state)) for _ in range(50)]
    assert [o[3] for o in out] == [False] * 49 + [True] and not any(o[2] for o in out)
    car = MountainCarEnv(max_steps=5)
    car.reset(options={"state": [-0.5, 0.0]})  # the valley floor: no goal within 5 steps
    out = [car.step(0) for _ in range(5)]
    assert sum(o[1] for o in out) == -5.0 and out[-1][3] and not out[-1][2]


def test_goal_return_is_the_thesis_fitness():
    env = MountainCarEnv()
    env.reset(options={"state": [0.45, 0.06]})  # one step from the goal
    _, reward, terminated, truncated, _ = env.step(2)
    assert (reward, terminated, truncated) == (0.0, True, False)  # goal at step 1: fitness -(1 - 1) = 0
    _, _, _, steps = _episode(gym.make("grn/Acrobot20Hz-v0"), CASES["acrobot-goal"][3], 0, 4000)
    assert steps[-1][2] and sum(s[1] for s in steps) == -(len(steps) - 1)


def test_fixed_starts_ignore_the_seed():
    for seed in (0, 1):
        _, info = DoublePoleEnv().reset(seed=seed)
        np.testing.assert_array_equal(info["state"], [0.0, 0.0, math.radians(4.0), 0.0, 0.0, 0.0])
        _, info = AcrobotEnv().reset(seed=seed)
        np.testing.assert_array_equal(info["state"], np.zeros(4))


def test_random_starts_are_seeded_and_in_the_thesis_ranges():
    env = gym.make("grn/SinglePoleRandomStart-v0")
    starts = np.array([env.reset(seed=s)[1]["state"] for s in range(200)])
    again = np.array([env.reset(seed=s)[1]["state"] for s in range(200)])
    np.testing.assert_array_equal(starts, again)
    assert len(np.unique(starts[:, 0])) == 200
    (x0, x1), (v0, v1), (t0, t1), (w0, w1) = RANDOM_START_RANGES
    lo = np.array([x0, v0, math.radians(t0), math.radians(w0)])
    hi = np.array([x1, v1, math.radians(t1), math.radians(w1)])
    assert ((starts >= lo) & (starts <= hi)).all()
    assert (starts.min(axis=0) < lo + 0.1 * (hi - lo)).all() and (starts.max(axis=0) > hi - 0.1 * (hi - lo)).all()
    car = gym.make("grn/MountainCar-v0")
    cars = np.array([car.reset(seed=s)[1]["state"] for s in range(200)])
    assert (cars[:, 0] >= mountain_car.X_MIN).all() and (cars[:, 0] <= mountain_car.X_MAX).all()
    assert (np.abs(cars[:, 1]) <= mountain_car.V_MAX).all() and len(np.unique(cars[:, 1])) == 200
    # an unseeded reset continues the seeded stream
    env.reset(seed=5)
    follow = env.reset()[1]["state"]
    env.reset(seed=5)
    np.testing.assert_array_equal(env.reset()[1]["state"], follow)


def test_start_from_a_given_state():
    grid = whitley_grid(1)
    env = SinglePoleEnv(start="random")
    obs, info = env.reset(seed=0, options={"state": grid[7]})
    np.testing.assert_array_equal(info["state"], grid[7])
    np.testing.assert_array_equal(obs, grid[7] * [1 / 2.4, 1 / 6, 1 / math.radians(12), 1 / 6])


@pytest.mark.parametrize("options, match", [
    ({"state": [0.0, 0.0]}, r"expected 4 finite numbers"),
    ({"state": [0.0, 0.0, float("nan"), 0.0]}, r"expected 4 finite numbers"),
    ({"state": ["a", 0, 0, 0]}, r"expected 4 finite numbers"),
    ({"state": [10.0, 0.0, 0.0, 0.0]}, r"outside the observation space"),
    ({"start": [0.0, 0.0, 0.0, 0.0]}, r"unknown key 'start'"),
])
def test_bad_reset_options(options, match):
    with pytest.raises(ValueError, match=match):
        SinglePoleEnv().reset(options=options)


def test_bad_actions():
    env = SinglePoleEnv()
    env.reset()
    for bad in (2, -1, 0.5, "left"):
        with pytest.raises(ValueError, match=r"is not in Discrete\(2\)"):
            env.step(bad)
    real = SinglePoleEnv(output="real")
    real.reset()
    for bad in (np.array([np.nan]), "x", np.array([0.1, 0.2])):
        with pytest.raises(ValueError, match=r"expected one finite number"):
            real.step(bad)
    with pytest.raises(ValueError, match=r"is not in Discrete\(3\)"):
        AcrobotEnv().step(3)


def test_real_actions_are_clipped():
    a, b = SinglePoleEnv(output="real"), SinglePoleEnv(output="real")
    a.reset()
    b.reset()
    np.testing.assert_array_equal(a.step(np.array([5.0]))[4]["state"], b.step(np.array([1.0]))[4]["state"])
    np.testing.assert_array_equal(a.step(-3.0)[4]["state"], b.step(np.array([-1.0]))[4]["state"])


@pytest.mark.parametrize("make, match", [
    (lambda: gym.make("grn/SinglePole-v0", pole_length=-1.0), r"SinglePoleEnv: pole_length: must be > 0"),
    (lambda: gym.make("grn/DoublePole-v0", output="softmax"), r"DoublePoleEnv: output: expected"),
    (lambda: AcrobotEnv(max_steps=0), r"AcrobotEnv: max_steps: must be > 0"),
    (lambda: MountainCarEnv(render_mode="human"), r"do not render"),
])
def test_bad_settings_are_one_line(make, match):
    with pytest.raises(ValueError, match=match) as err:
        make()
    assert "\n" not in str(err.value)


def test_make_imports_the_package_on_the_way():
    env = gym.make("grn.envs:grn/MountainCar-v0")
    assert isinstance(env.unwrapped, MountainCarEnv)


def test_non_finite_state_terminates():
    env = SinglePoleEnv()
    env.reset(options={"state": [0.0, 1e308, 0.0, 0.0]})  # finite, but the next position overflows
    _, reward, terminated, truncated, info = env.step(1)
    assert (reward, terminated, truncated, info["error"]) == (0.0, True, False, "non-finite plant state")
    assert not np.isfinite(info["state"]).all()
