"""Bentley's GA (coordinator.fga; thesis §3.1.2, Alg. 3.1, Table 3.2, Algs. A.1-A.3): generation sizes, parent
selection, ageing and expiry, known fitness, checkpoints, and runs end to end through run_one."""
from __future__ import annotations

import numpy as np
import pydantic
import pytest
from toys import ToyModel

from coordinator.experiment import make_search, run_one, setup
from coordinator.fga import FGA
from coordinator.store import dumps_state, loads_state
from models.registry import build_model
from protocol.spec import FGASpec, RNNSpec, parse_spec
from workers.evaluate import evaluate


def make(seed: int = 0, *, deterministic: bool = True, model=None, **spec) -> FGA:
    return FGA(FGASpec(name="fga", **spec), model or ToyModel(), np.random.default_rng(seed),
               deterministic=deterministic)


def generation(search: FGA, noise: np.random.Generator | None = None):
    """One ask/tell maximising the genome's sum (plus noise if given); returns (genomes, known, fitness)."""
    genomes, known = search.ask()
    fitness = genomes.sum(axis=1)
    if noise is not None:
        fitness = fitness + noise.normal(0, 0.1, len(fitness))
    search.tell(np.where(np.isnan(known), fitness, known))
    return genomes, known, np.where(np.isnan(known), fitness, known)


def row_index(rows: np.ndarray, pool: np.ndarray) -> np.ndarray:
    """For each row of ``rows``, its index in ``pool`` (-1 if absent)."""
    eq = (rows[:, None, :] == pool[None, :, :]).all(axis=2)
    return np.where(eq.any(axis=1), eq.argmax(axis=1), -1)


# ---- sizes and order ---------------------------------------------------------------------------------------
def test_generation_sizes_and_order():
    s = make()
    g0, k0 = s.ask()
    assert g0.shape == (100, 6) and np.isnan(k0).all()
    s.tell(g0.sum(axis=1))
    assert len(s) == 100 and np.all(np.diff(s.fitness) <= 0)
    before = s.genomes.copy()
    g1, k1 = s.ask()
    assert g1.shape == (100, 6)
    # 20 carried over (the top of the aged population, in rank order), then 80 children
    np.testing.assert_array_equal(g1[:20], before[:20])
    np.testing.assert_array_equal(k1[:20], s.fitness[:20])
    assert np.isnan(k1[20:]).all()
    assert (row_index(g1[20:], before) == -1).mean() > 0.5  # mostly new (identical parents may give a copy)
    s.tell(np.where(np.isnan(k1), g1.sum(axis=1), k1))
    assert len(s) == 100 and np.all(np.diff(s.fitness) <= 0) and s.generation == 1
    s.ask()
    with pytest.raises(ValueError, match="expected 100"):
        s.tell(np.zeros(3))


def test_ask_tell_misuse_and_nan_refused():
    s = make()
    with pytest.raises(RuntimeError):
        s.tell(np.zeros(100))
    s.ask()
    with pytest.raises(RuntimeError):
        s.ask()
    with pytest.raises(RuntimeError):
        s.state()
    with pytest.raises(ValueError, match="NaN"):
        s.tell(np.full(100, np.nan))


def test_sort_is_stable_ties_keep_the_carried_over():
    s = make()
    s.ask()
    s.tell(np.zeros(100))
    np.testing.assert_array_equal(s.age, np.zeros(100))
    g, k = s.ask()
    s.tell(np.zeros(100))  # all tied: the order of the batch is kept, carried-over (age 1) first
    np.testing.assert_array_equal(s.genomes, g)
    np.testing.assert_array_equal(s.age, [1] * 20 + [0] * 80)


# ---- parents (Alg. A.2) --------------------------------------------------------------------------------------
def test_parents_only_from_the_top_40_percent_without_random_parents():
    model = ToyModel()
    s = make(3, model=model, random_parent_probability=0.0)
    generation(s)
    for _ in range(5):
        pop = s.genomes.copy()
        generation(s)
        a, b = model.calls[-1]
        assert a.shape == b.shape == (80, 6)  # one vectorised offspring call per generation
        idx = np.concatenate([row_index(a, pop), row_index(b, pop)])
        assert (idx >= 0).all() and idx.max() < 40
        assert len(np.unique(idx)) > 20  # uniform over the top 40, not just the best


def test_random_parents_come_from_the_whole_population():
    model = ToyModel()
    s = make(4, model=model, random_parent_probability=1.0)
    generation(s)
    pop = s.genomes.copy()
    generation(s)
    a, b = model.calls[-1]
    idx = np.concatenate([row_index(a, pop), row_index(b, pop)])
    assert (idx >= 0).all() and idx.max() >= 40


# ---- ageing (Alg. A.3) ---------------------------------------------------------------------------------------
def test_a_genome_expires_at_maximum_age():
    """The best never improves on a constant fitness: it is carried over until its age reaches 10."""
    s = make(5, maximum_age=10)
    g0, _ = s.ask()
    s.tell(np.arange(100, 0, -1, dtype=float))  # genome 0 is the best
    champion = g0[0]
    ages = []
    for _ in range(1, 12):
        g, k = s.ask()
        f = np.where(np.isnan(k), 0.0, k)  # children are worse than anybody carried over
        s.tell(f)
        pos = row_index(champion[None], s.genomes)[0]
        ages.append(int(s.age[pos]) if pos >= 0 else None)
        assert s.age.max() < 10 and len(s) == 100
    # carried over in generations 1..9 with ages 1..9; aged to 10 and removed in generation 10
    assert ages == list(range(1, 10)) + [None, None]


def test_maximum_age_one_keeps_only_children_and_small_populations_work():
    s = make(6, maximum_age=1)
    generation(s)
    g, k = s.ask()
    assert g.shape == (80, 6) and np.isnan(k).all()  # nobody survives ageing
    s.tell(g.sum(axis=1))
    assert len(s) == 80 and (s.age == 0).all()
    # fewer members than the parent pool (ceil(0.4 * 10) = 4 > 2): still works
    t = make(7, population=10, children=2, maximum_age=1)
    for _ in range(4):
        g, k = generation(t)[:2]
    assert len(t) == 2 and g.shape == (2, 6)
    u = make(8, population=5, children=5)  # nothing carried over
    for _ in range(3):
        g, k = generation(u)[:2]
        assert g.shape == (5, 6)
    assert np.isnan(k).all()


# ---- deterministic vs stochastic -------------------------------------------------------------------------
def test_known_fitness_only_when_deterministic():
    d, n = make(9, deterministic=True), make(9, deterministic=False)
    for s in (d, n):
        generation(s)
    gd, kd = d.ask()
    gn, kn = n.ask()
    np.testing.assert_array_equal(gd, gn)  # same search, only the known fitness differs
    assert not np.isnan(kd[:20]).any() and np.isnan(kd[20:]).all()
    assert np.isnan(kn).all()
    # a re-evaluated carried-over genome keeps its new fitness
    f = np.full(100, -5.0)
    n.tell(f)
    assert (n.fitness == -5.0).all()


def test_make_search_picks_fga_and_deterministic_follows_the_model():
    s = parse_spec({"plant": {"name": "single-pole"}, "model": {"name": "rnn"}, "search": {"name": "fga"}})
    task, model = setup(s)
    fga = make_search(s, task, model, 0)
    assert isinstance(fga, FGA) and fga.deterministic and fga.spec.children == 80

    class Stochastic:
        def __init__(self, m):
            self.layout, self.stochastic = m.layout, True

    assert not make_search(s, task, Stochastic(model), 0).deterministic
    alps = parse_spec({"plant": {"name": "single-pole"}, "model": {"name": "rnn"}})
    a = make_search(alps, task, Stochastic(model), 0)
    assert a.elitism > 0 and not a.deterministic


# ---- checkpoints --------------------------------------------------------------------------------------------
def test_state_restore_mid_run_continues_identically():
    model = build_model(RNNSpec(name="rnn"), 4, 1, False)
    noise_a, noise_b = np.random.default_rng(1), np.random.default_rng(1)
    a = make(11, model=model, deterministic=False)
    for _ in range(4):
        generation(a, noise_a)
    saved = loads_state(dumps_state(a.state()))
    noise_b.bit_generator.state = noise_a.bit_generator.state
    b = make(999, model=model, deterministic=False)
    b.restore(saved)
    assert b.summary() == a.summary() and b.generation == a.generation == 3  # generation 0 is the random one
    for _ in range(3):
        ga, ka, fa = generation(a, noise_a)
        gb, kb, fb = generation(b, noise_b)
        np.testing.assert_array_equal(ga, gb)
        np.testing.assert_array_equal(fa, fb)
    np.testing.assert_array_equal(a.age, b.age)
    assert a.best()[1] == b.best()[1] == a.fitness.max()
    summ = a.summary()
    assert len(summ) == 1 and set(summ[0]) == {"layer", "size", "best", "mean_age"}
    assert summ[0]["layer"] == 0 and summ[0]["size"] == 100


# ---- specs and runs end to end -------------------------------------------------------------------------
def test_fga_spec_runs_end_to_end_identically_for_any_chunk():
    s = parse_spec({"plant": {"name": "single-pole"}, "model": {"name": "rnn"}, "search": {"name": "fga"},
                    "budget": {"evaluations": 2000}, "runs": 1})
    assert isinstance(s.search, FGASpec)
    seen = []
    results = [run_one(s, 0, evaluate, chunk=c, on_generation=lambda d: seen.append(d.used))
               for c in (None, 7, -1)]
    assert results[0] == results[1] == results[2]
    r = results[0]
    assert 1 <= r.evaluations <= 2000 and r.curve and r.curve[-1][1] == r.best_fitness
    if r.solved:
        assert r.evaluations == r.evaluations_to_success
    # generations are 100 evaluations each
    assert seen and all(e % 100 == 0 for e in seen)


def test_invalid_fga_spec_is_refused_naming_the_field():
    with pytest.raises(pydantic.ValidationError) as e:
        parse_spec({"plant": {"name": "single-pole"}, "model": {"name": "rnn"},
                    "search": {"name": "fga", "population": 50, "children": 60}})
    assert "children" in str(e.value)
    with pytest.raises(pydantic.ValidationError) as e:
        parse_spec({"plant": {"name": "single-pole"}, "model": {"name": "rnn"},
                    "search": {"name": "fga", "maximum_age": 0}})
    assert "maximum_age" in str(e.value)


def test_a_worker_batch_gathering_several_runs_seeds_each_row_from_its_own_run():
    """Stochastic FGRN rows of runs 0 and 3 in one Batch score as in two single-run batches (and with
    RunDriver's seeds), so a coordinator may pack several runs' generations together."""
    from plants.registry import evaluation_seeds
    from protocol.messages import Batch
    from workers.service import _Setups, evaluate_batch
    spec = parse_spec({"plant": {"name": "single-pole", "success_steps": 2000},
                       "model": {"name": "fgrn", "input_range": "symmetric"}, "search": {"name": "fga"}, "seed": 11})
    task, model = setup(spec)
    # genomes whose score depends on their random stream (most random ones saturate p at 0 or 1)
    pool = model.random(np.random.default_rng(0), 600)
    k = np.arange(len(pool))
    f1 = evaluate(task, model, pool, task.starts(0, 0, k), evaluation_seeds(1, 0, k)).fitness
    f2 = evaluate(task, model, pool, task.starts(0, 0, k), evaluation_seeds(2, 0, k)).fitness
    genomes = pool[np.flatnonzero(f1 != f2)]
    n = len(genomes) // 2
    assert n >= 2
    genomes = genomes[:2 * n]
    runs = np.repeat(np.array([0, 3], dtype=np.int64), n)
    indices = np.tile(np.arange(n, dtype=np.int64), 2)
    starts = np.concatenate([task.starts(spec.seed, 0, indices[:n]), task.starts(spec.seed, 3, indices[n:])])
    seeds = np.concatenate([evaluation_seeds(spec.seed, 0, indices[:n]), evaluation_seeds(spec.seed, 3, indices[n:])])
    # the test can tell: with run 0's seeds on run 3's rows some fitness changes
    wrong = np.concatenate([seeds[:n], evaluation_seeds(spec.seed, 0, indices[n:])])
    direct = evaluate(task, model, genomes, starts, seeds).fitness
    assert not np.array_equal(direct, evaluate(task, model, genomes, starts, wrong).fitness)
    part = dict(experiment="e", generation=0, plant=spec.plant.model_dump(mode="json"),
                model=spec.model.model_dump(mode="json"), lease_s=30.0, seed=spec.seed)
    setups = _Setups()
    mixed = evaluate_batch(Batch(batch="b", run=0, genomes=genomes, starts=starts, indices=indices, runs=runs,
                                 **part), setups, "w").fitness
    alone = [evaluate_batch(Batch(batch=f"b{r}", run=r, genomes=genomes[rows], starts=starts[rows],
                                  indices=indices[rows], **part), setups, "w").fitness
             for r, rows in ((0, slice(0, n)), (3, slice(n, 2 * n)))]
    assert np.array_equal(mixed, np.concatenate(alone)) and np.array_equal(mixed, direct)
