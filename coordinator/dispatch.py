"""Lease batches of genomes to workers, re-issue lost work, join results by row offset (flow steps 2-5).

Pure bookkeeping: no bus, no threads of its own, no global state. Time comes from an injected clock (a callable
returning monotonic seconds), so tests drive it with a fake clock. The Zenoh-facing service calls ``submit``,
``pull``, ``complete``, ``worker_lost`` (when a liveliness token goes away), ``expire`` (from its loop) and
``cancel``.

Model:
    A ``WorkItem`` is a block of B genomes (e.g. one run's generation chunk) keyed by a hashable ``key``. Its
    rows are cut into batches only when a worker pulls: a batch is a contiguous row range ``[offset, offset +
    size)`` of one item, ``size <= min(capacity, max_batch)``, with a fresh batch id (uuid4 hex) and a lease
    (worker, deadline = now + lease_s). A lease that expires, or whose worker is lost, goes back to the queue
    at the front of its priority; the rows are then handed out again under a *new* batch id.

Acceptance rule (first valid result wins):
    A result is accepted when its batch id is known and none of its rows has a result yet, its arrays have
    the batch's length, and, if the lease is still live, it comes from the worker holding it. The result of
    an expired or lost lease is still accepted if it arrives first (evaluation is deterministic, so any copy
    is as good as another): it removes the re-queued copy, or supersedes the re-issued lease, whose result
    is then rejected as a duplicate. Rejected results change nothing. ``complete`` returns the finished
    item, its arrays joined by batch offset (never by arrival order), exactly once per item.

Invariants (tested): every row of a live item either has its result, or is queued, or is in a live lease;
a row's result is written once; an item is finished once.

Thread safety: every public method holds an internal ``threading.RLock``, so Zenoh callback threads may call
the dispatcher directly. The clock and ``cancel``'s predicate are called with the lock held.
"""
from __future__ import annotations

import threading
import time
import uuid
from collections import OrderedDict, deque
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["WorkItem", "Lease", "Outcome", "FinishedItem", "Dispatcher"]


@dataclass(frozen=True, eq=False)
class WorkItem:
    """One block of genomes to evaluate. Arrays are made read-only (copied unless given as arrays that own their
    data), and checked on creation.

    Attributes:
        key: hashable id of the piece of work, e.g. ``(experiment, run, generation, chunk)``.
        genomes: float64[B, G].
        starts: float64[B, S] start states, one row per genome.
        indices: int64[B] evaluation indices (genome ids) of the rows.
        payload: opaque dict handed to workers with every batch (the plant/model spec JSON).
        priority: lower is handed out first; ties are first-submitted first.

    Raises:
        ValueError: on wrong dimensions, B == 0, or rows that disagree between the arrays.
        TypeError: if ``key`` is not hashable.
    """

    key: Hashable
    genomes: np.ndarray
    starts: np.ndarray
    indices: np.ndarray
    payload: dict = field(default_factory=dict)
    priority: int = 0
    runs: np.ndarray | None = None   # int64[B] run of each row, when an item gathers several runs' rows

    def __post_init__(self) -> None:
        hash(self.key)  # raises TypeError for an unhashable key
        genomes = _frozen(self.genomes, np.float64)
        starts = _frozen(self.starts, np.float64)
        indices = _frozen(self.indices, np.int64)
        if self.runs is not None:
            runs = _frozen(self.runs, np.int64)
            if runs.shape != (genomes.shape[0],):
                raise ValueError(f"runs must be int64[{genomes.shape[0]}], got shape {runs.shape}")
            object.__setattr__(self, "runs", runs)
        if genomes.ndim != 2 or genomes.shape[0] == 0:
            raise ValueError(f"genomes must be float64[B, G] with B >= 1, got shape {genomes.shape}")
        b = genomes.shape[0]
        if starts.ndim != 2 or starts.shape[0] != b:
            raise ValueError(f"starts must be float64[{b}, S], got shape {starts.shape}")
        if indices.shape != (b,):
            raise ValueError(f"indices must be int64[{b}], got shape {indices.shape}")
        object.__setattr__(self, "genomes", genomes)
        object.__setattr__(self, "starts", starts)
        object.__setattr__(self, "indices", indices)
        object.__setattr__(self, "priority", int(self.priority))

    @property
    def size(self) -> int:
        """B, the number of genomes."""
        return self.genomes.shape[0]


def _frozen(a: Any, dtype: type) -> np.ndarray:
    """A read-only C array of ``a``: ``a`` itself when it owns its data in that form (it is frozen: a batch of
    770 kB is then not copied once more), else a copy; a view is always copied, as its base stays writable."""
    out = np.ascontiguousarray(a, dtype=dtype)
    if out.base is not None:
        out = out.copy()
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Lease:
    """A batch handed to ``worker``: rows ``[offset, offset + size)`` of the item ``key`` (read-only views)."""

    batch_id: str
    worker: str
    key: Hashable
    offset: int
    genomes: np.ndarray   # float64[n, G]
    starts: np.ndarray    # float64[n, S]
    indices: np.ndarray   # int64[n]
    payload: dict
    priority: int
    deadline: float       # clock seconds; the service converts it to the lease duration it puts on the wire
    reissue: bool         # True if these rows had been handed out before
    runs: np.ndarray | None = None   # int64[n] the rows' runs, if the item has them

    @property
    def size(self) -> int:
        return self.genomes.shape[0]


@dataclass(frozen=True, eq=False)
class FinishedItem:
    """Every row of ``item`` has its result; arrays are in the item's row order (fresh, writable copies)."""

    key: Hashable
    item: WorkItem
    fitness: np.ndarray                  # float64[B]
    steps: np.ndarray                    # int64[B]
    status: np.ndarray                   # int64[B]
    reasons: tuple[str | None, ...]      # B entries, None where the evaluation was not void

    @property
    def indices(self) -> np.ndarray:
        return self.item.indices


@dataclass(frozen=True)
class Outcome:
    """What ``complete`` did: accepted or not (with the reason), and the item it finished, if any."""

    accepted: bool
    batch_id: str
    key: Hashable | None = None          # the batch's item key, when known
    reason: str | None = None            # why it was rejected
    finished: FinishedItem | None = None
    foreign: bool = False                # rejected as not the lease holder's (another worker, an unknown id)


@dataclass(eq=False)
class _Item:
    item: WorkItem
    fitness: np.ndarray
    steps: np.ndarray
    status: np.ndarray
    reasons: list
    done: np.ndarray                     # bool[B]
    n_done: int = 0
    cursor: int = 0                      # rows [0, cursor) have been cut into batches at least once
    batches: dict = field(default_factory=dict)   # batch id -> _Batch (live or expired, still accepted)
    queued: list = field(default_factory=list)    # live _Range entries of re-queued rows
    cancelled: bool = False

    @property
    def size(self) -> int:
        return self.done.shape[0]


@dataclass(eq=False)
class _Range:
    state: _Item
    offset: int
    count: int
    alive: bool = True


@dataclass(eq=False)
class _Batch:
    batch_id: str
    state: _Item
    offset: int
    count: int
    worker: str
    deadline: float
    live: bool = True                    # False once expired or its worker was lost


class _Level:
    """The queue of one priority: re-queued ranges first (FIFO among themselves), then fresh items (FIFO)."""

    def __init__(self) -> None:
        self.requeued: deque[_Range] = deque()
        self.fresh: deque[_Item] = deque()

    def head(self) -> _Range | _Item | None:
        while self.requeued and not self.requeued[0].alive:
            self.requeued.popleft()
        if self.requeued:
            return self.requeued[0]
        while self.fresh and (self.fresh[0].cancelled or self.fresh[0].cursor >= self.fresh[0].size):
            self.fresh.popleft()
        return self.fresh[0] if self.fresh else None


_DUPLICATE, _STALE = "duplicate", "stale"


class Dispatcher:
    """Queue of work items, leases of batches, and the join of their results. See the module docstring.

    Args:
        lease_s: seconds a worker holds a batch before ``expire`` re-queues it (``renew`` extends it).
        clock: callable returning monotonic seconds (``time.monotonic``; a fake in tests).
        max_batch: upper bound on rows per batch, whatever the worker's capacity.
        history: how many finished or dropped batch ids are remembered to explain later rejections.

    Raises:
        ValueError: if ``lease_s <= 0``, ``max_batch < 1`` or ``history < 0``.
    """

    def __init__(self, lease_s: float = 30.0, clock: Callable[[], float] = time.monotonic, max_batch: int = 64,
                 *, history: int = 100_000) -> None:
        if not lease_s > 0:
            raise ValueError(f"lease_s must be > 0, got {lease_s!r}")
        if max_batch < 1:
            raise ValueError(f"max_batch must be >= 1, got {max_batch!r}")
        if history < 0:
            raise ValueError(f"history must be >= 0, got {history!r}")
        self.lease_s = float(lease_s)
        self.max_batch = int(max_batch)
        self._clock = clock
        self._history = int(history)
        self._lock = threading.RLock()
        self._items: dict[Hashable, _Item] = {}
        self._levels: dict[int, _Level] = {}
        self._batches: dict[str, _Batch] = {}                       # live and expired-but-acceptable batches
        self._dead: OrderedDict[str, tuple[str, str, Hashable]] = OrderedDict()  # id -> (kind, reason, key)
        self.issued = 0               # leases handed out (including re-issues)
        self.reissued = 0             # leases of rows that had been handed out before
        self.requeued = 0             # leases sent back to the queue by expire / worker_lost
        self.completed = 0            # results accepted
        self.finished_items = 0       # items whose every row has its result
        self.cancelled_items = 0
        self.rejected_duplicates = 0  # the rows already had results (late duplicate, superseded copy)
        self.rejected_stale = 0       # the work was cancelled or superseded
        self.rejected_foreign = 0     # not from the batch's lease holder
        self.rejected_invalid = 0     # unknown batch id, or arrays of the wrong length / shape

    # ------------------------------------------------------------------ queue
    def submit(self, item: WorkItem) -> None:
        """Queue ``item`` behind the items of its priority.

        Raises:
            TypeError: if ``item`` is not a WorkItem.
            ValueError: if an unfinished item with the same key is already queued or leased.
        """
        if not isinstance(item, WorkItem):
            raise TypeError(f"expected a WorkItem, got {type(item).__name__}")
        with self._lock:
            if item.key in self._items:
                raise ValueError(f"an unfinished item with key {item.key!r} is already submitted")
            b = item.size
            state = _Item(item, np.zeros(b), np.zeros(b, np.int64), np.zeros(b, np.int64), [None] * b,
                          np.zeros(b, bool))
            self._items[item.key] = state
            self._level(item.priority).fresh.append(state)

    def pull(self, worker: str, capacity: int) -> Lease | None:
        """Lease the next batch (lowest priority value first) of at most ``min(capacity, max_batch)`` rows to
        ``worker``, or return None if nothing is queued.

        Raises:
            ValueError: if ``capacity < 1``.
        """
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity!r}")
        with self._lock:
            limit = min(int(capacity), self.max_batch)
            for priority in sorted(self._levels):
                head = self._levels[priority].head()
                if head is None:
                    del self._levels[priority]
                    continue
                return self._lease(worker, head, limit)
            return None

    def _lease(self, worker: str, head: _Range | _Item, limit: int) -> Lease:
        if isinstance(head, _Range):
            state, offset, count, reissue = head.state, head.offset, min(limit, head.count), True
            head.offset += count
            head.count -= count
            if head.count == 0:
                self._drop_range(head)
        else:
            state, offset, reissue = head, head.cursor, False
            count = min(limit, head.size - head.cursor)
            head.cursor += count
        batch_id = uuid.uuid4().hex
        deadline = self._clock() + self.lease_s
        batch = _Batch(batch_id, state, offset, count, worker, deadline)
        self._batches[batch_id] = batch
        state.batches[batch_id] = batch
        self.issued += 1
        self.reissued += reissue
        item, rows = state.item, slice(offset, offset + count)
        return Lease(batch_id, worker, item.key, offset, item.genomes[rows], item.starts[rows], item.indices[rows],
                     item.payload, item.priority, deadline, reissue,
                     None if item.runs is None else item.runs[rows])

    # ---------------------------------------------------------------- results
    def complete(self, batch_id: str, worker: str, fitness: Any, steps: Any, status: Any,
                 reasons: Sequence[str | None] | None = None) -> Outcome:
        """Record the result of batch ``batch_id`` from ``worker``; never raises on a bad result.

        Args:
            fitness: float64[n]; steps: int64[n]; status: int64[n]; reasons: n entries (or None: all None),
                where n is the batch's size.

        Returns:
            Outcome(accepted=True, finished=FinishedItem | None) if accepted, else Outcome(accepted=False,
            reason=...) and nothing changed.
        """
        with self._lock:
            batch = self._batches.get(batch_id)
            if batch is None:
                dead = self._dead.get(batch_id)
                if dead is None:
                    self.rejected_invalid += 1
                    return Outcome(False, batch_id, reason=f"unknown batch id {batch_id!r}", foreign=True)
                kind, why, key = dead
                if kind == _DUPLICATE:
                    self.rejected_duplicates += 1
                else:
                    self.rejected_stale += 1
                return Outcome(False, batch_id, key, why)
            state, key = batch.state, batch.state.item.key
            if batch.worker != worker:
                # only the lease holder's result counts, live or expired: the batch id (random, sent to the holder
                # alone) and the holder's worker id must both match
                self.rejected_foreign += 1
                return Outcome(False, batch_id, key, f"batch {batch_id} is leased to another worker, not to "
                                                     f"{worker!r}", foreign=True)
            arrays = _check_result(batch, fitness, steps, status, reasons)
            if isinstance(arrays, str):
                self.rejected_invalid += 1
                return Outcome(False, batch_id, key, arrays)
            rows = slice(batch.offset, batch.offset + batch.count)
            if state.done[rows].any():
                # only an expired batch can get here: some of its rows came back under a re-issued id
                self.rejected_duplicates += 1
                return Outcome(False, batch_id, key, f"rows {rows.start}:{rows.stop} of item {key!r} already have "
                                                     "results (from a re-issued batch)")
            fit, stp, sts, rsn = arrays
            state.fitness[rows], state.steps[rows], state.status[rows] = fit, stp, sts
            state.reasons[rows] = rsn
            state.done[rows] = True
            state.n_done += batch.count
            self.completed += 1
            self._forget(batch, _DUPLICATE, f"batch {batch_id} already completed")
            self._settle(state, batch_id)
            finished = None
            if state.n_done == state.size:
                del self._items[key]
                self.finished_items += 1
                finished = FinishedItem(key, state.item, state.fitness, state.steps, state.status,
                                        tuple(state.reasons))
            return Outcome(True, batch_id, key, finished=finished)

    def _settle(self, state: _Item, by: str) -> None:
        """After rows of ``state`` got results: trim re-queued ranges, supersede batches now fully done."""
        for rng in list(state.queued):
            pieces = _undone_runs(state.done, rng.offset, rng.count)
            if not pieces:
                self._drop_range(rng)
            elif len(pieces) == 1:
                rng.offset, rng.count = pieces[0]
            else:
                self._drop_range(rng)
                for off, n in pieces:
                    self._queue_range(state, off, n)
        for other in list(state.batches.values()):
            if state.done[other.offset:other.offset + other.count].all():
                self._forget(other, _DUPLICATE, f"rows of batch {other.batch_id} were completed by batch {by}")

    def renew(self, batch_id: str, worker: str) -> bool:
        """Extend a live lease held by ``worker`` to now + lease_s. Returns False if it is not such a lease."""
        with self._lock:
            batch = self._batches.get(batch_id)
            if batch is None or not batch.live or batch.worker != worker:
                return False
            batch.deadline = self._clock() + self.lease_s
            return True

    # ---------------------------------------------------------------- failure
    def worker_lost(self, worker: str) -> list[str]:
        """Re-queue (at the front of their priority) every batch leased to ``worker``; return their ids.

        A result the lost worker still sends for them is accepted if it comes before the re-issued copy's.
        """
        with self._lock:
            lost = [b for b in self._batches.values() if b.live and b.worker == worker]
            for b in lost:
                self._requeue(b)
            return [b.batch_id for b in lost]

    def expire(self) -> list[str]:
        """Re-queue every live lease whose deadline is at or before now; return their ids (lease order)."""
        with self._lock:
            now = self._clock()
            late = [b for b in self._batches.values() if b.live and b.deadline <= now]
            for b in late:
                self._requeue(b)
            return [b.batch_id for b in late]

    def cancel(self, predicate: Callable[[Hashable], bool]) -> list[Hashable]:
        """Drop every unfinished item whose key satisfies ``predicate``: its queued rows and its leases. Later
        results for them are rejected (stale). Returns the dropped keys."""
        with self._lock:
            keys = [k for k in self._items if predicate(k)]
            for k in keys:
                state = self._items.pop(k)
                state.cancelled = True
                for rng in list(state.queued):
                    self._drop_range(rng)
                for b in list(state.batches.values()):
                    self._forget(b, _STALE, f"item {k!r} of batch {b.batch_id} was cancelled")
            self.cancelled_items += len(keys)
            return keys

    # --------------------------------------------------------- introspection
    @property
    def queued_rows(self) -> int:
        """Rows waiting to be handed out (fresh and re-queued)."""
        with self._lock:
            return sum(s.size - s.cursor + sum(r.count for r in s.queued) for s in self._items.values())

    @property
    def outstanding(self) -> dict[str, list[str]]:
        """Live lease ids per worker, in lease order."""
        with self._lock:
            out: dict[str, list[str]] = {}
            for b in self._batches.values():
                if b.live:
                    out.setdefault(b.worker, []).append(b.batch_id)
            return out

    @property
    def unfinished_items(self) -> int:
        """Items submitted and neither finished nor cancelled."""
        with self._lock:
            return len(self._items)

    @property
    def idle(self) -> bool:
        """True when no item is unfinished."""
        return self.unfinished_items == 0

    @property
    def counters(self) -> dict[str, int]:
        with self._lock:
            return {name: getattr(self, name) for name in (
                "issued", "reissued", "requeued", "completed", "finished_items", "cancelled_items",
                "rejected_duplicates", "rejected_stale", "rejected_invalid", "rejected_foreign")}

    # ---------------------------------------------------------------- helpers
    def _level(self, priority: int) -> _Level:
        level = self._levels.get(priority)
        if level is None:
            level = self._levels[priority] = _Level()
        return level

    def _queue_range(self, state: _Item, offset: int, count: int) -> None:
        """Append a re-queued range behind the other re-queued ranges of its priority (ahead of fresh rows)."""
        rng = _Range(state, offset, count)
        state.queued.append(rng)
        self._level(state.item.priority).requeued.append(rng)

    def _drop_range(self, rng: _Range) -> None:
        rng.alive = False
        rng.state.queued.remove(rng)

    def _requeue(self, batch: _Batch) -> None:
        """Put a live lease's rows back in the queue; the batch stays acceptable until its rows are done."""
        batch.live = False
        self.requeued += 1
        for off, n in _undone_runs(batch.state.done, batch.offset, batch.count):
            self._queue_range(batch.state, off, n)

    def _forget(self, batch: _Batch, kind: str, reason: str) -> None:
        del self._batches[batch.batch_id]
        del batch.state.batches[batch.batch_id]
        if self._history:
            self._dead[batch.batch_id] = (kind, reason, batch.state.item.key)
            while len(self._dead) > self._history:
                self._dead.popitem(last=False)


def _undone_runs(done: np.ndarray, offset: int, count: int) -> list[tuple[int, int]]:
    """Maximal runs (offset, count) of rows in [offset, offset + count) without a result."""
    runs, start = [], None
    for i in range(offset, offset + count):
        if not done[i] and start is None:
            start = i
        elif done[i] and start is not None:
            runs.append((start, i - start))
            start = None
    if start is not None:
        runs.append((start, offset + count - start))
    return runs


def _check_result(batch: _Batch, fitness: Any, steps: Any, status: Any,
                  reasons: Sequence[str | None] | None) -> tuple | str:
    """The result as (float64[n], int64[n], int64[n], list[n]), or a string saying what is wrong with it."""
    n = batch.count
    where = f"batch {batch.batch_id} (rows {batch.offset}:{batch.offset + n} of item {batch.state.item.key!r})"
    out = []
    for name, value, dtype in (("fitness", fitness, np.float64), ("steps", steps, np.int64),
                               ("status", status, np.int64)):
        try:
            a = np.asarray(value, dtype=dtype)
        except (TypeError, ValueError) as exc:
            return f"{name} of {where} is not a {np.dtype(dtype).name} array: {exc}"
        if a.shape != (n,):
            return f"{name} of {where} has shape {a.shape}, expected ({n},)"
        out.append(a)
    if reasons is None:
        out.append([None] * n)
    else:
        try:
            rsn = list(reasons)
        except TypeError:
            return f"reasons of {where} is not a sequence"
        if len(rsn) != n:
            return f"reasons of {where} has {len(rsn)} entries, expected {n}"
        if any(r is not None and not isinstance(r, str) for r in rsn):
            return f"reasons of {where} must be str or None"
        out.append(rsn)
    return tuple(out)
