"""Gymnasium environments as plants: spec checks, observation/action mappings, faults, determinism, a solve."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
from gymnasium import spaces  # noqa: E402

from coordinator.experiment import run_one  # noqa: E402
from grn.errors import SpecError  # noqa: E402
from grn.spec_input import as_spec  # noqa: E402
from plants import gymnasium_env  # noqa: E402
from plants.gymnasium_env import action_space, observation_range  # noqa: E402
from plants.gymnasium_plant import (  # noqa: E402
    GYM_ARGMAX,
    GYM_BANG_BANG,
    GYM_BOX,
    STATUS_ENV_ERROR,
    GymTask,
    action_layout,
    range_rows,
)
from plants.kinds import STATUS_NAN  # noqa: E402
from protocol.spec import load_spec  # noqa: E402
from workers.evaluate import evaluate  # noqa: E402
from workers.gym_rollout import Controller  # noqa: E402
from workers.setup import setup  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CARTPOLE = ROOT / "examples" / "gymnasium" / "cartpole.toml"
MODULE = __name__   # environments below are named "<this module>:Class" (module:Class entry points)


@pytest.fixture(autouse=True)
def _allow_this_module(monkeypatch):
    """This host's operator allows specs to import this module (as `--allow-import test_gym_plant` would)."""
    monkeypatch.setattr(gymnasium_env, "_allowed", gymnasium_env.allowed_imports() | {MODULE, "no_such_module"})


class _Toy(gym.Env):
    """A 2-d point the action pushes; reward 1 a step. Subclasses break it on purpose."""

    observation_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float64)
    action_space = spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = self.np_random.uniform(-0.5, 0.5, 2)
        self.t = 0
        return self.x.copy(), {}

    def step(self, action):
        self.t += 1
        self.x = np.clip(self.x + (0.1 if action else -0.1), -1, 1)
        return self.observation(), self.reward(), False, False, {}

    def observation(self):
        return self.x.copy()

    def reward(self):
        return 1.0


class RaisingEnv(_Toy):
    """Raises at step 5 of an episode whose start has x[0] > 0 (about half the evaluations)."""

    def step(self, action):
        if self.t == 4 and self.start_sign > 0:
            raise RuntimeError("boom")
        return super().step(action)

    def reset(self, *, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        self.start_sign = obs[0]
        return obs, info


class NanObservationEnv(_Toy):
    def observation(self):
        return np.array([math.nan, 0.0]) if self.t == 3 else self.x.copy()


class NanRewardEnv(_Toy):
    def reward(self):
        return math.nan if self.t == 2 else 1.0


class UnboundedEnv(_Toy):
    observation_space = spaces.Box(np.array([-1.0, -np.inf, -1.0]), np.array([1.0, np.inf, np.inf]), dtype=np.float64)


class BoxActionEnv(_Toy):
    action_space = spaces.Box(np.array([-2, 0], np.float32), np.array([2, 10], np.float32), dtype=np.float32)

    def step(self, action):
        assert action.shape == (2,) and action.dtype == np.float32
        return super().step(float(action[0]) > 0)


def _spec(plant: dict, model: str = "imro", **top):
    return as_spec({"plant": {"name": "gymnasium", **plant}, "model": {"name": model}, **top})


def _toy(cls: str, **plant) -> dict:
    return {"id": f"{MODULE}:{cls}", "max_episode_steps": 20, **plant}


def _grn(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "grn.cli", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=240)


# ---- spec checks -------------------------------------------------------------------------------------------
def test_unknown_id_is_a_one_line_error_at_spec_load(tmp_path):
    spec = tmp_path / "typo.toml"
    spec.write_text('[plant]\nname = "gymnasium"\nid = "CartPol-v1"\n[model]\nname = "imro"\n')
    proc = _grn("run", str(spec), "--workers", "0", "--db", str(tmp_path / "r.sqlite"))
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [
        f"{spec}: plant.id: unknown Gymnasium environment 'CartPol-v1' (did you mean CartPole-v1?); expected a "
        "registered id such as CartPole-v1, module:Env-v0 to import the package that registers it, or module:Class"]
    assert not (tmp_path / "r.sqlite").exists()


def test_infinite_bounds_without_scales_are_refused_naming_the_dimensions():
    with pytest.raises(SpecError) as err:
        _spec({"id": "CartPole-v1"})
    assert str(err.value) == ("invalid spec: plant: CartPole-v1: observation dimension(s) 1, 3 have infinite bounds: "
                              "give obs_scale (one number per dimension, s > 0 maps [-s, s]; 0 keeps the space's "
                              "bounds)")
    with pytest.raises(SpecError, match=r"observation dimension\(s\) 2 have infinite bounds"):
        _spec(_toy("UnboundedEnv", obs_scale=[0, 5, 0]))
    with pytest.raises(SpecError, match="obs_scale has 2 entries; the observation has 3 dimensions"):
        _spec(_toy("UnboundedEnv", obs_scale=[1, 5]))
    _spec(_toy("UnboundedEnv", obs_scale=[0, 5, 2]))   # every dimension now has a range


@pytest.mark.parametrize("plant, message", [
    ({"id": "no_such_module:Env-v0"}, "plant.id: no_such_module:Env-v0: cannot import module 'no_such_module'"),
    ({"id": f"{MODULE}:Missing"}, f"plant.id: {MODULE}:Missing: module '{MODULE}' neither registers 'Missing'"),
    ({"id": f"{MODULE}:RaisingEnv"}, f"plant: {MODULE}:RaisingEnv has no episode step limit: give "
                                     "max_episode_steps"),
    ({"id": "CartPole-v1", "obs_scale": [0, 3, 0, 3], "kwargs": {"bogus": 1}},
     "plant: CartPole-v1: cannot make the environment: TypeError: CartPoleEnv.__init__() got an unexpected"),
    ({"id": "Acrobot-v1", "action": "bang-bang"}, 'action = "bang-bang" needs Discrete(2) actions, not Discrete(3)'),
    ({"id": "Pendulum-v1", "action": "bang-bang"}, 'action = "bang-bang" needs Discrete(2) actions, not a Box'),
    ({"id": "CartPole-v1", "obs_scale": [0, -3, 0, 3]}, "plant.obs_scale.1: must be >= 0.0, got -3"),
])
def test_specs_that_cannot_be_built_are_one_line_errors(plant, message):
    with pytest.raises(SpecError) as err:
        _spec(plant)
    assert "\n" not in str(err.value)
    assert message in str(err.value)


# ---- mappings ----------------------------------------------------------------------------------------------
def test_observations_map_their_range_onto_the_input_range():
    space = spaces.Box(np.array([-2.0, 0.0, -np.inf]), np.array([2.0, 10.0, np.inf]), dtype=np.float64)
    for input_range, lo, hi in (("symmetric", -1.0, 1.0), ("unit", 0.0, 1.0)):
        rows = range_rows(*observation_range(space, [0, 0, 4]), input_range)
        assert rows[:, 1].tolist() == [0, 1, 2]
        ends = np.array([[-2.0, 0.0, -4.0], [2.0, 10.0, 4.0], [0.0, 5.0, 0.0]])
        mapped = ends * rows[:, 2] + rows[:, 3]
        np.testing.assert_allclose(mapped, [[lo] * 3, [hi] * 3, [(lo + hi) / 2] * 3], atol=1e-15)
    rows = range_rows(*observation_range(spaces.Discrete(5, start=-2), None), "symmetric")
    np.testing.assert_allclose(np.array([-2.0, 2.0]) * rows[0, 2] + rows[0, 3], [-1.0, 1.0])


def _outputs_after_step(ctl: Controller, obs) -> tuple:
    action = ctl.step(obs)
    return action, ctl.outputs.copy()


@pytest.mark.parametrize("model", ["imro", "rnn", "fgrn"])
def test_discrete_actions_are_the_argmax_of_n_outputs(model):
    task, m = setup(_spec({"id": "Acrobot-v1"}, model))
    assert (task.layout.mode, task.n_outputs, task.real_outputs) == (GYM_ARGMAX, 3, True)
    rng = np.random.default_rng(1)
    seen = set()
    for genome in m.random(rng, 20):
        ctl = Controller(task, m, genome)
        ctl.reset(0)
        for _ in range(10):
            action, out = _outputs_after_step(ctl, rng.uniform(-1, 1, 6).astype(np.float32))
            assert action == int(np.argmax(out[:3]))   # the first of equal outputs wins, as np.argmax
            seen.add(action)
    assert seen == {0, 1, 2}


def test_discrete_start_and_the_bang_bang_gene():
    lay = action_layout(action_space(spaces.Discrete(3, start=-1), "argmax"), "argmax")
    assert (lay.mode, lay.n_outputs, lay.start) == (GYM_ARGMAX, 3, -1)
    task, m = setup(_spec({"id": "CartPole-v1", "obs_scale": [0, 3, 0, 3], "action": "bang-bang"}))
    assert (task.layout.mode, task.n_outputs, task.real_outputs) == (GYM_BANG_BANG, 1, False)
    rng = np.random.default_rng(2)
    seen = set()
    for genome in m.random(rng, 30):
        ctl = Controller(task, m, genome)
        ctl.reset(0)
        action, out = _outputs_after_step(ctl, rng.uniform(-0.2, 0.2, 4).astype(np.float32))
        assert action == int(out[0] > 0.5)
        seen.add(action)
    assert seen == {0, 1}


def test_box_actions_map_real_outputs_onto_the_bounds():
    for plant, low, high in (({"id": "Pendulum-v1"}, [-2.0], [2.0]), (_toy("BoxActionEnv"), [-2.0, 0.0], [2.0, 10.0])):
        task, m = setup(_spec(plant, "rnn"))
        assert (task.layout.mode, task.n_outputs, task.real_outputs) == (GYM_BOX, len(low), True)
        rng = np.random.default_rng(3)
        for genome in m.random(rng, 10):
            ctl = Controller(task, m, genome)
            ctl.reset(0)
            action, out = _outputs_after_step(ctl, rng.uniform(-1, 1, task.n_inputs))
            expected = np.array(low) + np.clip(out[:len(low)], 0, 1) * (np.array(high) - np.array(low))
            assert action.dtype == np.float32 and action.shape == (len(low),)
            np.testing.assert_array_equal(action, expected.astype(np.float32))
        ev = evaluate(task, m, m.random(rng, 3), task.starts(0, 0, np.arange(3)), np.zeros(3, np.int64))
        assert np.isfinite(ev.fitness).all()


# ---- faults ------------------------------------------------------------------------------------------------
def test_an_environment_that_raises_voids_only_that_evaluation():
    spec = _spec(_toy("RaisingEnv"))
    task, m = setup(spec)
    n = 40
    ev = evaluate(task, m, m.random(np.random.default_rng(0), n), task.starts(0, 0, np.arange(n)),
                  np.zeros(n, np.int64))
    raised = ev.status == STATUS_ENV_ERROR
    assert 5 < raised.sum() < n - 5
    assert np.isneginf(ev.fitness[raised]).all() and (ev.fitness[~raised] == 20.0).all()
    assert {r for r, bad in zip(ev.reasons(), raised) if bad} == {
        f"{MODULE}:RaisingEnv raised RuntimeError: boom (episode 0)"}
    assert all(r is None for r, bad in zip(ev.reasons(), raised) if not bad)
    res = run_one(as_spec({**spec.model_dump(mode="json"), "budget": {"evaluations": 100}}), 0, evaluate)
    assert res.evaluations == 100 and 10 < res.void_evaluations < 90 and res.best_fitness == 20.0


@pytest.mark.parametrize("cls, reason, steps", [("NanObservationEnv", "non-finite observation at step 3", 3),
                                                ("NanRewardEnv", "non-finite reward at step 2", 2)])
def test_a_non_finite_observation_or_reward_gives_minus_inf_with_a_reason(cls, reason, steps):
    task, m = setup(_spec(_toy(cls, episodes=2)))
    ev = evaluate(task, m, m.random(np.random.default_rng(0), 2), task.starts(0, 0, np.arange(2)), None)
    assert np.isneginf(ev.fitness).all() and (ev.status == STATUS_NAN).all()
    assert ev.reasons() == [f"{MODULE}:{cls}: {reason} of episode 0"] * 2
    assert ev.steps.tolist() == [steps] * 2   # the evaluation ends there: no second episode


def test_a_non_finite_genome_is_void_without_stepping():
    task, m = setup(_spec({"id": "CartPole-v1", "obs_scale": [0, 3, 0, 3]}))
    g = m.random(np.random.default_rng(0), 2)
    g[1, 3] = np.nan
    ev = evaluate(task, m, g, task.starts(0, 0, np.arange(2)))
    assert np.isfinite(ev.fitness[0]) and np.isneginf(ev.fitness[1])
    assert ev.reasons() == [None, "non-finite genome"]


# ---- determinism -------------------------------------------------------------------------------------------
def test_reset_seeds_per_evaluation_or_per_run():
    rnd, _ = setup(_spec({"id": "CartPole-v1", "obs_scale": [0, 3, 0, 3], "episodes": 3}))
    fixed, _ = setup(_spec({"id": "CartPole-v1", "obs_scale": [0, 3, 0, 3], "episodes": 3, "start": "fixed"}))
    assert isinstance(rnd, GymTask) and not rnd.deterministic and fixed.deterministic
    a = rnd.starts(7, 1, np.arange(4))
    assert a.shape == (4, 3) and len({tuple(r) for r in a}) == 4 and len(set(a[0])) == 3
    np.testing.assert_array_equal(rnd.starts(7, 1, np.array([2])), a[2:3])   # a pure function of the index
    f = fixed.starts(7, 1, np.arange(4))
    assert (f == f[0]).all() and not (fixed.starts(7, 2, np.arange(1)) == f[0]).all()
    assert (a == np.round(a)).all() and a.max() < 2**32


@pytest.mark.parametrize("model", [{"name": "imro"}, {"name": "imro", "protein": "landscape"}, {"name": "fgrn"},
                                   {"name": "rnn"}])
def test_every_model_evaluates_the_same_twice(model):
    spec = as_spec({"plant": {"name": "gymnasium", "id": "CartPole-v1", "obs_scale": [0, 3, 0, 3]}, "model": model})
    task, m = setup(spec)
    g = m.random(np.random.default_rng(4), 6)
    starts, seeds = task.starts(0, 0, np.arange(6)), np.arange(6, dtype=np.int64) * 977
    a = evaluate(task, m, g, starts, seeds)
    b = evaluate(task, m, g[::-1].copy(), starts[::-1].copy(), seeds[::-1].copy())
    np.testing.assert_array_equal(a.fitness, b.fitness[::-1])
    assert (a.fitness >= 8).all() and (a.steps == a.fitness).all()   # CartPole: +1 a step


def test_imro_solves_cartpole():
    """The example spec (mean return of 10 episodes >= 475, the reward_threshold); run 0 of seed 0."""
    spec = load_spec(CARTPOLE)
    assert spec.plant.episodes == 10 and spec.plant.success_return is None
    res = run_one(spec, 0, evaluate)
    assert res.solved and res.best_fitness >= 475
    assert res.evaluations_to_success == 51


def test_same_results_without_and_over_the_bus_with_one_and_two_workers(tmp_path):
    spec = tmp_path / "cartpole.toml"
    spec.write_text(CARTPOLE.read_text())
    results = {}
    for workers in ("0", "1", "2"):
        proc = _grn("run", str(spec), "--workers", workers, "--db", str(tmp_path / f"w{workers}.sqlite"), "--json",
                    "--runs", "2", "--set", "budget.evaluations=120", "--set", "plant.episodes=2")
        assert proc.returncode == 0, proc.stderr
        results[workers] = json.loads(proc.stdout)["runs"]
    assert results["0"] == results["1"] == results["2"]
    assert [r["evaluations"] for r in results["0"]] == [r["evaluations_to_success"] or 120 for r in results["0"]]
    assert any(r["solved"] for r in results["0"])


@pytest.mark.parametrize("thesis, env_id, n, extra", [
    ({"name": "single-pole"}, "grn/SinglePole-v0", 300, {"action": "bang-bang"}),
    ({"name": "double-pole"}, "grn/DoublePole-v0", 300, {"action": "bang-bang"}),
    ({"name": "acrobot"}, "grn/Acrobot20Hz-v0", 20, {}),
])
def test_the_thesis_plants_as_gymnasium_envs_give_the_compiled_rollouts_fitness(thesis, env_id, n, extra):
    """grn.envs' environments stepped through this plant (identity scaling: their observations are already the
    controller's inputs) score every genome as the compiled rollout of the built-in plant does, to the bit."""
    import grn.envs  # noqa: F401  (registers the environments)
    builtin, m = setup(as_spec({"plant": thesis, "model": {"name": "imro"}}))
    n_obs = builtin.obs_spec.shape[0]
    task, m2 = setup(_spec({"id": f"grn.envs:{env_id}", "obs_scale": [1] * n_obs, "start": "fixed", **extra}))
    assert m2.layout.size == m.layout.size
    g = m.random(np.random.default_rng(0), n)
    expected = evaluate(builtin, m, g, builtin.starts(0, 0, np.arange(n))).fitness
    got = evaluate(task, m2, g, task.starts(0, 0, np.arange(n))).fitness
    np.testing.assert_array_equal(got, expected)
    assert expected.max() > expected.min()   # the genomes differ in what they do
