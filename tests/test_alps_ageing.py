"""ALPS ageing of the retired bottom layer, the order of re-queued work, and void (-inf) fitness through ALPS, the
FGA and RunDriver. Bus-free and deterministic (fixed seeds, a toy model, a fake clock)."""
from __future__ import annotations

import numpy as np
import pytest
from toys import ToyModel

from coordinator.alps import ALPS, Layer, age_limits
from coordinator.dispatch import Dispatcher, WorkItem
from coordinator.experiment import RunDriver, run_one
from coordinator.fga import FGA
from protocol.spec import ALPSSpec, ExperimentSpec, FGASpec
from workers.evaluate import evaluate

LAYER = 25
GAP = 10


def make_alps(seed: int, **spec) -> ALPS:
    return ALPS(ALPSSpec(name="alps", **spec), ToyModel(), np.random.default_rng(seed))


def toy_generation(search, void=lambda g: np.zeros(len(g), bool)) -> tuple[np.ndarray, np.ndarray]:
    """One ask/tell on the toy problem (maximise the genome's sum); rows where ``void(genomes)`` are -inf."""
    genomes, known = search.ask()
    fitness = np.where(np.isnan(known), genomes.sum(axis=1), known)
    fitness = np.where(np.isnan(known) & void(genomes), -np.inf, fitness)
    search.tell(fitness)
    return genomes, fitness


def find(rows: np.ndarray, genome: np.ndarray) -> np.ndarray:
    return np.nonzero((rows == genome).all(axis=1))[0]


# ---- the retired bottom layer ages when it bred for the layer above ---------------------------------------
def test_on_a_reset_the_retired_bottom_members_that_bred_for_layer_2_age_by_one():
    """§4.3.1: an individual ages in a generation in which it was a parent. On a reset generation the old
    bottom layer still breeds for layer 2 (parents from the layer below) before it retires into layer 2: its
    members that were parents arrive there one year older, the others with their age unchanged."""
    s = make_alps(22, tournament=1, parent_pool_fraction=1.0)
    toy_generation(s)
    while s.generation < 2 * GAP - 1:
        toy_generation(s)
    assert len(s.layers) == 2
    s.layers[0].age[:] = 3                                    # one known age, below every limit
    genomes, known = s.ask()
    assert s.generation == 2 * GAP                            # a reset generation
    retired = Layer(s.layers[0].genomes.copy(), s.layers[0].fitness.copy(), s.layers[0].age.copy())
    (below,) = [p[4] for p in s._pending if p[0] == 1]       # retired members used as parents for layer 2
    fitness = np.where(np.isnan(known), genomes.sum(axis=1), known)
    s.tell(fitness)
    parents = nonparents = 0
    for j, g in enumerate(retired.genomes):
        if find(genomes, g).size or find(retired.genomes, g).size > 1:   # a copy of it: not identifiable
            continue
        where = find(s.layers[1].genomes, g)
        if where.size != 1:                                   # it did not make the cut into layer 2
            continue
        was_parent = j in below
        assert s.layers[1].age[where[0]] == 3 + was_parent, (j, was_parent)
        parents += was_parent
        nonparents += not was_parent
    assert parents >= 3 and nonparents >= 1


# ---- re-queued work: FIFO among itself, ahead of fresh rows ----------------------------------------------
class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def item(key: str, b: int) -> WorkItem:
    idx = np.arange(b, dtype=np.int64)
    return WorkItem(key, np.ones((b, 2)), np.zeros((b, 1)), idx)


def test_requeued_batches_go_out_again_in_the_order_they_were_requeued_before_fresh_rows():
    """The documented order (coordinator.dispatch ``_Level``): re-queued ranges first, first re-queued first
    out, then the fresh rows. ``expire`` re-queues in lease order; ``worker_lost`` calls re-queue in call order."""
    clock = FakeClock()
    d = Dispatcher(10.0, clock, max_batch=2)
    d.submit(item("x", 10))
    leased = [d.pull(w, 2) for w in "ABC"]                   # rows 0:2 to A, 2:4 to B, 4:6 to C
    clock.t += 10.0
    assert d.expire() == [lease.batch_id for lease in leased]
    again = [d.pull("D", 2) for _ in range(4)]
    assert [(l.offset, l.reissue) for l in again] == [(0, True), (2, True), (4, True), (6, False)]
    d.worker_lost("D")                                        # D held 0:2, 2:4, 4:6 (re-issued) and 6:8
    d2 = Dispatcher(1000.0, clock, max_batch=2)
    d2.submit(item("y", 6))
    a, b = d2.pull("A", 2), d2.pull("B", 2)
    d2.worker_lost("B")
    d2.worker_lost("A")
    assert [d2.pull("E", 2).offset for _ in range(3)] == [b.offset, a.offset, 4]
    assert [d.pull("E", 2).offset for _ in range(5)] == [0, 2, 4, 6, 8]


# ---- void (-inf) fitness ---------------------------------------------------------------------------------
def void_third(genomes: np.ndarray) -> np.ndarray:
    """About a third of all genomes, children included, by a fixed function of the genome."""
    return np.floor(np.abs(genomes).sum(axis=1) * 1000) % 3 == 0


def test_alps_void_evaluations_are_never_best_never_elites_nor_parents_and_still_age():
    s = make_alps(4, random_parent_probability=0.0)
    toy_generation(s, void_third)
    voids = 0
    limits = age_limits(s.spec)
    for _ in range(40):
        s.model.calls.clear()
        before = [Layer(l.genomes.copy(), l.fitness.copy(), l.age.copy()) for l in s.layers]
        genomes, fitness = toy_generation(s, void_third)
        voids += int(np.isneginf(fitness).sum())
        finite = [l.fitness[np.isfinite(l.fitness)] for l in s.layers]
        g, f = s.best()
        assert np.isfinite(f) and f == max(x.max() for x in finite if x.size)
        for a, b in s.model.calls:                            # parents come from the ranked top of a layer
            for parent in np.concatenate([a, b]):
                rows = [l.fitness[find(l.genomes, parent)] for l in before]
                assert np.isfinite(np.concatenate(rows)).any()
        for i, layer in enumerate(s.layers[:-1]):
            assert (layer.age < limits[i]).all()
    assert voids > 300


def test_fga_accepts_void_fitness_ranks_it_last_and_never_breeds_from_it():
    spec = FGASpec(name="fga", population=20, children=10, random_parent_probability=0.0, maximum_age=1000)
    s = FGA(spec, ToyModel(), np.random.default_rng(3))
    toy_generation(s, void_third)
    voids = 0
    for _ in range(20):
        s.model.calls.clear()
        finite_before = s.genomes[np.isfinite(s.fitness)]
        _, fitness = toy_generation(s, void_third)
        voids += int(np.isneginf(fitness).sum())
        k = int(np.isfinite(s.fitness).sum())
        assert np.isneginf(s.fitness[k:]).all() and np.isfinite(s.best()[1])
        assert (np.diff(s.fitness[:k]) <= 0).all()
        for a, b in s.model.calls:
            for parent in np.concatenate([a, b]):
                assert find(finite_before, parent).size
    assert voids > 40
    genomes, _ = s.ask()
    with pytest.raises(ValueError, match="NaN"):
        s.tell(np.full(len(genomes), np.nan))


SPEC = ExperimentSpec.model_validate({"plant": {"name": "single-pole"}, "model": {"name": "imro"},
                                      "budget": {"evaluations": 150}, "runs": 1})


def test_run_driver_counts_void_evaluations_never_takes_one_as_best_and_keeps_them_over_a_checkpoint():
    driver = RunDriver(SPEC, 0)
    delivered = []
    while (req := driver.request()) is not None:
        fitness = evaluate(driver.task, driver.model, req.genomes, req.starts, req.seeds).fitness.copy()
        fitness[req.indices % 4 == 0] = -np.inf              # evaluation 1 (index 0) is void
        delivered.append(fitness)
        driver.deliver(fitness)
        if driver.at_generation_boundary and not driver.finished and driver.generations == 1:
            driver = RunDriver.restore(SPEC, driver.state())
    res = driver.result()
    assert res.void_evaluations == int(np.isneginf(np.concatenate(delivered)).sum()) > 0
    assert np.isfinite(res.best_fitness) and res.best_fitness == max(f for _, f in res.curve)
    assert res.curve[0][0] > 1 and all(np.isfinite(f) for _, f in res.curve)
    assert res.final_genome and np.isfinite(res.final_genome).all()
    clean = run_one(SPEC, 0, evaluate)
    assert clean.void_evaluations == 0
