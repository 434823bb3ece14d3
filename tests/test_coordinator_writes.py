"""What the coordinator writes to its store, and how often: the runs finished since the last write in one
transaction (at most once an interval, and at once when an experiment ends), checkpoints taken at most once an
interval per run (longer when checkpointing would take more than its share of the loop) and written together,
pending runs and checkpoints written when the loop stops, none left for a finished experiment. Driven without a
bus; the workers are played through the real wire path."""
from __future__ import annotations

import math
import time

from coordinator.experiment import run_one
from coordinator.service import Coordinator
from coordinator.store import Store, experiment_id
from protocol import codec
from protocol.bus import BusOptions
from protocol.messages import Batch
from protocol.spec import parse_spec
from workers.evaluate import evaluate
from workers.service import _Setups, evaluate_batch, pull_request

SPEC = parse_spec({"title": "writes", "plant": {"name": "pattern", "pattern": 1}, "model": {"name": "imro"},
                   "runs": 6, "seed": 2, "budget": {"evaluations": 300, "stop_at_success": False}})


# runs that end at different generations: solved after 183, 463, 369, 150 and 1,098 evaluations, one unsolved
STAGGERED = parse_spec({"title": "staggered", "plant": {"name": "pattern", "pattern": 3}, "model": {"name": "imro"},
                        "runs": 6, "seed": 2, "budget": {"evaluations": 2000}})


class Harness:
    def __init__(self, db, spec=SPEC, **kw) -> None:
        self.coord = Coordinator(BusOptions(namespace="t"), str(db), **kw)
        self.store = Store(db)
        self.setups = _Setups()
        self.commits = 0
        self.store.db.set_trace_callback(lambda sql: setattr(self, "commits", self.commits + (sql == "COMMIT")))
        self.eid = experiment_id(spec)
        self.coord._admit(self.store, self.eid, spec, resume=False)
        self.exp = self.coord.experiments[self.eid]

    def tick(self) -> None:
        self.coord._deliver_finished(self.store)
        self.coord._feed(self.store)

    def serve_all(self) -> None:
        """Answer every queued batch (one worker), then one tick."""
        while True:
            reply = self.coord._on_work(codec.encode(pull_request("w", 4096)), "grn/t/work")
            batch = codec.decode(codec.encode(reply))
            if not isinstance(batch, Batch):
                break
            result = codec.encode(evaluate_batch(batch, self.setups, "w"))
            assert codec.decode(codec.encode(self.coord._on_result(result, "grn/t/result"))).accepted
        self.tick()


def test_runs_finishing_in_one_pass_are_stored_in_one_transaction_and_equal_the_in_process_runs(tmp_path):
    h = Harness(tmp_path / "c.sqlite", checkpoint_interval_s=3600.0)
    h.tick()
    sizes = []
    add_runs = h.store.add_runs
    h.store.add_runs = lambda runs: (sizes.append(len(runs)), add_runs(runs))[1]
    while not h.exp.done:
        h.serve_all()
    assert sum(sizes) == SPEC.runs and max(sizes) > 1       # the equal-budget runs end together
    assert h.store.runs(h.eid) == [run_one(SPEC, r, evaluate) for r in range(SPEC.runs)]
    assert h.store.status_of(h.eid) == "done" and h.store.checkpoints(h.eid) == {}


def test_runs_finishing_apart_are_written_together_once_an_interval_and_at_once_when_the_experiment_ends(tmp_path):
    """A commit waits for the disk (10-20 ms, no run fed meanwhile): runs that finish in different passes are
    written together, at most once a ``checkpoint_interval_s``, and the last run of an experiment at once."""
    references = [run_one(STAGGERED, r, evaluate) for r in range(STAGGERED.runs)]
    writes = {}
    for interval in (0.0, 3600.0):
        h = Harness(tmp_path / f"s{interval}.sqlite", spec=STAGGERED, checkpoint_interval_s=interval)
        sizes = writes[interval] = []
        add_runs = h.store.add_runs
        h.store.add_runs = lambda runs, add=add_runs, sizes=sizes: (sizes.append(len(runs)), add(runs))[1]
        h.tick()
        while not h.exp.done:
            h.serve_all()
            if interval and not h.exp.done:   # the first run to finish is written, the others wait
                written = len(h.store.runs(h.eid))
                assert written == min(1, len(h.exp.results)) and len(h.coord._stored) == len(h.exp.results) - written
        assert h.store.runs(h.eid) == references and h.store.status_of(h.eid) == "done"
    assert len(writes[0.0]) > 3 and writes[3600.0] == [1, STAGGERED.runs - 1]


def test_a_stop_writes_the_finished_runs_not_yet_written(tmp_path):
    h = Harness(tmp_path / "c.sqlite", spec=STAGGERED, checkpoint_interval_s=3600.0)
    h.tick()
    while len(h.exp.results) < 3:
        h.serve_all()
    assert len(h.store.runs(h.eid)) == 1 and not h.exp.done
    h.coord._write_runs(h.store, force=True)               # what the loop does when it stops
    stored = h.store.runs(h.eid)
    assert [r.run for r in stored] == sorted(h.exp.results) and not h.coord._stored
    assert stored == [run_one(STAGGERED, r.run, evaluate) for r in stored]


def test_with_a_long_interval_each_run_is_checkpointed_once_and_a_stop_writes_what_was_taken(tmp_path):
    h = Harness(tmp_path / "c.sqlite", checkpoint_interval_s=3600.0)
    h.tick()
    h.serve_all()                                         # generation 1 of every run: taken and written at once
    first = h.store.checkpoints(h.eid)
    assert sorted(first) == list(range(SPEC.runs)) and {s["generations"] for s in first.values()} == {1}
    for _ in range(3):
        h.serve_all()
    assert {s["generations"] for s in h.store.checkpoints(h.eid).values()} == {1}   # not again within the hour
    h.exp.checkpointed = {run: -math.inf for run in h.exp.checkpointed}               # as if the hour had passed
    before = h.commits
    h.serve_all()
    assert h.coord._checkpoints and h.commits == before   # taken, but the last write is not an interval old
    h.coord._write_checkpoints(h.store, force=True)       # what the loop does when it stops
    assert h.commits == before + 1
    assert {s["generations"] for s in h.store.checkpoints(h.eid).values()} == {5}


def test_with_interval_zero_every_generation_is_checkpointed_in_one_commit_per_pass(tmp_path):
    h = Harness(tmp_path / "c.sqlite", checkpoint_interval_s=0.0)
    h.tick()
    for generation in range(1, 4):
        before = h.commits
        h.serve_all()
        assert h.commits == before + 1                     # all runs' checkpoints, one transaction
        assert {s["generations"] for s in h.store.checkpoints(h.eid).values()} == {generation}


def test_the_interval_grows_with_the_runs_so_that_checkpoints_stay_under_their_share(tmp_path):
    h = Harness(tmp_path / "c.sqlite", checkpoint_interval_s=1.0, checkpoint_share=0.02)
    now = time.monotonic()
    h.coord._checkpoint_s = 0.01                            # 10 ms a checkpoint, 6 runs: every 3 s at most
    h.exp.checkpointed[0] = now - 2.0
    h.exp.checkpointed[1] = now - 3.5
    assert not h.coord._checkpoint_due(h.exp, 0, now) and h.coord._checkpoint_due(h.exp, 1, now)
    h.coord._checkpoint_s = 0.0001                          # cheap checkpoints: the interval itself
    assert h.coord._checkpoint_due(h.exp, 0, now) and not h.coord._checkpoint_due(h.exp, 0, now - 1.5)


def test_an_experiments_items_hold_at_most_one_batch_so_every_lease_takes_a_whole_item(tmp_path):
    """Quick generations of several runs travel together, in items of at most ``max_batch`` rows: a run whose
    rows would overfill the item starts the next one (no leftover of a few rows taking a round trip alone)."""
    h = Harness(tmp_path / "p.sqlite", max_batch=60, checkpoint_interval_s=3600.0)
    items, leases = [], []
    submit, pull = h.coord.dispatcher.submit, h.coord.dispatcher.pull
    h.coord.dispatcher.submit = lambda item: (items.append(item.size), submit(item))[1]
    h.coord.dispatcher.pull = lambda w, n: (lambda lease: (leases.append(lease and lease.size), lease)[1])(pull(w, n))
    h.tick()
    while not h.exp.done:
        h.serve_all()
    assert SPEC.search.layer_size < max(items) <= 60                 # several runs' rows in one item, at most 60
    assert sorted(x for x in leases if x) == sorted(items)          # one lease per item, none cut
    assert h.store.runs(h.eid) == [run_one(SPEC, r, evaluate) for r in range(SPEC.runs)]
