"""grn.policy: stored controllers reloaded from `grn genome` JSON replay exactly their stored fitness."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from coordinator.experiment import run_one  # noqa: E402
from grn import policy  # noqa: E402
from grn.cli import main  # noqa: E402
from grn.spec_input import as_spec  # noqa: E402
from plants import cartpole  # noqa: E402
from workers.evaluate import evaluate  # noqa: E402
from workers.setup import setup  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CARTPOLE = ROOT / "examples" / "gymnasium" / "cartpole.toml"
DOUBLE_POLE = {"seed": 3, "plant": {"name": "double-pole"}, "model": {"name": "imro"},
               "budget": {"evaluations": 3000}}   # run 3 solves at evaluation 2,345


def _stored_genome(tmp_path, capsys, spec: Path, *sets: str) -> tuple[dict, dict]:
    """(`grn genome` record, stored run) of run 0 of ``spec`` run by `grn run --workers 0`."""
    db = str(tmp_path / "r.sqlite")
    sets = [a for s in sets for a in ("--set", s)]
    assert main(["--db", db, "run", str(spec), "--workers", "0", "--jobs", "1", "--runs", "1", "--json", *sets]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert main(["--db", db, "genome", summary["experiment"]]) == 0
    return json.loads(capsys.readouterr().out), summary["runs"][0]


def _gym_return(pi: policy.Policy) -> float:
    """The mean return of the stored evaluation's episodes, in a plain Gymnasium loop."""
    reset_seeds, controller_seed = pi.stored_start()
    env = gym.make(pi.plant.id)
    total = 0.0
    for k, seed in enumerate(reset_seeds):
        obs, _ = env.reset(seed=int(seed))
        pi.reset(controller_seed + k)
        ret = 0.0
        while True:
            obs, reward, terminated, truncated, _ = env.step(pi.act(obs))
            ret += reward
            if terminated or truncated:
                break
        total += ret
    return total / len(reset_seeds)


def test_a_cartpole_controller_replays_its_stored_return_in_a_gymnasium_loop(tmp_path, capsys):
    record, run = _stored_genome(tmp_path, capsys, CARTPOLE)
    assert run["solved"] and record["evaluation"] == run["evaluations_to_success"] and record["seed"] == 0
    pi = policy.load(json.dumps(record))
    assert _gym_return(pi) == run["best_fitness"] >= 475
    path = tmp_path / "genome.json"
    path.write_text(json.dumps(record))
    again = policy.load(path)   # a file, and the experiment id itself, give the same policy
    same = policy.load(record["experiment"], db=tmp_path / "r.sqlite")
    assert again.genome.tolist() == same.genome.tolist() == record["genome"]
    assert _gym_return(same) == run["best_fitness"]


@pytest.mark.parametrize("model", ["imro", "fgrn"])
def test_an_unsolved_run_replays_its_best_evaluation(tmp_path, capsys, model):
    """Random starts: the best genome's own episodes (and, for the stochastic FGRN, its random stream)."""
    record, run = _stored_genome(tmp_path, capsys, CARTPOLE, "budget.evaluations=12", "plant.episodes=3",
                                 f"model.name={model}")
    assert not run["solved"] and 1 <= record["evaluation"] <= 12   # the best genome's evaluation
    assert _gym_return(policy.load(record)) == run["best_fitness"]


def test_the_policy_keeps_the_controller_state_between_steps():
    """A recurrent network: what it does depends on what it saw."""
    spec = as_spec({"plant": {"name": "double-pole"}, "model": {"name": "rnn"}})
    _, model = setup(spec)
    genome = model.random(np.random.default_rng(2), 1)[0]
    pi = policy.load({"plant": spec.plant.model_dump(), "model": spec.model.model_dump(), "genome": genome.tolist()})
    states, state, work = [], pi.task.fixed_start.copy(), np.zeros((5, 6))
    for _ in range(100):
        states.append(state.copy())
        cartpole.step(state, pi.task.params, pi.act(state), work)
    pi.reset()
    kept = [pi.act(s) for s in states]
    fresh = []
    for s in states:
        pi.reset()
        fresh.append(pi.act(s))
    pi.reset()
    assert [pi.act(s) for s in states] == kept and set(kept) == {-10.0, 10.0}
    assert kept != fresh   # the protein state carried from step to step changes what the controller does


_DOUBLE: list = []


def _run_double_pole() -> tuple[dict, object]:
    if not _DOUBLE:
        spec = as_spec(DOUBLE_POLE)
        res = run_one(spec, 3, evaluate)
        _DOUBLE[:] = [policy.genome_record(spec, res), res]
    return _DOUBLE[0], _DOUBLE[1]


def test_a_double_pole_controller_replays_its_fitness_on_the_compiled_plant_and_in_grn_envs():
    record, res = _run_double_pole()
    assert res.solved and res.evaluations_to_success == record["evaluation"] == 2345
    pi = policy.load(json.dumps(record))
    start, seed = pi.stored_start()
    state, work, params = start.copy(), np.zeros((5, start.size)), pi.task.params
    pi.reset(seed)
    steps = 0
    while steps < pi.task.max_steps:
        cartpole.step(state, params, pi.act(state), work)
        if cartpole.failed(state, params):
            break
        steps += 1
    assert steps == res.best_fitness == 100_000

    import grn.envs as envs
    env = gym.make("grn/DoublePole-v0")
    assert "grn/DoublePole-v0" in envs.ENV_IDS
    _, info = env.reset(seed=0)
    pi.reset(seed)
    total = 0.0
    while True:
        _, reward, terminated, truncated, info = env.step(1 if pi.act(info["state"]) > 0 else 0)
        total += reward
        if terminated or truncated:
            break
    assert total == res.best_fitness


def test_bad_sources_are_one_line_errors(tmp_path):
    record, _ = _run_double_pole()
    with pytest.raises(ValueError, match="^the genome has 3 values; imro on this plant needs"):
        policy.Policy(*_specs(record), np.zeros(3))
    with pytest.raises(ValueError, match=r"genome record: a pattern controller has no plant to act on"):
        policy.load({**record, "plant": {"name": "pattern"}})
    with pytest.raises(ValueError, match=r"^genome record: plant.name: unknown plant \"duble-pole\""):
        policy.load({**record, "plant": {"name": "duble-pole"}})
    with pytest.raises(ValueError, match=r"nope.json: no such file"):
        policy.load(str(tmp_path / "nope.json"))
    with pytest.raises(ValueError, match=r"expected an object with \"plant\", \"model\" and \"genome\""):
        policy.load({"genome": [1.0]})
    pi = policy.load({k: v for k, v in record.items() if k != "seed"})
    with pytest.raises(ValueError, match="the stored evaluation is not known"):
        pi.stored_start()
    with pytest.raises(ValueError, match="expected the plant's state of 6 values"):
        pi.act([0.0, 0.0])


def _specs(record: dict):
    spec = as_spec({"plant": record["plant"], "model": record["model"]})
    return spec.plant, spec.model
