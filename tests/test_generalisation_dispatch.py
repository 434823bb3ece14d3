"""Generalisation grids as work items: the coordinator runs no rollouts, workers evaluate a finished run's grid
(leased, re-queued, deduplicated like any rows), and the stored runs are bit-identical to in-process runs.

The coordinator is driven without a bus: the test calls the loop's steps (deliver, expire, feed) and plays the
workers through the real wire path (PullRequest -> ``_on_work`` -> encoded Batch -> ``evaluate_batch`` -> encoded
Result -> ``_on_result``). While the coordinator's steps run, every rollout entry point raises.
"""
from __future__ import annotations

import contextlib

import msgpack
import numpy as np
import pytest

import workers.evaluate
import workers.rollout
from coordinator.experiment import run_one, setup
from coordinator.service import Coordinator
from coordinator.store import Store, experiment_id
from grn.thesis_tables import ROWS
from plants.kinds import STATUS_REFUSED
from protocol import codec
from protocol.bus import BusOptions
from protocol.messages import Ack, Batch, Result
from protocol.spec import parse_spec
from workers.evaluate import evaluate, generalisation, grid_inputs, grid_rows, grid_summary
from workers.service import _Setups, evaluate_batch, pull_request


def thesis_spec(slug: str, runs: int = 2, evaluations: int = 200):
    """A Table 7.5 / 7.7 row's spec (grn.thesis_tables) with a small run count and budget."""
    (row,) = [r for r in ROWS if r.slug == slug]
    data = dict(row.spec, runs=runs, budget={**row.spec["budget"], "evaluations": evaluations})
    return parse_spec(data)


POLE = "t7.5-imro-spb-bb"               # single pole, random starts, Whitley's 625 states x 1,000 steps
CAR = "t7.7-imro-mountain-car"          # mountain car, 10 x 10 states, stop_at_success = false


@contextlib.contextmanager
def no_rollouts():
    """Every rollout entry point raises inside the block (the coordinator's side must not simulate)."""
    def refuse(*args, **kwargs):
        raise AssertionError("the coordinator ran a rollout")
    saved = workers.evaluate.rollout_batch, workers.rollout.rollout_batch, workers.evaluate.rollout
    workers.evaluate.rollout_batch = workers.rollout.rollout_batch = workers.evaluate.rollout = refuse
    try:
        yield
    finally:
        workers.evaluate.rollout_batch, workers.rollout.rollout_batch, workers.evaluate.rollout = saved


class Harness:
    """A coordinator on ``db`` without a bus, its loop's steps run by hand, and workers played by the test."""

    def __init__(self, db, **kw) -> None:
        self.coord = Coordinator(BusOptions(namespace="t"), str(db), checkpoint_interval_s=0.0, **kw)
        self.store = Store(db)
        self.setups = _Setups()

    def admit(self, spec, resume: bool = False) -> str:
        eid = experiment_id(spec)
        with no_rollouts():
            self.coord._admit(self.store, eid, spec, resume=resume)
        return eid

    def tick(self) -> None:
        """One pass of the coordinator's loop after admissions: deliver finished items, expire, feed."""
        with no_rollouts():
            self.coord._deliver_finished(self.store)
            self.coord._expire_leases()
            self.coord._feed(self.store)

    def pull(self, worker: str = "w", capacity: int = 256) -> Batch | None:
        """A worker's pull, through the codec as on the wire."""
        reply = self.coord._on_work(codec.encode(pull_request(worker, capacity)), "grn/t/work")
        msg = codec.decode(codec.encode(reply))
        return msg if isinstance(msg, Batch) else None

    def answer(self, batch: Batch, worker: str = "w") -> Ack:
        result = evaluate_batch(batch, self.setups, worker)
        ack = self.coord._on_result(codec.encode(result), "grn/t/result")
        return codec.decode(codec.encode(ack))

    def work(self, until, worker: str = "w", capacity: int = 256, limit: int = 10_000) -> list[Batch]:
        """Tick and serve batches until ``until()``; returns the batches served."""
        served = []
        for _ in range(limit):
            self.tick()
            if until():
                return served
            batch = self.pull(worker, capacity)
            if batch is not None:
                assert self.answer(batch, worker).accepted
                served.append(batch)
        raise AssertionError("the experiment did not get there")

    def experiment(self, eid: str):
        return self.coord.experiments[eid]


def references(spec) -> list:
    return [run_one(spec, r, evaluate, generalisation) for r in range(spec.runs)]


# ------------------------------------------------------------------------------------------ the split


@pytest.mark.parametrize("slug", [POLE, CAR])
def test_grid_rows_cut_in_any_pieces_summarise_to_the_in_process_record(slug):
    spec = thesis_spec(slug)
    task, model = setup(spec)
    genome = np.asarray(run_one(spec, 0, evaluate).final_genome)
    whole = generalisation(task, model, genome)
    genomes, starts, seeds = grid_inputs(task, genome)
    assert seeds.tolist() == list(range(task.grid.shape[0]))          # grid state k draws from seed + k
    steps = np.zeros(len(genomes), np.int64)
    status = np.zeros(len(genomes), np.int64)
    for piece in reversed(np.array_split(np.arange(len(genomes)), 7)):  # pieces, in another order
        ev = grid_rows(task, model, genomes[piece], starts[piece], seeds[piece], task.grid_steps)
        steps[piece], status[piece] = ev.steps, ev.status
    assert grid_summary(task, steps, status) == whole
    assert whole["states"] == task.grid.shape[0] and sum(whole["solved"]) == whole["score"]
    with pytest.raises(ValueError, match="rows' steps and status"):
        grid_summary(task, steps[1:], status[1:])


def test_a_task_without_a_grid_has_no_grid_rows():
    task, model = setup(parse_spec({"plant": {"name": "single-pole"}, "model": {"name": "imro"}}))
    g = model.random(np.random.default_rng(0), 1)
    with pytest.raises(ValueError, match="no generalisation grid"):
        grid_inputs(task, g[0])
    with pytest.raises(ValueError, match="no generalisation grid"):
        grid_rows(task, model, g, np.zeros((1, 4)), np.zeros(1, np.int64), 10)


# ------------------------------------------------------------------------------------------ the protocol


def grid_batch(spec, **over) -> Batch:
    task, model = setup(spec)
    genomes, starts, seeds = grid_inputs(task, model.random(np.random.default_rng(1), 1)[0])
    d = dict(batch="g-1", experiment="exp-1", run=1, generation=3, plant=spec.plant.model_dump(mode="json"),
             model=spec.model.model_dump(mode="json"), genomes=genomes[:5], starts=starts[:5],
             indices=np.arange(5, dtype=np.int64), lease_s=30.0, kind="grid", max_steps=task.grid_steps,
             seeds=seeds[:5])
    d.update(over)
    return Batch(**d)


def test_a_grid_batch_round_trips_and_its_rows_are_the_grid_rows():
    spec = thesis_spec(POLE)
    b = grid_batch(spec)
    back = codec.decode(codec.encode(b), Batch)
    assert back == b and back.kind == "grid" and back.max_steps == 1000 and back.seeds.dtype == np.int64
    res = evaluate_batch(back, _Setups(), "w")
    task, model = setup(spec)
    want = grid_rows(task, model, b.genomes, b.starts, b.seeds, b.max_steps)
    np.testing.assert_array_equal(res.steps, want.steps)
    np.testing.assert_array_equal(res.status, want.status)
    assert res.reasons == [None] * 5


@pytest.mark.parametrize("over, words", [
    ({"seeds": None}, "needs max_steps and seeds"),
    ({"max_steps": None}, "needs max_steps and seeds"),
    ({"kind": "evaluate"}, 'for kind "grid" only'),
    ({"kind": "rollout"}, "kind"),
    ({"max_steps": 0}, "max_steps"),
    ({"max_steps": 2**63}, "max_steps"),
    ({"seeds": np.array([0, 1, -2, 3, 4], dtype=np.int64)}, "seeds must be >= 0"),
    ({"seeds": np.arange(4, dtype=np.int64)}, "seeds has length 4"),
    ({"seeds": np.arange(5, dtype=np.float64)}, "expected dtype int64"),
    ({"seeds": np.arange(5, dtype=np.int32)}, "expected dtype int64"),
    ({"runs": np.ones(5, dtype=np.int64)}, "one run's rows"),
])
def test_bad_grid_batches_are_refused_naming_the_field(over, words):
    with pytest.raises(ValueError, match=words):
        grid_batch(thesis_spec(POLE), **over)


def test_an_evolution_batch_carries_no_grid_fields():
    b = grid_batch(thesis_spec(POLE), kind="evaluate", max_steps=None, seeds=None)
    assert codec.decode(codec.encode(b), Batch) == b
    with pytest.raises(ValueError, match='for kind "grid" only'):
        grid_batch(thesis_spec(POLE), kind="evaluate", seeds=None)


def test_hostile_grid_fields_on_the_wire_are_codec_errors():
    b = grid_batch(thesis_spec(POLE))
    base = msgpack.unpackb(codec.encode(b), raw=False, strict_map_key=True)
    for field, value in (("max_steps", 2**64 - 1), ("max_steps", 1.5), ("max_steps", True), ("kind", 7),
                         ("seeds", [0, 1, 2, 3, 4]),
                         ("seeds", msgpack.ExtType(1, msgpack.packb(["int64", [5], b"\x00" * 39])))):
        with pytest.raises(codec.CodecError):
            codec.decode(msgpack.packb({**base, field: value}, use_bin_type=True), Batch)


def test_a_stochastic_controller_s_grid_rows_depend_on_the_seeds_the_batch_carries():
    """FGRN gene activation draws from the row's stream: a worker's grid rows are the in-process rows only with
    the seeds of grid_inputs (seed + k), which the batch carries."""
    spec = parse_spec({"plant": {"name": "single-pole", "start": "random", "generalisation": True},
                       "model": {"name": "fgrn"}})
    task, model = setup(spec)
    genome = model.random(np.random.default_rng(2), 6)[5]          # a controller whose grid depends on its draws
    genomes, starts, seeds = grid_inputs(task, genome)
    whole = generalisation(task, model, genome)
    rows = slice(100, 400)
    b = grid_batch(spec, genomes=genomes[rows], starts=starts[rows], seeds=seeds[rows],
                   indices=np.arange(100, 400, dtype=np.int64))
    got = evaluate_batch(codec.decode(codec.encode(b), Batch), _Setups(), "w")
    assert got.steps.tolist() == whole["steps"][rows]
    other = evaluate_batch(grid_batch(spec, genomes=genomes[rows], starts=starts[rows], seeds=seeds[rows] + 1000,
                                      indices=b.indices), _Setups(), "w")
    assert other.steps.tolist() != whole["steps"][rows]


def test_a_worker_refuses_a_grid_batch_for_a_task_without_a_grid():
    spec = thesis_spec(POLE)
    plain = parse_spec({"plant": {"name": "single-pole", "start": "random"}, "model": {"name": "imro"}})
    res = evaluate_batch(grid_batch(spec, plant=plain.plant.model_dump(mode="json")), _Setups(), "w")
    assert isinstance(res, Result) and np.isneginf(res.fitness).all() and (res.status == STATUS_REFUSED).all()
    assert all("no generalisation grid" in r for r in res.reasons)


# ------------------------------------------------------------------------------------------ the coordinator


@pytest.mark.parametrize("slug", [POLE, CAR])
def test_finish_run_queues_the_grid_and_stores_the_run_only_when_its_rows_are_back(tmp_path, slug):
    spec = thesis_spec(slug)
    h = Harness(tmp_path / "c.sqlite")
    eid = h.admit(spec)
    exp = h.experiment(eid)
    states = setup(spec)[0].grid.shape[0]
    # evolve: serve batches until every run has evolved (the grids are then all that is queued)
    h.work(lambda: not exp.drivers)
    assert sorted(exp.pending) == [0, 1] and sorted(exp.grids.values()) == [0, 1]
    assert h.coord.dispatcher.queued_rows == spec.runs * states and h.store.runs(eid) == []
    st = h.coord._status_row(exp)
    assert (st.runs_done, st.evaluations_left, st.state) == (0, 0, "running")
    assert st.evaluations == sum(d.used for d in exp.pending.values())
    # the grid goes out in pieces; a run is stored once all of its rows are delivered
    first = h.pull(capacity=states // 3)
    assert first.kind == "grid" and first.max_steps == setup(spec)[0].grid_steps and first.runs is None
    np.testing.assert_array_equal(first.seeds, first.indices)          # seed 0 + grid state
    assert h.answer(first).accepted
    h.tick()
    assert h.store.runs(eid) == [] and first.run in exp.pending
    grid = [first] + [b for b in h.work(lambda: exp.done, capacity=states // 3) if b.kind == "grid"]
    for run in range(spec.runs):   # each run's grid went out once, whole, in pieces with seed 0 + grid state
        rows = np.concatenate([b.indices for b in grid if b.run == run])
        assert sorted(rows.tolist()) == list(range(states))
    assert all(np.array_equal(b.seeds, b.indices) for b in grid) and len(grid) > spec.runs
    assert h.store.runs(eid) == references(spec)                       # field for field, grid records included
    assert h.store.status_of(eid) == "done" and not exp.pending and not exp.grids
    assert h.coord.dispatcher.idle


def test_a_lost_grid_lease_is_reissued_and_its_late_answer_refused(tmp_path):
    spec = thesis_spec(POLE, runs=1)
    h = Harness(tmp_path / "c.sqlite")
    eid = h.admit(spec)
    exp = h.experiment(eid)
    h.work(lambda: not exp.drivers)
    held = h.pull("doomed", capacity=200)
    assert held.kind == "grid"
    assert h.coord.dispatcher.worker_lost("doomed") == [held.batch]   # what its liveliness DELETE does
    served = h.work(lambda: exp.done, worker="survivor", capacity=200)
    assert served[0].batch != held.batch and served[0].indices.tolist() == held.indices.tolist()
    late = h.answer(held, "doomed")
    assert not late.accepted and "completed" in late.reason
    assert h.store.runs(eid) == references(spec)


def test_a_restart_with_the_grid_out_evolves_again_to_the_same_controller(tmp_path):
    """The choice for checkpoints: a run is checkpointed only between generations, never as 'evolved, grid
    out'; a coordinator restarted meanwhile resumes it from its last checkpoint, reaches the same final
    controller (the driver is deterministic) and hands out the same grid again."""
    spec = thesis_spec(CAR, evaluations=300)
    db = tmp_path / "c.sqlite"
    first = Harness(db)
    eid = first.admit(spec)
    exp = first.experiment(eid)
    first.work(lambda: not exp.drivers)
    old = first.pull(capacity=40)
    assert old.kind == "grid"
    saved = first.store.checkpoints(eid)
    assert sorted(saved) == [0, 1] and all(s["generations"] >= 1 for s in saved.values())
    controllers = {run: d.controller for run, d in exp.pending.items()}
    first.store.close()                                    # the first coordinator dies with its grids out

    second = Harness(db)
    assert second.store.unfinished() == [eid] and second.store.runs(eid) == []
    second.admit(spec, resume=True)
    exp2 = second.experiment(eid)
    assert all(d.generations >= 1 for d in exp2.drivers.values())     # restored from the checkpoints
    second.work(lambda: not exp2.drivers)
    for run, d in exp2.pending.items():
        np.testing.assert_array_equal(d.controller, controllers[run])
    late = second.answer(old)                               # the dead coordinator's lease means nothing here
    assert not late.accepted and "unknown batch" in late.reason
    second.work(lambda: exp2.done)
    assert second.store.runs(eid) == references(spec)
    assert second.store.checkpoints(eid) == {}


def test_without_generalise_a_run_is_stored_at_once_without_a_grid(tmp_path):
    spec = thesis_spec(CAR, runs=1, evaluations=100)
    h = Harness(tmp_path / "c.sqlite", generalise=False)
    eid = h.admit(spec)
    h.work(lambda: h.experiment(eid).done)
    (res,) = h.store.runs(eid)
    assert res.generalisation is None and res == run_one(spec, 0, evaluate)
    assert h.pull() is None


def test_the_coordinator_imports_no_grid_evaluator():
    import coordinator.service as service
    assert not hasattr(service, "generalisation") and not hasattr(service, "evaluate")
