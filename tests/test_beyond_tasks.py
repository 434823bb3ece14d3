"""Tasks beyond the thesis, by hand: Gruau's damping fitness for pole balancing and the acrobot handstand
(plants/cartpole.py, plants/acrobot.py; the rollouts are twin-tested in tests/test_controllers.py)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from benchmarks import acrobot_lqr
from plants import acrobot, cartpole
from plants.kinds import STATUS_FAILED, STATUS_GOAL, STATUS_TIMEOUT
from plants.registry import build_task
from protocol.spec import parse_spec


def task_of(plant: dict):
    return build_task(parse_spec({"plant": plant, "model": {"name": "imro"}}).plant)


# ---- damping fitness ----------------------------------------------------------------------------------------
def damping_state(swings: list[float]) -> np.ndarray:
    """A double-pole state (at the origin) whose window recorded ``swings``, one per balanced step."""
    task = task_of({"name": "double-pole", "velocities": False, "fitness": "damping"})
    state = task.fixed_start.copy()
    state[:6] = 0.0
    for v in swings:
        state[1] = v            # |x'| is the whole swing term
        status, reward = cartpole.check(state, 0, state.shape[0], task.params)
        assert (status, reward) == (STATUS_TIMEOUT, 1.0)
    return state, task


def test_damping_spec_adds_the_window_to_the_state():
    task = task_of({"name": "double-pole", "velocities": False, "fitness": "damping"})
    assert task.fixed_start.shape == (6 + cartpole.DAMPING_SLOTS,)
    assert task.fixed_start[2] == pytest.approx(math.radians(4.0))
    assert not task.fixed_start[6:].any()
    assert task_of({"name": "double-pole"}).fixed_start.shape == (6,)
    with pytest.raises(ValidationError, match="fitness"):
        task_of({"name": "double-pole", "fitness": "energy"})


def test_damping_fitness_hand_computed():
    swings = [0.5 + 0.01 * k for k in range(250)]          # 250 balanced steps
    state, task = damping_state(swings)
    assert state[6] == 250
    f = cartpole.damping_fitness(state, 6, False)
    window = swings[-100:]
    assert f == pytest.approx(0.1 * 250 / 1000 + 0.9 * 0.75 / sum(window), rel=1e-15)
    assert cartpole.damping_fitness(state, 6, True) == pytest.approx(f + 1e6, rel=1e-15)
    # the fitness the rollout asks for: failed (no bonus) and balanced throughout (the bonus)
    assert cartpole.fitness(STATUS_FAILED, 250, 0.0, 250.0, task.target, state, 0, 107, task.params)[0] == f
    assert cartpole.fitness(STATUS_TIMEOUT, 250, 0.0, 250.0, task.target, state, 0, 107, task.params)[0] > 1e6
    # without the window the fitness is the thesis's steps balanced
    assert cartpole.fitness(STATUS_FAILED, 250, 0.0, 250.0, task.target, state, 0, 6, task.params)[0] == 250.0


def test_damping_window_keeps_the_first_thousand_steps_only():
    swings = [1.0] * 900 + [2.0] * 100 + [50.0] * 300        # steps after 1,000 are not recorded
    state, _ = damping_state(swings)
    assert state[6] == 1000
    assert cartpole.damping_fitness(state, 6, False) == pytest.approx(0.1 + 0.9 * 0.75 / 200.0, rel=1e-15)


def test_damping_fitness_before_a_hundred_steps_and_its_cap():
    state, _ = damping_state([3.0] * 42)
    assert cartpole.damping_fitness(state, 6, False) == pytest.approx(42 / 10_000, rel=1e-15)
    still, _ = damping_state([0.0] * 100)                  # a window summing to zero: capped, not infinite
    assert cartpole.damping_fitness(still, 6, False) == cartpole.DAMPING_CAP


def test_failing_step_is_not_recorded():
    state, task = damping_state([1.0] * 10)
    state[0] = 3.0                                          # off the track
    assert cartpole.check(state, 0, state.shape[0], task.params) == (STATUS_FAILED, 0.0)
    assert state[6] == 10
    state[0] = 0.0                                          # back on it: the predicate records nothing
    assert not cartpole.failed(state, task.params)
    assert state[6] == 10


def test_damping_rules_success_and_steps():
    task = task_of({"name": "double-pole", "velocities": False, "fitness": "damping"})
    f = np.array([0.0042, 0.05, 1e6 + 0.1, -np.inf])
    assert task.solved(f).tolist() == [False, False, True, False]
    assert task.steps_of(f).tolist() == [42, -1, 100_000, 0]


# ---- acrobot handstand --------------------------------------------------------------------------------------
def handstand_task(**options):
    return task_of({"name": "acrobot", "task": "handstand", **options})


def test_upright_wraps_angles_and_uses_the_absolute_second_link():
    assert acrobot.upright(math.pi, 0.0, 0.3)
    assert acrobot.upright(3 * math.pi + 0.29, -0.5, 0.3)   # link 2 at 3 pi - 0.21: within 0.3
    assert acrobot.upright(-math.pi, 0.0, 0.3)
    assert not acrobot.upright(math.pi + 0.31, 0.0, 0.3)
    assert not acrobot.upright(math.pi, 0.31, 0.3)           # link 2 leans 0.31 rad
    assert not acrobot.upright(0.0, 0.0, 0.3)                # hanging


def test_handstand_counts_consecutive_upright_steps_until_the_hold():
    task = handstand_task(handstand_steps=3)
    assert task.fixed_start.tolist() == [0, 0, 0, 0, 0, 0, -2]
    state = task.fixed_start.copy()
    seq = [(math.pi, 0.0), (math.pi, 0.1), (2.0, 0.0), (math.pi, 0.0), (math.pi, 0.0)]
    out = [acrobot.check(_set(state, t1, t2), 0, 7, task.params) for t1, t2 in seq]
    assert out[:4] == [(STATUS_TIMEOUT, 1.0), (STATUS_TIMEOUT, 1.0), (STATUS_TIMEOUT, 0.0), (STATUS_TIMEOUT, 1.0)]
    assert out[4] == (STATUS_TIMEOUT, 1.0) and state[4] == 2 and state[5] == 2
    assert acrobot.check(_set(state, math.pi, 0.0), 0, 7, task.params) == (STATUS_GOAL, 1.0)
    assert state[6] == pytest.approx(2.0)                    # the highest tip: both links up
    f, status = acrobot.fitness(STATUS_GOAL, 6, 0.0, 5.0, task.target, state, 0, 7, task.params)
    assert (f, status) == (1e6 - 6, STATUS_GOAL)
    assert task.solved(np.array([f])).tolist() == [True] and task.steps_of(np.array([f])).tolist() == [6]


def test_handstand_fitness_without_success_is_the_longest_hold_and_the_tip():
    task = handstand_task()
    state = task.fixed_start.copy()
    state[5], state[6] = 7.0, 1.2
    f, status = acrobot.fitness(STATUS_TIMEOUT, 4000, 0.0, 9.0, task.target, state, 0, 7, task.params)
    assert (f, status) == (7.0 + 3.2 / 8.0, STATUS_TIMEOUT)
    assert task.solved(np.array([f, 1e6 - 4000])).tolist() == [False, True]
    assert task.steps_of(np.array([f])).tolist() == [4000]
    # the swing-up's rules are unchanged
    swing = task_of({"name": "acrobot"})
    assert swing.fixed_start.shape == (4,) and swing.solved(np.array([-300.0, -4000.0])).tolist() == [True, False]


def _set(state: np.ndarray, t1: float, t2: float) -> np.ndarray:
    state[0], state[1] = t1, t2
    return state


@pytest.mark.parametrize("torque, offset, held", [(1.0, 0.005, True), (1.0, 0.05, False), (4.0, 0.02, True)])
def test_lqr_holds_the_handstand_task_from_its_balance_region(torque, offset, held):
    """The task is feasible: an LQR on the 20 Hz plant with the task's bang-zero-bang torques completes the
    task's own success rule (400 upright steps, 0.3 rad) from an offset inside its balance region, and not
    from one outside it (benchmarks/acrobot_lqr.py's table)."""
    task = handstand_task(torque=torque)
    c = acrobot.consts(task.params)
    gain = acrobot_lqr.lqr_gain(*acrobot_lqr.linearise(c))
    state = task.fixed_start.copy()
    state[:4] = (math.pi + offset, -offset, 0.0, 0.0)
    status = STATUS_TIMEOUT
    for _ in range(task.max_steps):
        u = float(np.clip(-gain @ (state[:4] - acrobot_lqr.UPRIGHT), -torque, torque))
        tau = torque * round(u / torque)                   # the nearest of -T, 0, +T: the argmax outputs
        state[:4] = acrobot.rk4(state[0], state[1], state[2], state[3], tau, c)
        status, _ = acrobot.check(state, 0, 7, task.params)
        if status == STATUS_GOAL:
            break
    assert (status == STATUS_GOAL) == held
