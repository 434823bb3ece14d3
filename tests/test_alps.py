"""ALPS layers and ages (coordinator.alps; thesis §4.3.1, Alg. 4.2, §6.4) on a toy problem: maximise the sum
of a small real genome."""
from __future__ import annotations

import math

import numpy as np
import pytest
from toys import ToyModel

from coordinator.alps import ALPS, Layer, age_limits
from protocol.spec import ALPSSpec

LAYER = 25
GAP = 10


def toy_fitness(genomes: np.ndarray) -> np.ndarray:
    return genomes.sum(axis=1)


def make(seed: int = 0, *, deterministic: bool = True, elitism: bool = True, **spec) -> ALPS:
    return ALPS(ALPSSpec(name="alps", **spec), ToyModel(), np.random.default_rng(seed), elitism=elitism,
                deterministic=deterministic)


def generation(search: ALPS):
    """One ask/tell; returns (genomes, known, fitness) of the generation."""
    genomes, known = search.ask()
    fitness = np.where(np.isnan(known), toy_fitness(genomes), known)
    search.tell(fitness)
    return genomes, known, fitness


def snapshot(search: ALPS) -> list[Layer]:
    return [Layer(l.genomes.copy(), l.fitness.copy(), l.age.copy()) for l in search.layers]


def rows_in(rows: np.ndarray, pool: np.ndarray) -> np.ndarray:
    """For each row of ``rows``, whether it appears in ``pool``."""
    if len(pool) == 0:
        return np.zeros(len(rows), dtype=bool)
    return (rows[:, None, :] == pool[None, :, :]).all(axis=2).any(axis=1)


def segments(search_layers_before: int, batch: np.ndarray) -> dict[int, slice]:
    """The batch lists the layers from the top down, each fully regenerated (layer_size genomes)."""
    n = search_layers_before
    return {i: slice((n - 1 - i) * LAYER, (n - i) * LAYER) for i in range(n)}


# ---- first generation ---------------------------------------------------------------------------------
def test_first_ask_tell_fills_layer_0_with_25_random_genomes_of_age_0():
    s = make()
    genomes, known = s.ask()
    assert genomes.shape == (LAYER, 6) and np.isnan(known).all()
    assert genomes.min() >= -1 and genomes.max() <= 1
    s.tell(toy_fitness(genomes))
    assert len(s.layers) == 1 and len(s.layers[0]) == LAYER
    np.testing.assert_array_equal(s.layers[0].genomes, genomes)
    np.testing.assert_array_equal(s.layers[0].fitness, toy_fitness(genomes))
    assert (s.layers[0].age == 0).all()
    g, f = s.best()
    assert f == toy_fitness(genomes).max()
    np.testing.assert_array_equal(g, genomes[np.argmax(toy_fitness(genomes))])


def test_ask_tell_protocol_errors():
    s = make()
    with pytest.raises(RuntimeError):
        s.tell(np.zeros(LAYER))
    genomes, _ = s.ask()
    with pytest.raises(RuntimeError):
        s.ask()
    with pytest.raises(ValueError):
        s.tell(np.zeros(LAYER - 1))
    s.tell(toy_fitness(genomes))
    s.ask()


# ---- age limits -----------------------------------------------------------------------------------------
def test_age_limits_polynomial_times_age_gap():
    assert age_limits(ALPSSpec(name="alps")) == [10, 20, 40, 90, 160, 250, 360, 490, 640, math.inf]
    assert age_limits(ALPSSpec(name="alps", max_layers=3, age_gap=5)) == [5, 10, math.inf]
    assert age_limits(ALPSSpec(name="alps", max_layers=1)) == [math.inf]
    assert age_limits(ALPSSpec(name="alps", aging="exponential", max_layers=5)) == [10, 20, 40, 80, math.inf]
    assert age_limits(ALPSSpec(name="alps", aging="fibonacci", max_layers=6)) == [10, 20, 30, 50, 80, math.inf]
    assert age_limits(ALPSSpec(name="alps", aging="linear", max_layers=4)) == [10, 20, 30, math.inf]


# ---- bottom-layer reset -------------------------------------------------------------------------------
def test_first_reset_at_generation_10_moves_the_bottom_up_exactly():
    s = make(1)
    generation(s)
    for gen in range(1, GAP):
        generation(s)
        assert s.generation == gen and len(s.layers) == 1   # ages stay below 10 before the first reset
    old = snapshot(s)[0]
    genomes, known, fitness = generation(s)
    assert s.generation == GAP
    # only the (single) bottom layer exists: the whole generation is the fresh layer, nothing is bred
    assert genomes.shape[0] == LAYER and np.isnan(known).all()
    assert not rows_in(genomes, old.genomes).any()
    assert len(s.layers) == 2
    np.testing.assert_array_equal(s.layers[0].genomes, genomes)
    assert (s.layers[0].age == 0).all()
    # the old bottom layer is now layer 2 (index 1), unchanged: genomes, fitness and ages
    new1 = s.layers[1]
    assert len(new1) == LAYER
    order = old.ranked()
    np.testing.assert_array_equal(new1.genomes, old.genomes[order])
    np.testing.assert_array_equal(new1.fitness, old.fitness[order])
    np.testing.assert_array_equal(new1.age, old.age[order])


def test_every_age_gap_generations_the_bottom_is_replaced_and_moves_to_layer_2():
    s = make(2)
    generation(s)
    resets = 0
    for gen in range(1, 101):
        before = snapshot(s)
        n = len(before)
        genomes, known, fitness = generation(s)
        seg = segments(n, genomes)
        bottom = genomes[seg[0]]
        if gen % GAP == 0:
            resets += 1
            assert np.isnan(known[seg[0]]).all()
            assert not rows_in(bottom, before[0].genomes).any()
            np.testing.assert_array_equal(s.layers[0].genomes, bottom)
            np.testing.assert_array_equal(s.layers[0].fitness, fitness[seg[0]])
            assert (s.layers[0].age == 0).all()
            # old bottom + layer 2's offspring, best 25 kept in layer 2 (old bottom ages < 10 < 20: none
            # of them is promoted further in this generation)
            cand_f = np.concatenate([fitness[seg[1]], before[0].fitness]) if n > 1 else before[0].fitness
            cut = np.sort(cand_f)[::-1][LAYER - 1]
            kept = rows_in(before[0].genomes, s.layers[1].genomes)
            np.testing.assert_array_equal(kept, before[0].fitness >= cut)
        else:
            # the bottom layer is bred from itself: its elites lead the batch segment
            assert not np.isnan(known[seg[0]]).all()
            assert (s.layers[0].age <= gen % GAP).all()
    assert resets == 10


# ---- sizes ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("max_layers", [3, 10])
def test_layers_never_exceed_layer_size_or_max_layers(max_layers):
    s = make(3, max_layers=max_layers)
    generation(s)
    seen = 0
    for _ in range(250):
        generation(s)
        seen = max(seen, len(s.layers))
        assert len(s.layers) <= max_layers
        assert all(len(l) <= LAYER for l in s.layers)
        for l in s.layers:
            assert l.genomes.shape == (len(l), 6) and l.age.shape == (len(l),)
            assert np.isfinite(l.fitness).all()
    # layer k + 1 is reached only past layer k's age limit (10, 20, 40, 90, 160, 250, ...)
    assert seen == (3 if max_layers == 3 else 6)


def test_evaluations_per_generation_is_the_sum_of_the_layer_sizes():
    s = make(4)
    genomes, known = s.ask()
    assert len(genomes) == LAYER
    s.tell(toy_fitness(genomes))
    for _ in range(120):
        n = len(s.layers)
        genomes, known = s.ask()
        assert len(genomes) == len(known) == LAYER * n       # every layer is regenerated at full size
        fitness = np.where(np.isnan(known), toy_fitness(genomes), known)
        s.tell(fitness)
        # of the generation's genomes, the bottom layer(s) that were not promoted are stored as evaluated
        total = sum(len(l) for l in s.layers)
        assert total <= LAYER * len(s.layers)


# ---- ageing and promotion ---------------------------------------------------------------------------------
def test_ages_below_each_layers_limit_after_every_generation():
    s = make(5)
    generation(s)
    limits = age_limits(s.spec)
    promoted_up = False
    for _ in range(300):
        generation(s)
        for i, l in enumerate(s.layers[:-1] if len(s.layers) == s.spec.max_layers else s.layers):
            assert (l.age < limits[i]).all(), f"layer {i} holds age {l.age.max()} >= {limits[i]}"
        if len(s.layers) > 2 and len(s.layers[2]):
            promoted_up = True
    assert promoted_up   # layer 3 is reached only by age promotion out of layer 2


def _seeded_single_layer(age: int, seed: int = 6) -> tuple[ALPS, Layer]:
    s = make(seed)
    generation(s)
    l0 = s.layers[0]
    s.layers = [Layer(l0.genomes.copy(), l0.fitness.copy(), np.full(LAYER, age, dtype=np.int64))]
    return s, s.layers[0]


def test_individuals_reaching_the_age_limit_move_up():
    s, old = _seeded_single_layer(GAP - 1)       # one short of layer 0's limit of 10
    genomes, known, fitness = generation(s)
    assert s.generation == 1 and len(genomes) == LAYER
    assert len(s.layers) == 2
    l0, l1 = s.layers
    # children are aged max(parents) + 1 = 10 = the limit: all move up; elites move up iff they were parents
    assert len(l0) + len(l1) == LAYER
    assert len(l1) >= LAYER - 3
    assert (l1.age == GAP).all() and (l0.age == GAP - 1).all()
    union = np.concatenate([l0.genomes, l1.genomes])
    assert rows_in(genomes, union).all()
    # a mover keeps its genome and fitness
    for l in (l0, l1):
        for g, f in zip(l.genomes, l.fitness):
            k = np.nonzero((genomes == g).all(axis=1))[0]
            assert k.size and fitness[k[0]] == f


def test_individuals_over_the_age_limit_move_up_and_the_bottom_refills():
    s, old = _seeded_single_layer(15)
    generation(s)
    l0, l1 = s.layers
    assert len(l0) == 0 and len(l1) == LAYER and (l1.age >= 15).all()
    # an empty bottom layer is refilled with random genomes of age 0
    genomes, known, fitness = generation(s)
    assert len(genomes) == 2 * LAYER
    assert len(s.layers[0]) == LAYER and (s.layers[0].age == 0).all()
    assert s.layers[0].genomes.min() >= -1 and s.layers[0].genomes.max() <= 1


def _elite_ages_follow_parenthood(s: ALPS, generations: int, *, above_too: bool, fresh_only: bool = False) -> int:
    """Check, generation by generation, that layer 0's elites age by one iff they were parents (in layer 0's
    breeding, or also in the layer above's when ``above_too``). Returns how many elites were checked.
    ``fresh_only``: check only the generation after a reset, when layer 0 holds fresh random genomes, so
    that no copy of one of them can be elsewhere and a parent genome identifies the individual."""
    checked = 0
    for _ in range(generations):
        before = snapshot(s)[0]
        s.model.calls.clear()
        generation(s)
        if s.generation % GAP == 0 or (fresh_only and s.generation % GAP != 1):
            continue
        # offspring() is called layer by layer from the top down: the last call breeds layer 0
        own = np.concatenate(s.model.calls[-1])
        above = np.concatenate([np.concatenate(c) for c in s.model.calls[:-1]]) if above_too and \
            len(s.model.calls) > 1 else np.zeros((0, own.shape[1]))
        l0 = s.layers[0]
        for j, e in enumerate(before.ranked()[:3]):
            # elites stay at the front of layer 0 (nothing leaves layer 0 by age between resets)
            np.testing.assert_array_equal(l0.genomes[j], before.genomes[e])
            assert l0.fitness[j] == before.fitness[e]
            g = before.genomes[e:e + 1]
            was_parent = rows_in(g, own)[0] or rows_in(g, above)[0]
            assert l0.age[j] == before.age[e] + int(was_parent), (s.generation, j)
            checked += 1
    return checked


def test_age_increments_only_for_parents():
    s = make(7)
    generation(s)
    assert _elite_ages_follow_parenthood(s, 9, above_too=False) == 27
    for l in s.layers:
        assert l.age.max() <= s.generation
    # children are aged max(parents' ages) + 1 (layer 0 breeds from itself only)
    s = make(7)
    generation(s)
    for _ in range(GAP - 1):
        before = snapshot(s)[0]
        s.model.calls.clear()
        generation(s)
        a, b = s.model.calls[-1]
        child_age = s.layers[0].age[3:]
        assert len(child_age) == len(a) == LAYER - 3
        for r in range(len(a)):
            ages_a = before.age[(before.genomes == a[r]).all(axis=1)]
            ages_b = before.age[(before.genomes == b[r]).all(axis=1)]
            possible = {int(max(x, y)) + 1 for x in ages_a for y in ages_b}
            assert int(child_age[r]) in possible


def test_a_parent_ages_even_when_it_breeds_only_for_the_layer_above():
    """§4.3.1: 'An individual's age is only incremented in a generation if it was used as a parent in that
    generation'. The elites of layer i-1 survive in place, so being a parent for layer i must age them too.
    Uniform tournaments over whole layers make 'parent above only' common."""
    s = make(13, tournament=1, parent_pool_fraction=1.0)
    generation(s)
    for _ in range(GAP):
        generation(s)          # up to the first reset: two layers from here on
    assert len(s.layers) == 2
    assert _elite_ages_follow_parenthood(s, 60, above_too=True, fresh_only=True) == 3 * 6


# ---- elitism ---------------------------------------------------------------------------------------------
def _check_elites(deterministic: bool):
    s = make(8, deterministic=deterministic)
    generation(s)
    checked = 0
    for gen in range(1, 80):
        before = snapshot(s)
        n = len(before)
        genomes, known = s.ask()
        seg = segments(n, genomes)
        for i in range(n):
            part, kn = genomes[seg[i]], known[seg[i]]
            if i == 0 and gen % GAP == 0:
                assert np.isnan(kn).all()
                continue
            layer = before[i]
            e = min(3, len(layer))
            top = layer.ranked()[:e]
            np.testing.assert_array_equal(part[:e], layer.genomes[top])   # unchanged, at the front
            if deterministic:
                np.testing.assert_array_equal(kn[:e], layer.fitness[top])
            else:
                assert np.isnan(kn[:e]).all()
            assert np.isnan(kn[e:]).all()
            checked += 1
        fitness = np.where(np.isnan(known), toy_fitness(genomes), known)
        s.tell(fitness)
    assert checked > 100


def test_elites_unchanged_at_front_with_known_fitness_when_deterministic():
    _check_elites(True)


def test_elites_unchanged_at_front_with_nan_fitness_when_not_deterministic():
    _check_elites(False)


def test_elitism_off_means_every_genome_is_evaluated_and_bred():
    s = make(9, elitism=False, deterministic=False)
    generation(s)
    for _ in range(15):
        before = snapshot(s)
        genomes, known = s.ask()
        assert np.isnan(known).all()
        assert not rows_in(genomes[-LAYER:], before[0].genomes).all()
        s.tell(toy_fitness(genomes))


def test_elite_ranking_ties_go_to_the_older():
    layer = Layer(np.arange(8.0).reshape(4, 2), np.array([1.0, 2.0, 2.0, 0.5]), np.array([0, 1, 3, 9]))
    np.testing.assert_array_equal(layer.ranked(), [2, 1, 0, 3])


# ---- search behaviour ------------------------------------------------------------------------------------
def test_best_fitness_improves_over_100_generations_and_never_drops():
    s = make(10)
    _, _, f0 = generation(s)
    start = f0.max()
    history = [s.best()[1]]
    for _ in range(100):
        generation(s)
        history.append(s.best()[1])
    assert all(b >= a for a, b in zip(history, history[1:]))   # deterministic elitism keeps the best
    assert history[-1] > start + 3.0                              # genome of 6 genes in [-1, 1] at start
    assert history[-1] > 6.0                                      # beyond the initial range's maximum


def test_same_seed_same_asked_genomes_different_seed_differs():
    def sequence(seed):
        s = make(seed)
        out = []
        for _ in range(30):
            genomes, known = s.ask()
            out.append(genomes.copy())
            s.tell(np.where(np.isnan(known), toy_fitness(genomes), known))
        return out

    a, b, c = sequence(11), sequence(11), sequence(12)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c[0])
    assert any(x.shape != y.shape or not np.array_equal(x, y) for x, y in zip(a[1:], c[1:]))


# ---- against an independent port of the original code's ALPS ------------------------------------------
def _trace(search, generations: int) -> list[list[dict]]:
    rows = []
    for _ in range(generations):
        genomes, known = search.ask()
        search.tell(np.where(np.isnan(known), toy_fitness(genomes), known))
        rows.append(search.summary())
    return rows


def port_differences(first_seed: int = 0, runs: int = 30, generations: int = 45) -> list[str]:
    """How our ALPS with the original code's settings differs from tests/code_alps.py over ``runs`` seeds each
    (ours from ``first_seed``, the port's from ``first_seed + 1000``): the mean number of layers and layer sizes
    generation by generation, the mean ages where both have at least 10 non-empty samples (a layer a cohort is
    just leaving is empty in most runs), each more than 4 standard errors plus a slack apart, and the best
    fitness reached (Mann-Whitney). [] if they agree."""
    from code_alps import CODE_SETTINGS, CodeALPS
    from scipy import stats
    spec = ALPSSpec(name="alps", **CODE_SETTINGS)
    ours = [_trace(ALPS(spec, ToyModel(), np.random.default_rng(first_seed + s)), generations) for s in range(runs)]
    port = [_trace(CodeALPS(ToyModel(), np.random.default_rng(first_seed + 1000 + s)), generations)
            for s in range(runs)]

    def ages(traces, g, layer):
        return [t[g][layer]["mean_age"] for t in traces if len(t[g]) > layer and t[g][layer]["size"]]

    def differ(a: list[float], b: list[float], slack: float) -> bool:
        """Means more than 4 standard errors (Welch) plus ``slack`` apart."""
        se = math.sqrt(np.var(a) / len(a) + np.var(b) / len(b))
        return abs(np.mean(a) - np.mean(b)) >= 4 * se + slack

    out = []
    for g in range(generations):
        layers = [[len(t[g]) for t in side] for side in (ours, port)]
        if differ(*layers, 0.1):
            out.append(f"generation {g}: {np.mean(layers[0]):.2f} layers, the port {np.mean(layers[1]):.2f}")
        for layer in range(len(ours[0][g])):
            sizes = [[t[g][layer]["size"] if len(t[g]) > layer else 0 for t in side] for side in (ours, port)]
            if differ(*sizes, 0.5):
                out.append(f"generation {g} layer {layer}: mean size {np.mean(sizes[0]):.1f}, the port "
                           f"{np.mean(sizes[1]):.1f}")
            a, b = ages(ours, g, layer), ages(port, g, layer)
            if min(len(a), len(b)) >= 10 and differ(a, b, 0.5):
                out.append(f"generation {g} layer {layer}: mean age {np.mean(a):.2f}, the port {np.mean(b):.2f}")
    best = [[max(l["best"] for l in t[-1]) for t in side] for side in (ours, port)]
    p = stats.mannwhitneyu(*best).pvalue
    if p <= BEST_P:
        out.append(f"best fitness: Mann-Whitney p = {p:.4f}")
    return out


# Under the same behaviour the Mann-Whitney p-value is uniform: that gate alone refuses BEST_P (1 %) of harmless
# re-draws (changes to how the search uses its random numbers). Re-drawn with the first seeds 100, 200, ...,
# 4000 (`python tests/test_alps.py`), the whole comparison refused none of the 40 re-draws (fixed tolerances of
# 2 on the mean layer sizes, instead of standard errors, refused 3 of them).
BEST_P = 0.01


def test_alps_with_the_codes_settings_behaves_as_an_independent_port_of_the_code():
    """With the original code's settings (elitism 4, tournament over the whole layer and the one below), the
    layers' sizes and mean ages generation by generation, and the best fitness reached, agree with
    tests/code_alps.py, written separately from the code's description (30 seeds each). The seeds are fixed, so
    the outcome is a fixed fact of this code; see BEST_P for how often a re-draw would fail."""
    assert port_differences() == []


if __name__ == "__main__":   # the false-failure rate of the comparison above, over 40 re-draws
    failed = [k for k in range(1, 41) if port_differences(100 * k)]
    print(f"{len(failed)} of 40 re-draws differ: first seeds {[100 * k for k in failed]}")
