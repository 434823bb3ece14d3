"""The compiled pendulum (plants/pendulum.py): Gymnasium's Pendulum-v1 step for step, its success threshold
against a hand-made swing-up controller, and an evolutionary run through the whole rollout path."""
from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from coordinator.experiment import run_one
from models.registry import build_model
from plants import pendulum
from plants.registry import build_task
from protocol.spec import parse_spec
from workers.evaluate import evaluate, trace


def _spec(**plant):
    return parse_spec({"seed": 3, "plant": {"name": "pendulum", **plant}, "model": {"name": "imro"},
                       "budget": {"evaluations": 400, "stop_at_success": False}})


def test_steps_and_rewards_are_gymnasiums_pendulum_v1():
    env = gym.make("Pendulum-v1").unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(5)
    for start in ([math.pi, 0.0], [0.3, -2.0], [-3.0, 7.9]):
        env.state = np.array(start, dtype=np.float64)
        ours = np.array([*start, 0.0])
        for u in rng.uniform(-2.5, 2.5, 60):   # beyond the bound too: both clip to [-2, 2]
            _, reward, _, _, _ = env.step(np.array([u], dtype=np.float64))
            r = pendulum.step(ours, u)
            np.testing.assert_allclose(ours[:2], env.state, rtol=0, atol=1e-12)
            assert r == pytest.approx(float(reward), rel=0, abs=1e-12)


def _swing_up(state: np.ndarray) -> float:
    """Energy pumping (dE/dt = 3 u theta') until near the top, then linear feedback (poles at -5, -5)."""
    th = pendulum.angle_normalize(state[0])
    w = state[1]
    if abs(th) < 0.8:
        return max(-2.0, min(2.0, -13.3 * th - 3.3 * w))
    energy = 0.5 * w * w - 15.0 * (1.0 - math.cos(th))
    u = 2.0 if w >= 0 else -2.0
    return -u if energy > 0 else u


def test_success_threshold_separates_swinging_up_and_holding_from_failing():
    task = build_task(_spec().plant)
    state, ret = task.fixed_start.copy(), 0.0
    for _ in range(task.max_steps):
        ret += pendulum.step(state, _swing_up(state))
    assert ret == pytest.approx(-372.0, abs=0.5)
    assert abs(pendulum.angle_normalize(state[0])) < 1e-6
    hanging = task.fixed_start.copy()
    still = sum(pendulum.step(hanging, 0.0) for _ in range(task.max_steps))
    assert still == pytest.approx(-200 * math.pi ** 2, rel=1e-12)
    assert task.solved(np.array([ret, still])).tolist() == [True, False]


def test_rollout_fitness_is_the_sum_of_the_traced_rewards():
    spec = _spec()
    task = build_task(spec.plant)
    model = build_model(spec.model, task.n_inputs, task.n_outputs, task.real_outputs)
    genomes = model.random(np.random.default_rng(1), 4)
    ev = evaluate(task, model, genomes, task.starts(spec.seed, 0, np.arange(4)))
    for g, f in zip(genomes, ev.fitness):
        rows, fitness, steps, _ = trace(task, model, g)
        assert (fitness, steps) == (f, 200)
        assert rows[:, -1].sum() == pytest.approx(f, rel=1e-12)
        assert rows[:, -2].min() >= -2.0 and rows[:, -2].max() <= 2.0   # torque within the bound


def test_random_starts_are_pendulum_v1_resets():
    task = build_task(_spec(start="random").plant)
    starts = task.starts(3, 0, np.arange(200))
    assert (np.abs(starts[:, 0]) <= math.pi).all() and (np.abs(starts[:, 1]) <= 1.0).all()
    assert (starts[:, 2] == 0).all() and len({tuple(s) for s in starts}) == 200


def test_evolution_improves_the_swing_up():
    spec = _spec()
    result = run_one(spec, 0, evaluate)
    first = result.curve[0][1]
    assert result.evaluations == 400
    assert result.best_fitness > first + 100   # a 400-evaluation IMRO run gains well over 100 of return
