"""Each recovery path of the coordinator on its own, without a bus: a lost worker's liveliness token re-queues
its batches at once; with no token event the loop's lease expiry does; a late result of re-queued rows counts
once; a resumed experiment reaches an uninterrupted run's results. Workers are played through the wire path
(PullRequest -> ``_on_work`` -> Batch -> ``evaluate_batch`` -> Result -> ``_on_result``)."""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np
import pytest
import zenoh

from coordinator.dispatch import Dispatcher
from coordinator.experiment import run_one
from coordinator.service import _PARKED, Coordinator
from coordinator.store import Store, experiment_id
from protocol import codec
from protocol.bus import BusOptions
from protocol.messages import Ack, Batch, ErrorReply, NoWork, PullRequest, Result, SubmitRequest
from protocol.results_version import RESULTS_VERSION
from protocol.spec import ExperimentSpec
from workers.evaluate import evaluate
from workers.service import Worker, _Setups, evaluate_batch, pull_request

SPEC = ExperimentSpec.model_validate({"plant": {"name": "single-pole"}, "model": {"name": "imro"},
                                      "budget": {"evaluations": 120}, "runs": 2})


@dataclass
class Sample:
    """What a liveliness subscriber hands ``_on_worker``: the token's key and PUT / DELETE."""

    key_expr: str
    kind: zenoh.SampleKind


class FakeClock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


class Harness:
    """A coordinator without a bus; the loop's steps by hand (``tick``) unless the real loop runs."""

    def __init__(self, db, lease_s: float = 1000.0, clock=None) -> None:
        self.coord = Coordinator(BusOptions(namespace="t"), str(db), lease_s=lease_s, generalise=False,
                                 checkpoint_interval_s=0.0)
        if clock is not None:
            self.coord.dispatcher = Dispatcher(lease_s=lease_s, clock=clock, max_batch=self.coord.max_batch)
        self.store = Store(db)
        self.setups = _Setups()

    def admit(self, spec=SPEC, resume: bool = False) -> str:
        eid = experiment_id(spec)
        self.coord._admit(self.store, eid, spec, resume=resume)
        return eid

    def token(self, worker: str, kind: zenoh.SampleKind) -> None:
        self.coord._on_worker(Sample(f"grn/t/workers/{worker}", kind))

    def tick(self) -> None:
        """The loop's steps without its lease expiry: deliver finished items, feed idle runs."""
        self.coord._deliver_finished(self.store)
        self.coord._feed(self.store)

    def pull(self, worker: str, capacity: int = 256) -> Batch | None:
        reply = self.coord._on_work(codec.encode(pull_request(worker, capacity)), "grn/t/work")
        msg = codec.decode(codec.encode(reply))
        return msg if isinstance(msg, Batch) else None

    def answer(self, batch: Batch, worker: str) -> Ack:
        result = evaluate_batch(batch, self.setups, worker)
        return codec.decode(codec.encode(self.coord._on_result(codec.encode(result), "grn/t/result")))

    def work(self, until, worker: str = "w", limit: int = 5_000) -> None:
        for _ in range(limit):
            self.tick()
            if until():
                return
            batch = self.pull(worker)
            if batch is not None:
                assert self.answer(batch, worker).accepted
        raise AssertionError("the experiment did not get there")


def references(spec=SPEC) -> list:
    return [run_one(spec, r, evaluate) for r in range(spec.runs)]


def test_a_lost_workers_liveliness_delete_requeues_its_batch_at_once_with_a_1000_s_lease(tmp_path):
    h = Harness(tmp_path / "c.sqlite", lease_s=1000.0)
    eid = h.admit()
    h.token("doomed", zenoh.SampleKind.PUT)
    h.tick()
    held = h.pull("doomed")
    assert held is not None and h.pull("survivor") is None          # the whole generation is leased
    h.token("doomed", zenoh.SampleKind.DELETE)
    assert h.coord.workers == set()
    again = h.pull("survivor")                                       # no clock has moved, no expire ran
    assert again is not None and again.batch != held.batch
    np.testing.assert_array_equal(again.indices, held.indices)
    np.testing.assert_array_equal(again.genomes, held.genomes)
    assert h.answer(again, "survivor").accepted
    h.work(lambda: h.coord.experiments[eid].done, worker="survivor")
    assert h.store.runs(eid) == references()


def test_without_a_token_event_the_loop_requeues_an_expired_lease(tmp_path):
    """The real ``_loop`` (in a thread, no session): a hung worker keeps its token, so only the loop's
    ``expire()`` at a fake clock past the lease gives its rows to another worker."""
    clock = FakeClock()
    h = Harness(tmp_path / "c.sqlite", lease_s=30.0, clock=clock)
    h.coord.resume_unfinished = False
    loop = threading.Thread(target=h.coord._loop, daemon=True)
    loop.start()
    try:
        assert h.coord._on_submit(codec.encode(SubmitRequest(spec=SPEC)), "grn/t/submit").experiment
        eid = experiment_id(SPEC)
        h.token("hung", zenoh.SampleKind.PUT)
        held = wait_for(lambda: h.pull("hung"))
        for _ in range(5):                                           # several loop passes within the lease
            time.sleep(0.06)
            assert h.pull("other") is None
        clock.t += 30.0                                              # the lease's deadline
        again = wait_for(lambda: h.pull("other"))
        assert again.batch != held.batch and again.indices.tolist() == held.indices.tolist()
        assert h.answer(again, "other").accepted
        assert not h.answer(held, "hung").accepted                   # the hung worker's late copy
        exp = wait_for(lambda: h.coord.experiments.get(eid))
        while not exp.done:
            batch = wait_for(lambda: h.pull("other") or (exp.done and "done"))
            if isinstance(batch, Batch):
                assert h.answer(batch, "other").accepted
    finally:
        h.coord._stop.set()
        loop.join(10)
    assert h.store.runs(eid) == references()


def wait_for(get, timeout: float = 10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = get()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError("timed out")


def test_a_late_result_of_requeued_rows_counts_once_whichever_copy_comes_first(tmp_path):
    plain = Harness(tmp_path / "plain.sqlite")                       # the same experiment, nothing lost
    plain_exp = plain.coord.experiments[plain.admit()]
    plain.work(lambda: plain_exp.done)
    rows = plain_exp.simulated
    for late_first in (False, True):
        h = Harness(tmp_path / f"c{late_first}.sqlite")
        eid = h.admit()
        h.tick()
        held = h.pull("slow")
        h.token("slow", zenoh.SampleKind.DELETE)
        part = h.pull("fast", capacity=len(held.indices) // 2)      # half of its rows, under a new id
        if late_first:
            assert h.answer(held, "slow").accepted                  # the lost lease's result, first: it wins
            assert not h.answer(part, "fast").accepted
        else:
            assert h.answer(part, "fast").accepted
            late = h.answer(held, "slow")                            # overlaps rows that have results
            assert not late.accepted and "already have results" in late.reason
        exp = h.coord.experiments[eid]
        h.work(lambda: exp.done, worker="fast")
        assert h.store.runs(eid) == references()
        assert exp.simulated == rows                                # every row delivered once
        assert h.coord.dispatcher.idle and h.coord.dispatcher.rejected_duplicates == 1


def test_a_resumed_experiment_from_its_checkpoints_gives_the_uninterrupted_results(tmp_path):
    db = tmp_path / "c.sqlite"
    first = Harness(db)
    eid = first.admit()
    exp = first.coord.experiments[eid]
    first.work(lambda: 0 in exp.results and 1 in exp.drivers and exp.drivers[1].generations >= 2)
    saved = first.store.checkpoints(eid)
    assert 0 in exp.results and 1 in saved and saved[1]["generations"] >= 2
    first.store.close()                                              # the coordinator dies mid-run

    second = Harness(db)
    second.admit(resume=True)
    exp2 = second.coord.experiments[eid]
    assert sorted(exp2.results) == [0] and sorted(exp2.drivers) == [1]   # the stored run is not run again
    assert exp2.drivers[1].generations == saved[1]["generations"]    # run 1 goes on from its checkpoint
    assert exp2.drivers[1].used == saved[1]["used"] > 0
    second.work(lambda: exp2.done)
    assert second.store.runs(eid) == references()
    assert exp2.simulated < sum(r.evaluations for r in references())


def test_a_result_that_is_also_the_next_pull_is_acked_then_answered_like_a_pull(tmp_path):
    """``next_capacity``: the reply to a result is its Ack, then the next batch (or, with no work queued, the pull
    is parked); a worker that pulls only this way (and by plain pulls when parked) gets the stored runs."""
    h = Harness(tmp_path / "c.sqlite")
    eid = h.admit()
    h.tick()
    batch, parked, chained = h.pull("w", 16), [], 0
    while not h.coord.experiments[eid].done:
        if batch is None:
            h.tick()
            batch = h.pull("w", 16)
            continue
        result = evaluate_batch(batch, h.setups, "w").model_copy(update={"next_capacity": 16})
        ack, nxt = h.coord._on_result(codec.encode(result), "grn/t/result", park=parked.append)
        assert codec.decode(codec.encode(ack)).accepted
        assert nxt is _PARKED or isinstance(nxt, (Batch, NoWork))
        batch = codec.decode(codec.encode(nxt)) if isinstance(nxt, Batch) else None
        chained += batch is not None
        assert batch is None or batch.size <= 16
    assert chained > 0 and parked and all(p.worker == "w" and p.capacity == 16 for p in parked)
    assert h.store.runs(eid) == references()


def test_a_result_asking_for_more_than_a_pull_may_is_refused():
    bad = Result.model_construct(type="result", batch="b", worker="w", results_version=RESULTS_VERSION,
                                 fitness=np.zeros(1),
                                 steps=np.zeros(1, np.int64), status=np.zeros(1, np.int64), reasons=[None],
                                 compute_s=0.0, next_capacity=10 ** 6)
    with pytest.raises(codec.CodecError, match="next_capacity"):
        codec.decode(codec.encode(bad), Result)


def test_a_worker_of_another_results_version_gets_no_work_and_its_results_are_refused(tmp_path):
    """Code that computes other results must not join an experiment: its pull is refused naming both versions,
    its result (even for a live lease) is not accepted, and the same rows from this code's workers are."""
    h = Harness(tmp_path / "c.sqlite")
    eid = h.admit()
    h.tick()
    other = RESULTS_VERSION + 1
    queued = h.coord.dispatcher.queued_rows
    pull = PullRequest(worker="newer", capacity=256, results_version=other)
    reply = codec.decode(codec.encode(h.coord._on_work(codec.encode(pull), "grn/t/work")))
    assert isinstance(reply, ErrorReply) and reply.code == "results_version"
    assert f"results version {other}" in reply.message and f"results version {RESULTS_VERSION}" in reply.message
    assert h.coord.dispatcher.queued_rows == queued > 0 and h.coord.refused_workers == {"newer"}
    batch = h.pull("w")
    foreign = evaluate_batch(batch, h.setups, "w").model_copy(update={"results_version": other, "next_capacity": 16})
    ack, refusal = (codec.decode(codec.encode(m)) for m in h.coord._on_result(codec.encode(foreign), "grn/t/result"))
    assert not ack.accepted and f"results version {other}" in ack.reason and refusal.code == "results_version"
    assert h.answer(batch, "w").accepted
    h.work(lambda: h.coord.experiments[eid].done)
    assert h.store.runs(eid) == references()


def test_a_refused_worker_says_why_once_and_asks_again_later(capsys):
    """The worker's side of a refusal: one line on stderr naming the coordinator's reason, however often it is
    refused, and a wait of ``refused_s`` (not the 0.5 s poll) before it asks again."""
    worker = Worker(BusOptions(namespace="t"), "w", announce=True)
    waits: list[float] = []
    worker.stopping = type("Stop", (), {"wait": lambda self, s: waits.append(s), "is_set": lambda self: False})()
    refusal = ErrorReply(code="results_version", message="worker w runs code of results version 2 ...")
    worker._ask = lambda *args, **kwargs: refusal
    assert worker._pull(None) is None and worker._pull(None) is None
    lines = capsys.readouterr().err.splitlines()
    assert lines == ["worker w: refused by the coordinator (results_version): " + refusal.message]
    assert waits == [worker.refused_s, worker.refused_s] and worker.refused_s > worker.poll_s
