"""CMA-ES (coordinator/cmaes.py): genome decoding, determinism per (seed, run), checkpoints by replay, IPOP
restarts, void fitness, and a real run through the RunDriver."""
from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from coordinator.cmaes import CMAES
from coordinator.experiment import make_search, run_one
from protocol.spec import parse_spec
from workers.evaluate import evaluate
from workers.setup import setup


def _spec(model="imro", plant="single-pole", **search):
    return parse_spec({"seed": 4, "plant": {"name": plant}, "model": {"name": model},
                       "search": {"name": "cma-es", **search}, "budget": {"evaluations": 600}})


def _search(spec, run=0) -> CMAES:
    task, model = setup(spec)
    return make_search(spec, task, model, run)


def test_decoding_keeps_integers_masks_and_constants_in_the_layout():
    search = _search(_spec())
    layout = search.model.layout
    centre = search.decode(np.zeros((1, len(search.free))))[0]
    const = layout.init_low == layout.init_high
    assert (centre[const] == layout.init_low[const]).all()                 # the IMRO input levels (128)
    genomes, known = search.ask()
    assert np.isnan(known).all() and genomes.shape == (len(search), layout.size)
    assert (genomes[:, layout.integer] == np.round(genomes[:, layout.integer])).all()
    assert set(np.unique(genomes[:, layout.is_mask])) <= {0.0, 1.0}
    assert (genomes[:, const] == layout.init_low[const]).all()
    assert len(np.unique(genomes[:, ~const & ~layout.is_mask & ~layout.integer])) > 10   # real genes spread


def test_a_receptor_that_starts_clear_is_still_searched():
    """IMRO's receptor mask starts clear (init range [0, 0]) but is a searched gene: y = 0 decodes to clear bits,
    y > 1 sets them."""
    spec = parse_spec({"seed": 4, "plant": {"name": "single-pole"}, "model": {"name": "imro", "receptor": True},
                       "search": {"name": "cma-es"}, "budget": {"evaluations": 600}})
    search = _search(spec)
    layout = search.model.layout
    cols = np.array([i for i, n in enumerate(layout.names) if n.startswith("receptor.R")])
    assert np.isin(cols, search.free).all()
    y = np.zeros((2, len(search.free)))
    y[1, np.searchsorted(search.free, cols)] = 1.5
    g = search.decode(y)
    assert (g[0, cols] == 0).all() and (g[1, cols] == 1).all()

def test_a_run_depends_only_on_seed_and_run_not_on_interleaving_or_global_numpy_state():
    spec = _spec()
    alone = _search(spec, 1)
    a = [alone.ask()[0]]
    alone.tell(np.arange(len(a[0]), dtype=float))
    a.append(alone.ask()[0])
    other, mixed = _search(spec, 2), _search(spec, 1)
    np.random.seed(123)
    b = [mixed.ask()[0]]
    other.ask()
    np.random.random(1000)
    mixed.tell(np.arange(len(b[0]), dtype=float))
    b.append(mixed.ask()[0])
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[0], _search(spec, 2).ask()[0])             # another run, other samples


def test_restore_replays_to_the_same_next_generation():
    spec = _spec(model="rnn", plant="double-pole")
    search = _search(spec)
    rng = np.random.default_rng(0)
    for _ in range(5):
        g, _ = search.ask()
        search.tell(rng.normal(size=len(g)))
    state = search.state()
    fresh = _search(spec)
    fresh.restore(state)
    assert fresh.generation == 5 and fresh.best_fitness == search.best_fitness
    assert np.array_equal(fresh.ask()[0], search.ask()[0])
    with pytest.raises(RuntimeError, match="between generations"):
        search.state()


def test_flat_fitness_restarts_with_twice_the_population():
    search = _search(_spec(population=6))
    sizes = []
    for _ in range(30):
        g, _ = search.ask()
        sizes.append(len(g))
        search.tell(np.zeros(len(g)))          # nothing to learn: cma's flat-fitness rule stops the search
    assert search.restarts >= 2 and sizes[0] == 6 and 12 in sizes and 24 in sizes
    assert max(sizes) <= 6 * 2 ** 5


def test_void_fitness_is_the_worst_and_nan_is_refused():
    search = _search(_spec())
    g, _ = search.ask()
    f = np.linspace(0, 1, len(g))
    f[0] = -np.inf
    search.tell(f)
    assert search.best_fitness == 1.0
    g, _ = search.ask()
    with pytest.raises(ValueError, match="NaN"):
        search.tell(np.full(len(g), np.nan))


def test_fgrn_is_refused_in_one_line():
    with pytest.raises(ValidationError, match="cma-es needs a fixed-layout genome"):
        _spec(model="fgrn")


def test_cma_es_solves_the_single_pole_and_chunks_do_not_change_it():
    spec = _spec()
    whole = run_one(spec, 0, evaluate, chunk=None)
    rows = run_one(spec, 0, evaluate, chunk=7)
    assert whole.solved and whole.best_fitness == 100_000       # seed 4, run 0: solved within 600 evaluations
    assert (whole.evaluations_to_success, whole.curve, whole.final_genome) == \
        (rows.evaluations_to_success, rows.curve, rows.final_genome)
