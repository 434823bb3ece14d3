"""Runs end to end (coordinator.experiment.run_one with workers.evaluate): determinism, success counting,
budgets, after-success continuation; the thesis's IMRO single-pole worst case (Table 6.2)."""
from __future__ import annotations

import numpy as np
import pytest

from coordinator.experiment import RunResult, make_search, run_one, setup
from protocol.spec import parse_spec
from workers.evaluate import Evaluation, evaluate, generalisation


def spec(plant=None, model=None, **over):
    d = {"plant": plant or {"name": "single-pole"}, "model": model or {"name": "imro"}}
    d.update(over)
    return parse_spec(d)


class Recorder:
    """workers.evaluate.evaluate, logging every evaluated (genome, start, fitness) in call order."""

    def __init__(self) -> None:
        self.genomes: list[np.ndarray] = []
        self.starts: list[np.ndarray] = []
        self.fitness: list[float] = []
        self.calls = 0

    def __call__(self, task, model, genomes, starts, seeds=None):
        ev = evaluate(task, model, genomes, starts, seeds)
        self.calls += 1
        self.genomes += list(np.array(genomes, copy=True))
        self.starts += list(np.array(starts, copy=True))
        self.fitness += list(ev.fitness)
        return ev


def check_consistent(res: RunResult, spec_):
    """Invariants of every RunResult."""
    evals = [e for e, _ in res.curve]
    vals = [f for _, f in res.curve]
    assert evals == sorted(set(evals)) and all(b > a for a, b in zip(vals, vals[1:]))
    assert 1 <= evals[0] and evals[-1] <= res.evaluations <= spec_.budget.evaluations
    assert vals[-1] == res.best_fitness
    if res.solved:
        assert res.evaluations_to_success is not None and res.final_is_success
        assert 1 <= res.evaluations_to_success <= res.evaluations
    else:
        assert res.evaluations_to_success is None and not res.final_is_success


# ---- determinism ------------------------------------------------------------------------------------------
def test_same_spec_and_run_give_identical_results_with_generalisation():
    s = spec({"name": "single-pole", "generalisation": True})
    a = run_one(s, 0, evaluate, generalise=generalisation)
    b = run_one(s, 0, evaluate, generalise=generalisation)
    assert a == b
    assert a.generalisation is not None and a.generalisation["states"] == 625
    assert 0 <= a.generalisation["score"] <= 625
    assert len(a.generalisation["solved"]) == 625 and sum(a.generalisation["solved"]) == a.generalisation["score"]
    c = run_one(s, 1, evaluate, generalise=generalisation)
    assert c != a
    assert c.final_genome != a.final_genome and c.curve != a.curve
    check_consistent(a, s)
    check_consistent(c, s)
    assert "curve" not in a.summary() and "solved" not in a.summary()["generalisation"]


def test_random_start_runs_are_deterministic_too():
    s = spec({"name": "single-pole", "start": "random", "success_steps": 2000}, budget={"evaluations": 400})
    a, b = run_one(s, 3, evaluate), run_one(s, 3, evaluate)
    assert a == b
    c = run_one(s, 4, evaluate)
    assert c != a


def test_different_seed_differs():
    a = run_one(spec(seed=0), 0, evaluate)
    b = run_one(spec(seed=1), 0, evaluate)
    assert a.final_genome != b.final_genome


# ---- thesis results ------------------------------------------------------------------------------------
def test_imro_single_pole_within_the_thesis_worst_case():
    """Table 6.2: IMRO on single pole, 156 (111) evaluations, best 5, worst 589 over 50 runs.

    The runs' seeds are fixed, so the outcome is a fixed fact of this code. A harmless change to its use of
    random numbers re-draws them: over 200 runs (seeds 5 and 6, runs 0-99) 98 % solved within 589 evaluations,
    so fewer than 4 of 5 within it happens to 0.4 % of such changes (binomial, p = 0.98)."""
    s = spec()
    results = [run_one(s, r, evaluate) for r in range(5)]
    within = [r.solved and r.evaluations_to_success <= 589 for r in results]
    assert sum(within) >= 4, [r.evaluations_to_success for r in results]
    for r in results:
        check_consistent(r, s)
        if r.solved:
            assert r.best_fitness == 100_000 and r.best_steps == 100_000
            # stop at the first success: it is the last entry of the best-so-far curve
            assert r.evaluations_to_success == r.curve[-1][0] == r.evaluations
            assert r.final_is_success


def test_evaluations_to_success_is_the_index_of_the_first_successful_evaluation():
    rec = Recorder()
    s = spec()
    res = run_one(s, 0, rec)
    assert res.solved
    # the recorder sees the simulated genomes only (deterministic elites keep their known fitness), whole
    # batches at a time: the first success among them is the final genome
    first = int(np.argmax(np.array(rec.fitness) >= 100_000))
    assert rec.fitness[first] == 100_000
    np.testing.assert_array_equal(rec.genomes[first], res.final_genome)
    # replaying the search reproduces the 1-based index counted over every asked genome, elites included
    task, model = setup(s)
    search = make_search(s, task, model, 0)
    used = 0
    while True:
        genomes, known = search.ask()
        fit = known.copy()
        todo = np.isnan(known)
        fit[todo] = evaluate(task, model, genomes[todo], task.starts(s.seed, 0, used + np.nonzero(todo)[0])).fitness
        hit = np.nonzero(task.solved(fit))[0]
        if hit.size:
            assert used + hit[0] + 1 == res.evaluations_to_success
            break
        used += len(genomes)
        search.tell(fit)


def test_rnn_solves_single_pole():
    s = spec(model={"name": "rnn"})
    res = run_one(s, 0, evaluate)
    assert res.solved and res.best_fitness == 100_000 and res.final_is_success
    assert res.evaluations_to_success == res.curve[-1][0]
    check_consistent(res, s)


def test_imro_solves_pattern_1():
    s = spec({"name": "pattern", "pattern": 1})
    solved = [run_one(s, r, evaluate) for r in range(3)]
    for res in solved:
        check_consistent(res, s)
    assert all(r.solved for r in solved)
    for r in solved:
        assert r.best_fitness == 10.0       # 2 outputs x 5 activations all matched
        assert r.evaluations_to_success == r.curve[-1][0] == r.evaluations


# ---- budgets -------------------------------------------------------------------------------------------
def test_budget_truncates_the_run_mid_generation():
    s = spec({"name": "double-pole"}, budget={"evaluations": 30})
    rec = Recorder()
    res = run_one(s, 0, rec)
    assert res.evaluations == 30 and not res.solved and res.evaluations_to_success is None
    assert not res.final_is_success and len(res.final_genome) == setup(s)[1].layout.size
    # 25 random genomes, then the second generation's 3 elites (known fitness) and 2 new genomes
    assert len(rec.fitness) == 27
    assert res.best_fitness == max(rec.fitness)
    check_consistent(res, s)


def test_budget_exhausted_without_success_on_a_full_generation():
    s = spec({"name": "double-pole"}, budget={"evaluations": 50})
    res = run_one(s, 0, evaluate)
    assert res.evaluations == 50 and not res.solved


def test_random_start_single_pole_runs_with_elitism_off():
    s = spec({"name": "single-pole", "start": "random", "success_steps": 2000}, budget={"evaluations": 2000})
    task, model = setup(s)
    assert not task.deterministic
    search = make_search(s, task, model, 0)
    assert search.elitism == 0 and not search.deterministic
    rec = Recorder()
    res = run_one(s, 0, rec)
    check_consistent(res, s)
    # without elites every asked genome is simulated (whole batches), each from its own start state
    n = len(rec.fitness)
    assert n >= res.evaluations and n % 25 == 0
    starts = np.array(rec.starts)
    np.testing.assert_array_equal(starts, task.starts(s.seed, 0, np.arange(n)))
    assert np.unique(starts[:, 0]).size == n
    assert np.abs(starts[:, 0]).max() <= 2.4
    assert res.solved and res.evaluations_to_success == res.curve[-1][0]


def test_after_success_continues_exactly_100_evaluations_and_keeps_a_successful_genome():
    s = spec({"name": "single-pole", "start": "random", "success_steps": 2000}, budget={"after_success": 100})
    task, model = setup(s)
    rec = Recorder()
    res = run_one(s, 0, rec)
    assert res.solved
    assert res.evaluations == res.evaluations_to_success + 100
    assert len(rec.fitness) >= res.evaluations
    assert rec.fitness[res.evaluations_to_success - 1] >= 2000
    assert max(rec.fitness[:res.evaluations_to_success - 1]) < 2000
    assert res.final_is_success
    final = np.array(res.final_genome)
    # the final genome succeeded in one of the run's evaluations, and does so again from that start
    hits = [k for k in range(res.evaluations)
            if np.array_equal(rec.genomes[k], final) and rec.fitness[k] >= 2000]
    assert hits
    k = hits[-1]
    again = evaluate(task, model, final[None, :], rec.starts[k][None, :])
    assert again.success[0] and again.fitness[0] == 2000
    check_consistent(res, s)


def test_stop_at_success_false_runs_the_whole_budget():
    s = spec({"name": "pattern", "pattern": 1}, budget={"evaluations": 300, "stop_at_success": False})
    res = run_one(s, 0, evaluate)
    assert res.evaluations == 300 and res.solved and res.evaluations_to_success < 300


def test_on_generation_sees_every_told_generation():
    seen = []
    s = spec({"name": "double-pole"}, budget={"evaluations": 200})
    run_one(s, 0, evaluate, on_generation=lambda d: seen.append((d.run, d.used, d.best)))
    assert [u for _, u, _ in seen] == sorted(u for _, u, _ in seen) and seen[0][1] == 25
    assert all(r == 0 for r, _, _ in seen) and seen[-1][1] < 200


class ScriptedEvaluator:
    """Fitness by global evaluation index (for a task without elites: every asked genome is simulated)."""

    def __init__(self, script: dict[int, float], default: float) -> None:
        self.script, self.default, self.next = script, default, 0

    def __call__(self, task, model, genomes, starts, seeds=None):
        n = len(genomes)
        f = np.array([self.script.get(self.next + j, self.default) for j in range(n)])
        self.next += n
        return Evaluation(f, np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64), task.solved(f))


def test_after_success_shorter_than_the_batch_ignores_evaluations_past_the_limit():
    # mountain car, random starts: no elites. Evaluation 2 succeeds (fitness -500 > -1000); after_success = 2
    # ends the run at evaluation 4. Evaluation 11 (fitness -50) is never counted and must not be reported.
    s = spec({"name": "mountain-car"}, budget={"after_success": 2})
    res = run_one(s, 0, ScriptedEvaluator({1: -500.0, 10: -50.0}, -1000.0))
    assert res.solved and res.evaluations_to_success == 2
    assert res.evaluations == 4
    assert all(e <= res.evaluations for e, _ in res.curve), res.curve
    assert res.best_fitness == -500.0


@pytest.mark.parametrize("plant", [{"name": "double-pole"}, {"name": "single-pole", "start": "random",
                                                              "success_steps": 3000},
                                   {"name": "acrobot"}])
def test_result_does_not_depend_on_how_a_generation_is_cut(plant):
    """Whole generations (the distributed coordinator), layer-sized chunks (local) or odd chunks: same run."""
    s = parse_spec({"plant": plant, "model": {"name": "imro"}, "seed": 3,
                    "budget": {"evaluations": 400, "stop_at_success": plant["name"] != "acrobot"}})
    results = [run_one(s, 1, evaluate, chunk=c) for c in (-1, None, 7)]
    assert results[0] == results[1] == results[2]
    assert results[0].evaluations <= 400


def test_checkpoint_and_restore_reach_the_same_result():
    """A run restored from a between-generations checkpoint (counters, curve, layers, RNG) ends identically."""
    import json

    from coordinator.experiment import RunDriver
    from coordinator.store import dumps_state, loads_state
    s = parse_spec({"plant": {"name": "double-pole"}, "model": {"name": "imro"}, "seed": 5,
                    "budget": {"evaluations": 3000}})
    reference = run_one(s, 2, evaluate, chunk=None)
    d = RunDriver(s, 2)
    while d.generations < 6 and (req := d.request()) is not None:
        d.deliver(evaluate(d.task, d.model, req.genomes, req.starts).fitness)
    saved = dumps_state(d.state())
    json.loads(saved)  # plain JSON
    resumed = RunDriver.restore(s, loads_state(saved))
    while (req := resumed.request()) is not None:
        resumed.deliver(evaluate(resumed.task, resumed.model, req.genomes, req.starts).fitness)
    assert resumed.result() == reference


def test_resumed_experiment_keeps_stored_runs_and_runs_only_the_missing(tmp_path):
    from coordinator.local import run_experiment
    from coordinator.store import Store
    spec = parse_spec({"plant": {"name": "pattern", "pattern": 1}, "model": {"name": "imro"}, "runs": 3, "seed": 4,
                       "budget": {"evaluations": 300}})
    store = Store(str(tmp_path / "r.sqlite"))
    eid, fresh = run_experiment(spec, store, jobs=1)
    store.db.execute("DELETE FROM runs WHERE experiment = ? AND run = 1", (eid,))
    store.db.commit()
    ran: list[int] = []
    eid2, resumed = run_experiment(spec, store, jobs=1, on_run=lambda r: ran.append(r.run), resume=True)
    assert eid2 == eid and ran == [1]
    assert [r.summary() for r in resumed] == [r.summary() for r in fresh]
    _, rerun = run_experiment(spec, store, jobs=1, on_run=lambda r: ran.append(r.run))  # no resume: all again
    assert ran == [1, 0, 1, 2] and [r.summary() for r in rerun] == [r.summary() for r in fresh]


def test_resume_grows_an_experiment_with_the_runs_stored_under_another_run_count(tmp_path):
    """20 runs grown to 100 keeps the 20: a run depends on spec, seed and index, not on the run count."""
    from coordinator.local import run_experiment
    from coordinator.store import Store
    base = {"plant": {"name": "pattern", "pattern": 1}, "model": {"name": "imro"}, "seed": 4,
            "budget": {"evaluations": 300}}
    store = Store(str(tmp_path / "r.sqlite"))
    small_id, small = run_experiment(parse_spec({**base, "runs": 2}), store, jobs=1)
    other_seed_id, _ = run_experiment(parse_spec({**base, "runs": 4, "seed": 5}), store, jobs=1)  # not the same
    ran: list[int] = []
    big = parse_spec({**base, "runs": 4})
    eid, grown = run_experiment(big, store, jobs=1, on_run=lambda r: ran.append(r.run), resume=True)
    assert eid not in (small_id, other_seed_id) and ran == [2, 3]
    _, fresh = run_experiment(big, Store(str(tmp_path / "fresh.sqlite")), jobs=1)
    assert [r.summary() for r in grown] == [r.summary() for r in fresh]
    assert [r.summary() for r in grown[:2]] == [r.summary() for r in small]
    assert [r.run for r in store.runs(eid)] == [0, 1, 2, 3]       # stored under the new id too
    ran.clear()
    run_experiment(parse_spec({**base, "runs": 4}), store, jobs=1, on_run=lambda r: ran.append(r.run))
    assert ran == [0, 1, 2, 3]                                     # without resume: every run again


def test_experiments_sharing_one_pool_give_the_results_each_gives_alone(tmp_path):
    from coordinator.local import run_experiment, run_experiments
    from coordinator.store import Store
    specs = [parse_spec({"plant": {"name": "pattern", "pattern": p}, "model": {"name": "imro"}, "runs": 3,
                         "seed": 2, "budget": {"evaluations": 200}}) for p in (1, 2)]
    alone = [run_experiment(s, Store(str(tmp_path / f"a{i}.sqlite")), jobs=1) for i, s in enumerate(specs)]
    store = Store(str(tmp_path / "pool.sqlite"))
    pooled = {i: (eid, runs) for i, eid, runs in run_experiments(specs, store, jobs=2)}
    assert sorted(pooled) == [0, 1]
    for i, (eid, runs) in enumerate(alone):
        assert pooled[i][0] == eid
        assert [r.summary() for r in pooled[i][1]] == [r.summary() for r in runs]
        assert [r.summary() for r in store.runs(eid)] == [r.summary() for r in runs]


def test_experiment_id_ignores_options_left_at_their_defaults_and_names_the_parts():
    from coordinator.store import experiment_id
    base = {"plant": {"name": "single-pole"}, "model": {"name": "imro"}, "seed": 3}
    same = {"plant": {"name": "single-pole", "pole_length": 1.0}, "model": {"name": "imro", "state_size": 8},
            "search": {"name": "alps"}, "seed": 3, "runs": 50}
    assert experiment_id(parse_spec(base)) == experiment_id(parse_spec(same))
    assert experiment_id(parse_spec(base)) != experiment_id(parse_spec({**base, "seed": 4}))
    assert experiment_id(parse_spec(base)) != experiment_id(parse_spec({**base, "model": {"name": "rnn"}}))
    assert experiment_id(parse_spec(base)) != experiment_id(parse_spec({**base, "search": {"name": "fga"}}))


def test_an_option_whose_default_changed_always_counts_in_the_id():
    """FGRN specs stored before lone_protein's default changed (it was black-zero) have ids without it; a spec
    with the new default must not take those ids, whether the default is written out or not."""
    import hashlib
    import json

    from coordinator.store import experiment_id
    fgrn = {"plant": {"name": "pattern", "pattern": 2}, "model": {"name": "fgrn"}, "seed": 1}
    implicit = experiment_id(parse_spec(fgrn))
    explicit = experiment_id(parse_spec({**fgrn, "model": {"name": "fgrn", "lone_protein": "ppsn2012"}}))
    old_rule = experiment_id(parse_spec({**fgrn, "model": {"name": "fgrn", "lone_protein": "black-zero"}}))
    assert implicit == explicit != old_rule
    # the id the same spec had before the change: the non-default values and the part names only
    before = {"seed": 1, "plant": {"name": "pattern", "pattern": 2}, "model": {"name": "fgrn"},
              "search": {"name": "alps"}}
    old_digest = hashlib.sha256(json.dumps(before, sort_keys=True).encode()).hexdigest()[:8]
    assert not implicit.endswith(old_digest) and not old_rule.endswith(old_digest)


def test_runs_stored_before_a_default_changed_are_read_with_the_old_default_and_not_reused(tmp_path):
    """An FGRN experiment stored before lone_protein existed (its spec JSON lacks the key) was run with the old
    rule: the store reads it as black-zero, and --resume under the new default does not take its runs."""
    import json

    from coordinator.local import run_experiment
    from coordinator.store import Store
    base = {"plant": {"name": "pattern", "pattern": 1}, "model": {"name": "fgrn"}, "seed": 4,
            "budget": {"evaluations": 200}}
    store = Store(str(tmp_path / "r.sqlite"))
    old_id, _ = run_experiment(parse_spec({**base, "runs": 2, "model": {"name": "fgrn",
                                                                        "lone_protein": "black-zero"}}), store, jobs=1)
    (text,) = store.db.execute("SELECT spec FROM experiments WHERE id = ?", (old_id,)).fetchone()
    legacy = json.loads(text)
    del legacy["model"]["lone_protein"]                       # as an older version stored it
    store.db.execute("UPDATE experiments SET spec = ? WHERE id = ?", (json.dumps(legacy), old_id))
    store.db.commit()
    assert store.spec(old_id).model.lone_protein == "black-zero"
    ran: list[int] = []
    run_experiment(parse_spec({**base, "runs": 3}), store, jobs=1, on_run=lambda r: ran.append(r.run), resume=True)
    assert ran == [0, 1, 2]                                   # nothing reused from the old rule's runs
