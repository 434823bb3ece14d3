"""GenomeLayout.mutate, compiled (models.genome_mutation), gives bit for bit the genomes of its numpy
formulation, written out here as the reference, and leaves the Generator in the same state."""
from __future__ import annotations

import numpy as np
import pytest

from models.genome import GenomeLayout, LayoutBuilder
from models.imro import IMROConfig
from models.rnn import RNNConfig


def reference_mutate(layout: GenomeLayout, rng: np.random.Generator, genomes: np.ndarray, rate: float,
                     scales: int = 1) -> np.ndarray:
    """Mutation as numpy calls: a step per hit scalar (with ``scales`` > 1 its range first scaled by a drawn
    decade), clip, then one flipped bit per hit mask unit."""
    g = np.array(genomes, dtype=np.float64, copy=True)
    n = g.shape[0]
    hit = (rng.random((n, layout.size)) < rate) & ~layout.is_mask & (layout.delta > 0)
    u = rng.random((n, layout.size))
    d = layout.delta
    if scales > 1:
        d = layout.delta * 10.0 ** -rng.integers(0, scales, size=(n, layout.size))
        d = np.where(layout.integer, np.maximum(1.0, np.floor(d)), d)
    step_real = (2.0 * u - 1.0) * d
    step_int = np.floor(u * (2.0 * d + 1.0)) - d
    g += np.where(hit, np.where(layout.integer, step_int, step_real), 0.0)
    np.clip(g, layout.clip_low, layout.clip_high, out=g)
    for positions in layout._mask_units:
        flip = rng.random(n) < rate
        which = rng.integers(0, positions.shape[0], size=n)
        rows = np.nonzero(flip)[0]
        cols = positions[which[rows]]
        g[rows, cols] = 1.0 - g[rows, cols]
    return g


def toy_layout() -> GenomeLayout:
    b = LayoutBuilder()
    b.scalar("theta", 0.0, 1.0, 0.5)
    b.vector("x", 3, -1.0, 1.0, 0.25)
    b.scalar("level", -128, 128, 64, integer=True)
    b.mask("one", 1)
    b.mask("bits", 5)
    b.scalar("fixed", 0.0, 1.0, 0.0)
    return b.build()


LAYOUTS = {"imro": lambda: IMROConfig(n_inputs=4, n_outputs=1).layout(),
           "imro-pattern": lambda: IMROConfig(n_inputs=1, n_outputs=1, n_regulatory=3).layout(),
           "rnn": lambda: RNNConfig(n_inputs=6, n_outputs=1).layout(), "toy": toy_layout}


# PCG64 computes only the steps' uniforms that are read (jumping over the rest); MT19937 draws every one
GENERATORS = {"pcg64": np.random.default_rng, "mt19937": lambda seed: np.random.Generator(np.random.MT19937(seed))}


@pytest.mark.parametrize("name", sorted(LAYOUTS))
@pytest.mark.parametrize("rate", [0.0, 0.1, 0.5, 1.0])
@pytest.mark.parametrize("generator", sorted(GENERATORS))
def test_mutate_is_bit_identical_to_the_numpy_formulation(name, rate, generator):
    layout = LAYOUTS[name]()
    for seed in range(6):
        pop = layout.random(np.random.default_rng(100 + seed), 1 + 7 * seed)
        a, b = GENERATORS[generator](seed), GENERATORS[generator](seed)
        got, want = layout.mutate(a, pop, rate), reference_mutate(layout, b, pop, rate)
        assert got.tobytes() == want.tobytes()
        np.testing.assert_equal(a.bit_generator.state, b.bit_generator.state)   # MT19937's holds an array


def test_mutate_keeps_nan_signed_zeros_and_infinities_as_numpy_clips_them():
    layout = toy_layout()
    pop = np.tile(layout.random(np.random.default_rng(0), 1), (40, 1))
    pop[0::4, 0] = np.nan
    pop[1::4, 0] = -0.0
    pop[2::4, 1] = np.inf
    pop[3::4, 1] = -np.inf
    pop[::5, 2] = 1.0            # at the clip bound
    for rate in (0.0, 0.3, 1.0):
        a, b = np.random.default_rng(3), np.random.default_rng(3)
        assert layout.mutate(a, pop, rate).tobytes() == reference_mutate(layout, b, pop, rate).tobytes()


def test_mutate_of_no_genomes_draws_nothing_and_leaves_the_input_alone():
    layout = toy_layout()
    rng = np.random.default_rng(5)
    before = rng.bit_generator.state
    assert layout.mutate(rng, np.zeros((0, layout.size)), 0.5).shape == (0, layout.size)
    assert rng.bit_generator.state == before
    pop = layout.random(np.random.default_rng(1), 4)
    copy = pop.copy()
    layout.mutate(rng, pop, 1.0)
    assert np.array_equal(pop, copy)


def reference_crossover(layout: GenomeLayout, rng: np.random.Generator, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Uniform crossover as numpy calls: one draw per crossover unit of each child, ``a`` below 0.5."""
    take_a = rng.random((a.shape[0], layout.n_crossover_units)) < 0.5
    return np.where(take_a[:, layout.crossover_unit], a, b)


@pytest.mark.parametrize("name", sorted(LAYOUTS))
@pytest.mark.parametrize("scales", [1, 3])
@pytest.mark.parametrize("generator", sorted(GENERATORS))
def test_offspring_is_bit_identical_to_numpy_crossover_then_mutation(name, scales, generator):
    layout = LAYOUTS[name]()
    for seed in range(5):
        pool = layout.random(np.random.default_rng(200 + seed), 3 + 5 * seed)
        pick = np.random.default_rng(300 + seed)
        p1, p2 = pick.integers(0, len(pool), size=(2, 2 + 4 * seed))
        a, b = GENERATORS[generator](seed), GENERATORS[generator](seed)
        got = layout.offspring(a, pool, p1, p2, 0.3, scales)
        child = reference_crossover(layout, b, pool[p1], pool[p2])
        want = reference_mutate(layout, b, child, 0.3, scales)
        assert got.tobytes() == want.tobytes()
        np.testing.assert_equal(a.bit_generator.state, b.bit_generator.state)   # MT19937's holds an array


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_crossover_is_bit_identical_to_the_numpy_formulation(name):
    layout = LAYOUTS[name]()
    for seed in range(5):
        a, b = (layout.random(np.random.default_rng(400 + seed + k), 1 + 6 * seed) for k in (0, 50))
        r1, r2 = np.random.default_rng(seed), np.random.default_rng(seed)
        assert layout.crossover(r1, a, b).tobytes() == reference_crossover(layout, r2, a, b).tobytes()
        assert r1.bit_generator.state == r2.bit_generator.state
