"""ALPS parent selection (coordinator.alps._parents, compiled) draws the same numbers in the same order as a
per-child numpy selection, and ``tell`` ages the same parents as a set-membership formulation, so every search
asks the same genomes and leaves its Generator in the same state: checked against both, written out here as the
reference. For flat-genome models a whole generation is one compiled call; it asks what the per-layer calls ask."""
from __future__ import annotations

import numpy as np
import pytest
from toys import ToyModel

from coordinator.alps import ALPS, Layer, _parents, _rank
from models.bitgen import handle
from protocol.spec import ALPSSpec, parse_spec
from workers.setup import setup


def reference_select(rng: np.random.Generator, pool_fitness: np.ndarray, top: np.ndarray, exclude: int,
                     tournament: int, p_random: float) -> int:
    """The per-child selection as numpy calls: tournament over ``top`` or, rarely, a uniform pick."""
    candidates = top if exclude < 0 or top.size < 2 else top[top != exclude]
    if candidates.size == 0:
        candidates = top
    if rng.random() < p_random:
        everyone = np.arange(len(pool_fitness))
        if exclude >= 0 and everyone.size > 1:
            everyone = everyone[everyone != exclude]
        return int(everyone[rng.integers(everyone.size)])
    draws = candidates[rng.integers(candidates.size, size=tournament)]
    return int(draws[np.argmax(pool_fitness[draws])])


def reference_parents(rng, fitness, top, n, tournament, p_random):
    p1 = np.array([reference_select(rng, fitness, top, -1, tournament, p_random) for _ in range(n)], dtype=np.int64)
    p2 = np.array([reference_select(rng, fitness, top, a, tournament, p_random) for a in p1], dtype=np.int64)
    return p1, p2


class ReferenceALPS(ALPS):
    """ALPS with the numpy formulation of breeding (layers ranked by lexsort, the reference selection, parents
    marked in a boolean mask) and parents aged by set membership (np.isin) in ``tell``."""

    def _offspring(self, i: int, out: np.ndarray):
        spec, cur = self.spec, self.layers[i]
        below = self.layers[i - 1] if i > 0 and spec.parents_from_layer_below else None
        n_cur = len(cur)
        n_elite = min(self.elitism, n_cur)
        order = cur.ranked()
        elite_idx = order[:n_elite]
        n_children = spec.layer_size - n_elite
        none = np.zeros(0, dtype=np.int64)
        if n_cur == 0 and (below is None or len(below) == 0):
            child = self._random_layer().take(np.arange(n_children))
            own, under = none, none
        else:
            top = order[:self._n_top(n_cur)]
            pool = cur
            if below is not None:
                pool = cur.concat(below)
                top = np.concatenate([top, below.ranked()[:self._n_top(len(below))] + n_cur])
            p1, p2 = reference_parents(self.rng, pool.fitness, top, n_children, spec.tournament,
                                       spec.random_parent_probability)
            genomes = self.model.offspring(self.rng, pool.genomes, p1, p2)
            child = Layer(genomes, np.full(n_children, np.nan), np.maximum(pool.age[p1], pool.age[p2]) + 1)
            used = np.union1d(p1, p2)
            own, under = used[used < n_cur], used[used >= n_cur] - n_cur
        known = cur.fitness[elite_idx] if self.deterministic else np.full(n_elite, np.nan)
        new = Layer(cur.genomes[elite_idx], known, cur.age[elite_idx]).concat(child)
        out[:] = new.genomes
        return Layer(out, new.fitness, new.age), elite_idx, own, under

    def tell(self, fitness: np.ndarray) -> None:
        fitness = np.asarray(fitness, dtype=np.float64)
        offset = 0
        new_layers = list(self.layers) if self.layers else [Layer.empty(self.model.layout.size)]
        used: dict[int, list[np.ndarray]] = {}
        for i, _, _, own, below in self._pending:
            used.setdefault(i, []).append(own)
            used.setdefault(i - 1, []).append(below)
        parents_of = {i: np.concatenate(v) for i, v in used.items()}
        for i, layer, elite_src, _, _ in self._pending:
            layer.fitness = fitness[offset:offset + len(layer)].copy()
            offset += len(layer)
            layer.age[: len(elite_src)] += np.isin(elite_src, parents_of.get(i, np.zeros(0)))
            new_layers[i] = layer
        self.layers = new_layers
        if self._retired is not None:
            retired = self._retired
            retired.age = retired.age + np.isin(np.arange(len(retired)), parents_of.get(0, np.zeros(0)))
            self._insert(1, retired)
            self._retired = None
        self._promote()
        self._pending = None


@pytest.mark.parametrize("pool,top_size,tournament,p_random", [
    (50, 20, 4, 0.01), (50, 20, 4, 0.5), (3, 1, 4, 0.3), (2, 2, 1, 0.0), (2, 2, 3, 1.0), (1, 1, 2, 0.5),
    (300, 120, 7, 0.2), (40, 40, 2, 0.05)])
def test_parents_draw_like_the_numpy_selection(pool, top_size, tournament, p_random):
    gen = np.random.default_rng(pool * 1000 + tournament)
    fitness = gen.normal(size=pool)
    fitness[gen.random(pool) < 0.2] = -np.inf
    fitness[: pool // 3] = fitness[0]                       # ties
    top = gen.permutation(pool)[:top_size].astype(np.int64)
    for seed in range(20):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        got = _parents(handle(a), fitness, top, 37, tournament, p_random)
        want = reference_parents(b, fitness, top, 37, tournament, p_random)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
        assert a.bit_generator.state == b.bit_generator.state


def test_a_nan_fitness_wins_a_tournament_as_in_argmax():
    fitness = np.array([0.0, np.nan, 5.0, np.nan])
    top = np.arange(4, dtype=np.int64)
    for seed in range(30):
        got = _parents(handle(np.random.default_rng(seed)), fitness, top, 5, 3, 0.0)
        want = reference_parents(np.random.default_rng(seed), fitness, top, 5, 3, 0.0)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])


@pytest.mark.parametrize("settings", [
    {}, {"tournament": 1}, {"random_parent_probability": 0.4}, {"parents_from_layer_below": False},
    {"layer_size": 4, "elitism": 1, "age_gap": 2, "max_layers": 4}, {"parent_pool_fraction": 1.0, "elitism": 0},
    {"aging": "linear", "age_gap": 3, "layer_size": 9}])
@pytest.mark.parametrize("deterministic", [True, False])
def test_alps_asks_the_same_genomes_as_with_the_numpy_selection(settings, deterministic):
    spec = ALPSSpec(name="alps", **settings)
    fast = ALPS(spec, ToyModel(), np.random.default_rng(7), elitism=deterministic, deterministic=deterministic)
    ref = ReferenceALPS(spec, ToyModel(), np.random.default_rng(7), elitism=deterministic,
                        deterministic=deterministic)
    noise = np.random.default_rng(1)
    for _ in range(60):
        g1, k1 = fast.ask()
        g2, k2 = ref.ask()
        assert np.array_equal(g1, g2) and np.array_equal(k1, k2, equal_nan=True)
        fitness = np.round(g1.sum(axis=1), 1) + (0 if deterministic else noise.normal(size=len(g1)))
        fitness[::7] = -np.inf
        fast.tell(fitness)
        ref.tell(fitness)
    assert fast.rng.bit_generator.state == ref.rng.bit_generator.state
    for a, b in zip(fast.layers, ref.layers, strict=True):
        assert np.array_equal(a.genomes, b.genomes) and np.array_equal(a.age, b.age)
        assert np.array_equal(a.fitness, b.fitness)
    assert isinstance(fast.layers[0], Layer)


@pytest.mark.parametrize("n", [0, 1, 2, 7, 25, 60])
def test_rank_orders_like_lexsort_with_nan_ties_and_ages(n):
    gen = np.random.default_rng(n)
    for _ in range(30):
        fitness = np.round(gen.normal(size=n), 1)
        fitness[gen.random(n) < 0.2] = -np.inf
        fitness[gen.random(n) < 0.1] = np.nan
        fitness[gen.random(n) < 0.1] = -0.0
        age = gen.integers(0, 4, size=n)
        layer = Layer(np.zeros((n, 1)), fitness, age)
        assert np.array_equal(_rank(fitness, age), layer.ranked())


@pytest.mark.parametrize("model", [{"name": "imro"}, {"name": "rnn", "neurons": 3},
                                   {"name": "imro", "mutation_scales": 3}, {"name": "imro", "promoter": "sigma-pi"}])
@pytest.mark.parametrize("settings", [
    {}, {"random_parent_probability": 0.4, "tournament": 1},
    {"layer_size": 4, "elitism": 1, "age_gap": 2, "max_layers": 4},
    {"parents_from_layer_below": False, "layer_size": 4, "elitism": 1, "age_gap": 2, "max_layers": 5},
    {"aging": "linear", "age_gap": 1, "layer_size": 3, "elitism": 0, "parents_from_layer_below": False}])
@pytest.mark.parametrize("deterministic", [True, False])
def test_the_compiled_generation_asks_what_the_per_layer_calls_ask(model, settings, deterministic):
    _, flat = setup(parse_spec({"title": "t", "plant": {"name": "pattern", "pattern": 1}, "model": model}))
    spec = ALPSSpec(name="alps", **settings)
    fast = ALPS(spec, flat, np.random.default_rng(3), elitism=deterministic, deterministic=deterministic)
    slow = ALPS(spec, flat, np.random.default_rng(3), elitism=deterministic, deterministic=deterministic)
    slow.compiled_generation = False
    assert fast.compiled_generation
    noise, empty = np.random.default_rng(1), 0
    for _ in range(60):
        empty += sum(len(layer) == 0 for layer in fast.layers)
        g1, k1 = fast.ask()
        g2, k2 = slow.ask()
        assert np.array_equal(g1, g2) and np.array_equal(k1, k2, equal_nan=True)
        fitness = np.round(g1.sum(axis=1), 1) + (0 if deterministic else noise.normal(size=len(g1)))
        fitness[::5] = -np.inf
        fitness[1::9] = np.nan
        fast.tell(fitness)
        slow.tell(fitness)
        for a, b in zip(fast.layers, slow.layers, strict=True):
            assert np.array_equal(a.genomes, b.genomes) and np.array_equal(a.age, b.age)
            assert np.array_equal(a.fitness, b.fitness, equal_nan=True)
    assert fast.rng.bit_generator.state == slow.rng.bit_generator.state
    assert fast.generation == slow.generation == 59 and len(fast.layers) > 1
    if settings.get("layer_size") == 3:
        assert empty > 0   # a layer with no parents is bred as a random layer on this setting
