"""coordinator.dispatch: leases, re-issue, first-valid-result-wins, join by offset (fake clock, no bus)."""
from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from coordinator.dispatch import Dispatcher, Lease, WorkItem

LEASE_S = 10.0


class FakeClock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        self.t += dt


def make_item(key, b: int, priority: int = 0, base: int = 0, g: int = 3, s: int = 2) -> WorkItem:
    idx = np.arange(base, base + b, dtype=np.int64)
    genomes = idx[:, None] + np.arange(g)[None, :] / 10.0
    starts = np.repeat(idx[:, None].astype(float), s, axis=1)
    return WorkItem(key, genomes, starts, idx, {"plant": "test", "key": repr(key)}, priority)


def evaluate(indices: np.ndarray):
    """A deterministic fake evaluation: a function of the evaluation index only."""
    fitness = indices * 0.5 + 0.25
    steps = indices * 3
    status = indices % 4
    reasons = [f"void {i}" if i % 5 == 0 else None for i in indices.tolist()]
    return fitness, steps, status, reasons


def result(lease: Lease):
    return evaluate(lease.indices)


def check_finished(fin, item: WorkItem) -> None:
    fitness, steps, status, reasons = evaluate(item.indices)
    assert fin.key == item.key and fin.item is item
    np.testing.assert_array_equal(fin.fitness, fitness)
    np.testing.assert_array_equal(fin.steps, steps)
    np.testing.assert_array_equal(fin.status, status)
    assert list(fin.reasons) == reasons
    assert fin.fitness.dtype == np.float64 and fin.steps.dtype == np.int64 and fin.status.dtype == np.int64


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


# ---------------------------------------------------------------------------------------------- split / join
def test_split_and_rejoin_in_item_order_whatever_the_completion_order(clock):
    d = Dispatcher(LEASE_S, clock, max_batch=3)
    item = make_item("a", 10)
    d.submit(item)
    leases = [d.pull("w", 100) for _ in range(4)]
    assert d.pull("w", 100) is None
    assert [(l.offset, l.size) for l in leases] == [(0, 3), (3, 3), (6, 3), (9, 1)]
    for l in leases:
        np.testing.assert_array_equal(l.genomes, item.genomes[l.offset:l.offset + l.size])
        np.testing.assert_array_equal(l.starts, item.starts[l.offset:l.offset + l.size])
        np.testing.assert_array_equal(l.indices, item.indices[l.offset:l.offset + l.size])
        assert l.payload == item.payload and l.key == "a" and not l.reissue
        assert l.deadline == clock() + LEASE_S and not l.genomes.flags.writeable
    assert len({l.batch_id for l in leases}) == 4
    outs = [d.complete(l.batch_id, "w", *result(l)) for l in (leases[2], leases[0], leases[3], leases[1])]
    assert all(o.accepted and o.key == "a" for o in outs)
    assert [o.finished is not None for o in outs] == [False, False, False, True]
    check_finished(outs[-1].finished, item)
    assert d.finished_items == 1 and d.idle and d.queued_rows == 0 and d.outstanding == {}


def test_capacity_and_max_batch_bound_the_batch(clock):
    d = Dispatcher(LEASE_S, clock, max_batch=5)
    d.submit(make_item("a", 12))
    assert d.pull("w", 2).size == 2
    assert d.pull("w", 100).size == 5
    assert d.queued_rows == 5
    with pytest.raises(ValueError, match="capacity"):
        d.pull("w", 0)


def test_requeued_batch_is_split_to_the_new_workers_capacity(clock):
    d = Dispatcher(LEASE_S, clock, max_batch=64)
    item = make_item("a", 5)
    d.submit(item)
    a = d.pull("A", 5)
    clock.advance(LEASE_S)
    assert d.expire() == [a.batch_id]
    b1, b2, b3 = (d.pull("B", 2) for _ in range(3))
    assert [(l.offset, l.size, l.reissue) for l in (b1, b2, b3)] == [(0, 2, True), (2, 2, True), (4, 1, True)]
    assert d.complete(b1.batch_id, "B", *result(b1)).accepted
    late = d.complete(a.batch_id, "A", *result(a))      # partly answered by a re-issued batch: rejected
    assert not late.accepted and "already have results" in late.reason
    assert d.complete(b3.batch_id, "B", *result(b3)).accepted
    fin = d.complete(b2.batch_id, "B", *result(b2)).finished
    check_finished(fin, item)
    assert d.counters["issued"] == 4 and d.reissued == 3 and d.requeued == 1 and d.rejected_duplicates == 1


# ------------------------------------------------------------------------------------------------ failures
def test_killed_workers_batch_is_reissued_to_another_worker(clock):
    d = Dispatcher(LEASE_S, clock, max_batch=4)
    item = make_item("a", 4)
    d.submit(item)
    a = d.pull("A", 4)
    assert d.outstanding == {"A": [a.batch_id]}
    assert d.worker_lost("A") == [a.batch_id]
    assert d.outstanding == {} and d.queued_rows == 4
    b = d.pull("B", 4)
    assert b.reissue and b.batch_id != a.batch_id and b.offset == 0 and b.size == 4
    out = d.complete(b.batch_id, "B", *result(b))
    check_finished(out.finished, item)
    late = d.complete(a.batch_id, "A", *result(a))      # the "dead" worker was only partitioned
    assert not late.accepted and "completed" in late.reason
    assert d.finished_items == 1 and d.rejected_duplicates == 1 and d.reissued == 1


def test_hung_worker_lease_expires_and_its_late_result_is_ignored(clock):
    d = Dispatcher(LEASE_S, clock, max_batch=4)
    item = make_item("a", 4)
    d.submit(item)
    a = d.pull("A", 4)
    clock.advance(LEASE_S - 0.5)
    assert d.expire() == []
    clock.advance(0.5)
    assert d.expire() == [a.batch_id]
    assert d.expire() == []                             # re-queued once only
    b = d.pull("B", 4)
    assert b.reissue
    assert d.complete(b.batch_id, "B", *result(b)).finished is not None
    late = d.complete(a.batch_id, "A", *result(a))
    assert not late.accepted and late.finished is None
    again = d.complete(b.batch_id, "B", *result(b))
    assert not again.accepted and "already completed" in again.reason
    assert d.finished_items == 1 and d.completed == 1 and d.rejected_duplicates == 2


def test_hung_workers_late_result_arriving_first_wins_and_the_reissue_is_rejected(clock):
    d = Dispatcher(LEASE_S, clock, max_batch=4)
    item = make_item("a", 4)
    d.submit(item)
    a = d.pull("A", 4)
    clock.advance(LEASE_S + 1)
    d.expire()
    b = d.pull("B", 4)
    out = d.complete(a.batch_id, "A", *result(a))
    assert out.accepted
    check_finished(out.finished, item)
    assert d.outstanding == {}                          # B's copy is superseded, no longer a lease
    late = d.complete(b.batch_id, "B", *result(b))
    assert not late.accepted and "completed by batch" in late.reason
    assert d.finished_items == 1 and d.completed == 1 and d.rejected_duplicates == 1


def test_expired_result_before_reissue_removes_the_queued_copy(clock):
    d = Dispatcher(LEASE_S, clock, max_batch=4)
    d.submit(make_item("a", 4))
    d.submit(make_item("b", 2))
    a = d.pull("A", 4)
    clock.advance(LEASE_S)
    d.expire()
    assert d.queued_rows == 6
    out = d.complete(a.batch_id, "A", *result(a))
    assert out.accepted and out.finished is not None
    assert d.queued_rows == 2
    nxt = d.pull("B", 4)
    assert nxt.key == "b" and not nxt.reissue
    assert d.pull("B", 4) is None


def test_renew_extends_a_live_lease_only_for_its_holder(clock):
    d = Dispatcher(LEASE_S, clock)
    d.submit(make_item("a", 2))
    a = d.pull("A", 2)
    clock.advance(LEASE_S - 1)
    assert d.renew(a.batch_id, "A") and not d.renew(a.batch_id, "B") and not d.renew("nope", "A")
    clock.advance(LEASE_S - 1)
    assert d.expire() == []
    clock.advance(1)
    assert d.expire() == [a.batch_id] and not d.renew(a.batch_id, "A")


# ------------------------------------------------------------------------------------------------ priorities
def test_priorities_lower_first_ties_fifo_and_requeued_work_at_the_front_of_its_priority(clock):
    d = Dispatcher(LEASE_S, clock, max_batch=2)
    d.submit(make_item("low1", 2, priority=1))
    d.submit(make_item("hi1", 4, priority=0))
    d.submit(make_item("hi2", 2, priority=0))
    d.submit(make_item("low2", 2, priority=1))
    first = d.pull("A", 2)
    assert (first.key, first.offset) == ("hi1", 0)
    d.worker_lost("A")
    again = d.pull("B", 2)
    assert (again.key, again.offset, again.reissue) == ("hi1", 0, True)   # before hi1's fresh rows
    order = []
    while (l := d.pull("B", 2)) is not None:
        order.append((l.key, l.offset))
    assert order == [("hi1", 2), ("hi2", 0), ("low1", 0), ("low2", 0)]


def test_requeued_low_priority_work_does_not_overtake_higher_priority(clock):
    d = Dispatcher(LEASE_S, clock, max_batch=2)
    d.submit(make_item("low", 2, priority=5))
    low = d.pull("A", 2)
    d.submit(make_item("hi", 2, priority=0))
    d.worker_lost("A")
    assert d.pull("B", 2).key == "hi"
    nxt = d.pull("B", 2)
    assert nxt.key == "low" and nxt.reissue and nxt.batch_id != low.batch_id


# ------------------------------------------------------------------------------------------------ rejections
def test_wrong_length_unknown_id_and_wrong_worker_are_rejected_and_change_nothing(clock):
    d = Dispatcher(LEASE_S, clock, max_batch=4)
    item = make_item("a", 4)
    d.submit(item)
    a = d.pull("A", 4)
    f, s, t, r = result(a)
    before = (d.queued_rows, d.outstanding)
    bad = [
        d.complete(a.batch_id, "A", f[:3], s, t, r),
        d.complete(a.batch_id, "A", f, s[:3], t, r),
        d.complete(a.batch_id, "A", f, s, np.zeros((4, 1)), r),
        d.complete(a.batch_id, "A", f, s, t, r[:2]),
        d.complete(a.batch_id, "A", ["x"] * 4, s, t, r),
        d.complete(a.batch_id, "A", f, s, t, [1, 2, 3, 4]),
    ]
    assert not any(o.accepted for o in bad)
    assert "fitness" in bad[0].reason and "(3,)" in bad[0].reason and "expected (4,)" in bad[0].reason
    assert "steps" in bad[1].reason and "status" in bad[2].reason and "reasons" in bad[3].reason
    unknown = d.complete("0" * 32, "A", f, s, t, r)
    assert not unknown.accepted and "unknown batch id" in unknown.reason and unknown.key is None
    other = d.complete(a.batch_id, "B", f, s, t, r)
    assert not other.accepted and other.foreign and "leased to another worker, not to 'B'" in other.reason
    assert (d.queued_rows, d.outstanding) == before and d.completed == 0
    assert d.rejected_invalid == 7 and d.rejected_foreign == 1 and d.rejected_duplicates == 0
    out = d.complete(a.batch_id, "A", f, s, t, None)   # reasons omitted: all None
    assert out.accepted and out.finished.reasons == (None,) * 4


def test_workitem_and_submit_validation():
    with pytest.raises(ValueError, match="starts"):
        WorkItem("k", np.zeros((3, 2)), np.zeros((2, 2)), np.arange(3))
    with pytest.raises(ValueError, match="indices"):
        WorkItem("k", np.zeros((3, 2)), np.zeros((3, 2)), np.arange(4))
    with pytest.raises(ValueError, match="B >= 1"):
        WorkItem("k", np.zeros((0, 2)), np.zeros((0, 2)), np.arange(0))
    with pytest.raises(TypeError):
        WorkItem(["unhashable"], np.zeros((1, 2)), np.zeros((1, 2)), np.arange(1))
    d = Dispatcher(LEASE_S, FakeClock())
    d.submit(make_item("k", 2))
    with pytest.raises(ValueError, match="already submitted"):
        d.submit(make_item("k", 2))
    with pytest.raises(ValueError):
        Dispatcher(0.0)
    with pytest.raises(ValueError):
        Dispatcher(max_batch=0)


def test_cancel_drops_queued_and_outstanding_work(clock):
    d = Dispatcher(LEASE_S, clock, max_batch=2)
    keep = make_item(("e2", 0, 0, 0), 2)
    for chunk in range(2):
        d.submit(make_item(("e1", 0, 0, chunk), 4))
    d.submit(keep)
    a = d.pull("A", 2)
    assert a.key[0] == "e1"
    assert d.cancel(lambda k: k[0] == "e1") == [("e1", 0, 0, 0), ("e1", 0, 0, 1)]
    assert d.outstanding == {} and d.queued_rows == 2 and d.cancelled_items == 2
    late = d.complete(a.batch_id, "A", *result(a))
    assert not late.accepted and "cancelled" in late.reason and d.rejected_stale == 1
    k = d.pull("B", 2)
    assert k.key == keep.key
    check_finished(d.complete(k.batch_id, "B", *result(k)).finished, keep)
    assert d.pull("B", 2) is None and d.idle
    d.submit(make_item(("e1", 0, 0, 0), 1))              # a cancelled key may be submitted again
    assert d.pull("B", 2).key == ("e1", 0, 0, 0)


# ------------------------------------------------------------------------------- random interleavings
@settings(max_examples=200, deadline=None)
@given(size=st.integers(1, 12), caps=st.lists(st.integers(1, 12), min_size=12, max_size=12),
       position=st.integers(0, 12), rnd=st.randoms(use_true_random=False))
def test_expiry_race_first_valid_result_wins(size, caps, position, rnd):
    """A hung lease A is re-issued in pieces of random size; A's late result arrives at a random point among
    the pieces' results. A is accepted iff no piece was accepted before it; the item finishes exactly once."""
    clock = FakeClock()
    d = Dispatcher(LEASE_S, clock)
    item = make_item("a", size)
    d.submit(item)
    a = d.pull("A", size)
    clock.advance(LEASE_S)
    assert d.expire() == [a.batch_id]
    pieces = []
    for cap in caps:
        if (l := d.pull("B", cap)) is None:
            break
        pieces.append(l)
    assert sum(l.size for l in pieces) == size and all(l.reissue for l in pieces)
    rnd.shuffle(pieces)
    order = pieces[:position] + [a] + pieces[position:]
    outs = [d.complete(l.batch_id, l.worker, *result(l)) for l in order]
    a_out = outs[min(position, len(pieces))]
    assert a_out.accepted == (min(position, len(pieces)) == 0)
    if a_out.accepted:
        assert [o.accepted for o in outs] == [True] + [False] * len(pieces)
    else:
        assert sum(o.accepted for o in outs) == len(pieces)
    done = [o.finished for o in outs if o.finished is not None]
    assert len(done) == 1
    check_finished(done[0], item)
    assert d.idle and d.outstanding == {} and d.queued_rows == 0 and d.completed == sum(o.accepted for o in outs)


_op = st.one_of(
    st.tuples(st.just("pull"), st.integers(0, 3), st.integers(1, 9)),
    st.tuples(st.just("complete"), st.integers(0, 3), st.integers(0, 50)),
    st.tuples(st.just("dup"), st.integers(0, 1000)),
    st.tuples(st.just("bad"), st.integers(0, 3), st.integers(0, 50)),
    st.tuples(st.just("intruder"), st.integers(0, 3), st.integers(0, 50)),
    st.tuples(st.just("lost"), st.integers(0, 3), st.booleans()),
    st.tuples(st.just("tick"), st.floats(0.0, 1.5 * LEASE_S)),
    st.tuples(st.just("submit"), st.integers(1, 12), st.integers(0, 2)),
    st.tuples(st.just("cancel"), st.integers(0, 50)),
)


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n_workers=st.integers(1, 4), max_batch=st.integers(1, 6),
       sizes=st.lists(st.tuples(st.integers(1, 15), st.integers(0, 2)), min_size=1, max_size=4),
       ops=st.lists(_op, max_size=80), flush=st.booleans(), rnd=st.randoms(use_true_random=False))
def test_random_interleavings_finish_every_item_exactly_once(n_workers, max_batch, sizes, ops, flush, rnd):
    clock = FakeClock()
    d = Dispatcher(LEASE_S, clock, max_batch=max_batch)
    items: dict = {}
    base = 0

    def submit(b, p):
        nonlocal base
        item = make_item(len(items), b, p, base)
        base += b
        items[item.key] = item
        d.submit(item)

    for b, p in sizes:
        submit(b, p)
    leases: dict[str, Lease] = {}                   # every lease ever issued
    held: list[list[Lease]] = [[] for _ in range(n_workers)]
    sent: list[tuple[str, str, tuple, bool]] = []   # (batch id, worker, result, accepted)
    accepted_rows: dict = {k: [] for k in items}
    finished: Counter = Counter()
    cancelled: set = set()
    n_accepted = n_rejected = 0

    def send(batch_id, worker, res):
        nonlocal n_accepted, n_rejected
        out = d.complete(batch_id, worker, *res)
        sent.append((batch_id, worker, res, out.accepted))
        if out.accepted:
            n_accepted += 1
            lease = leases[batch_id]
            assert lease.key not in cancelled
            accepted_rows[lease.key].append((lease.offset, lease.size))
            if out.finished is not None:
                finished[out.finished.key] += 1
                check_finished(out.finished, items[out.finished.key])
        else:
            n_rejected += 1
            assert out.reason and out.finished is None
        return out

    def check_coverage():
        # the rows still without a result are exactly the queued rows plus the rows of live leases
        live = [leases[b] for ids in d.outstanding.values() for b in ids]
        undone = sum(items[k].size - sum(n for _, n in accepted_rows[k])
                     for k in items if k not in cancelled and not finished[k])
        assert d.queued_rows + sum(l.size for l in live) == undone
        assert all(not finished[l.key] and l.key not in cancelled for l in live)

    for op in ops:
        kind = op[0]
        if kind == "pull":
            w = op[1] % n_workers
            lease = d.pull(f"w{w}", op[2])
            if lease is not None:
                assert 1 <= lease.size <= min(op[2], max_batch)
                leases[lease.batch_id] = lease
                held[w].append(lease)
        elif kind in ("complete", "bad", "intruder"):
            w = op[1] % n_workers
            if not held[w]:
                continue
            lease = held[w][op[2] % len(held[w])]
            if kind == "complete":
                held[w].remove(lease)
                send(lease.batch_id, f"w{w}", result(lease))
            elif kind == "bad":
                f, s, t, r = result(lease)
                assert not send(lease.batch_id, f"w{w}", (f[:-1], s, t, r)).accepted
            else:
                live = lease.batch_id in d.outstanding.get(f"w{w}", [])
                out = send(lease.batch_id, "intruder", result(lease))
                if live:
                    assert not out.accepted and "leased to" in out.reason
        elif kind == "dup":
            if sent:
                batch_id, worker, res, was_accepted = sent[op[1] % len(sent)]
                out = send(batch_id, worker, res)
                if was_accepted:
                    assert not out.accepted
        elif kind == "lost":
            w = op[1] % n_workers
            mine = {l.batch_id for l in held[w]}
            lost = d.worker_lost(f"w{w}")
            assert set(lost) <= mine and f"w{w}" not in d.outstanding
            if not op[2]:                           # really dead; else a zombie that may still answer
                held[w].clear()
        elif kind == "tick":
            clock.advance(op[1])
            now = clock()
            expired = d.expire()
            assert all(leases[b].deadline <= now for b in expired)
            assert all(leases[b].deadline > now for ids in d.outstanding.values() for b in ids)
        elif kind == "submit":
            submit(op[1], op[2])
            accepted_rows[len(items) - 1] = []
        elif kind == "cancel":
            live_keys = [k for k in items if k not in cancelled and not finished[k]]
            if live_keys:
                key = live_keys[op[1] % len(live_keys)]
                assert d.cancel(lambda k: k == key) == [key]
                cancelled.add(key)
        check_coverage()

    if flush:   # every worker (zombies included) answers what it holds, in a random order
        pending = [(w, l) for w in range(n_workers) for l in held[w]]
        rnd.shuffle(pending)
        for w, lease in pending:
            held[w].remove(lease)
            send(lease.batch_id, f"w{w}", result(lease))
            check_coverage()

    # drain: every lease left is lost; a fresh worker must be able to finish everything (nothing was lost)
    for _ in range(sum(it.size for it in items.values()) + 10):
        if d.idle:
            break
        clock.advance(LEASE_S)
        d.expire()
        lease = d.pull("drain", 64)
        assert lease is not None, "rows of an unfinished item are neither queued nor leased"
        leases[lease.batch_id] = lease
        assert send(lease.batch_id, "drain", result(lease)).accepted
        check_coverage()
    assert d.idle and d.queued_rows == 0 and d.outstanding == {}

    for key, item in items.items():
        if key in cancelled:
            assert finished[key] == 0
            continue
        assert finished[key] == 1
        rows = sorted(accepted_rows[key])          # accepted rows tile the item: no gap, no overlap
        assert sum(n for _, n in rows) == item.size
        assert all(o1 + n1 == o2 for (o1, n1), (o2, _) in zip(rows, rows[1:])) and rows[0][0] == 0

    # late results from zombies after the end change nothing
    for w in range(n_workers):
        for lease in held[w]:
            assert not send(lease.batch_id, f"w{w}", result(lease)).accepted

    c = d.counters
    assert c["issued"] == len(leases) and c["completed"] == n_accepted
    assert c["finished_items"] == len(items) - len(cancelled) and c["cancelled_items"] == len(cancelled)
    assert (c["rejected_duplicates"] + c["rejected_stale"] + c["rejected_invalid"] + c["rejected_foreign"]
            == n_rejected)
    assert c["reissued"] == sum(l.reissue for l in leases.values())


def test_per_row_runs_travel_with_their_rows_and_are_checked(clock):
    d = Dispatcher(lease_s=LEASE_S, clock=clock, max_batch=4)
    base = make_item("k", 6)
    d.submit(WorkItem("k", base.genomes, base.starts, base.indices, base.payload, runs=[3, 3, 5, 5, 5, 8]))
    first, second = d.pull("w", 4), d.pull("w", 4)
    assert first.runs.tolist() == [3, 3, 5, 5] and second.runs.tolist() == [5, 8]
    assert d.pull("w", 4) is None
    d.submit(make_item("plain", 2))
    assert d.pull("w", 4).runs is None                        # items without runs lease without them
    with pytest.raises(ValueError, match="runs"):
        WorkItem("bad", base.genomes, base.starts, base.indices, runs=[1, 2])


def test_summary_of_an_experiment_that_failed_to_start_says_so(tmp_path):
    """A late watcher (or `grn reproduce --connect`) must not wait forever on an experiment the coordinator
    could not start: its summary query answers experiment_failed, not not_ready."""
    from coordinator.service import Coordinator
    from coordinator.store import Store, experiment_id
    from protocol.bus import BusOptions
    from protocol.messages import ErrorReply
    from protocol.spec import ExperimentSpec
    spec = ExperimentSpec.model_validate({"plant": {"name": "single-pole"}, "model": {"name": "imro"},
                                          "search": {"name": "alps"}, "budget": {"evaluations": 100}, "runs": 1})
    db = tmp_path / "c.sqlite"
    store = Store(db)
    eid = store.begin(spec)
    coordinator = Coordinator(BusOptions(namespace="t"), str(db))
    assert coordinator._on_summary(b"", f"grn/t/experiments/{eid}/summary").code == "not_ready"
    store.finish(eid, status="failed")
    reply = coordinator._on_summary(b"", f"grn/t/experiments/{eid}/summary")
    assert isinstance(reply, ErrorReply) and reply.code == "experiment_failed" and eid in reply.message
    assert coordinator._on_summary(b"", "grn/t/experiments/nope/summary").code == "unknown_experiment"
    assert experiment_id(spec) == eid


def test_status_right_after_submit_answers_queued_not_unknown(tmp_path):
    """Between a submit's reply and the loop's admission, the experiment is "queued" (with its run count and
    budget), never "unknown": a client that submits and then asks must not be told it does not exist."""
    from coordinator.service import Coordinator
    from protocol.bus import BusOptions
    from protocol.codec import encode
    from protocol.messages import StatusReply, StatusRequest, SubmitReply, SubmitRequest
    from protocol.spec import ExperimentSpec
    spec = ExperimentSpec.model_validate({"plant": {"name": "single-pole"}, "model": {"name": "imro"},
                                          "budget": {"evaluations": 100}, "runs": 3})
    coordinator = Coordinator(BusOptions(namespace="t"), str(tmp_path / "c.sqlite"))   # never started: no loop
    reply = coordinator._on_submit(encode(SubmitRequest(spec=spec)), "grn/t/submit")
    assert isinstance(reply, SubmitReply)
    status = coordinator._on_status(encode(StatusRequest(experiment=reply.experiment)), "grn/t/status")
    assert isinstance(status, StatusReply)
    (row,) = status.experiments
    assert (row.experiment, row.state, row.runs, row.runs_done, row.budget) == (reply.experiment, "queued", 3, 0, 100)
