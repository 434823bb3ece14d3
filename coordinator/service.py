"""The Zenoh-facing coordinator: submit/status/work/result queryables, worker liveliness, progress and events.

All evolutionary state lives in :class:`RunDriver` objects touched only by the coordinator's own loop thread;
Zenoh callbacks (which run on Zenoh threads, one query at a time per queryable) only decode, validate, talk to
the thread-safe :class:`Dispatcher` and hand finished work to the loop through a queue. Every callback
answers (reply or reply_err): an exception inside a Zenoh callback would otherwise be swallowed. A pull that
finds no work is the exception: it is parked, and the loop answers it as soon as it has fed new rows (or with
NoWork after ``park_s``), so idle workers do not poll.

The coordinator runs no rollouts: a finished run whose task has a generalisation grid (§7.3, §7.4) hands its
controller's grid to the workers as one more work item (leased, re-queued and deduplicated like a generation's
rows) and is stored when the grid's rows come back, summarised by :func:`workers.evaluate.grid_summary` as an
in-process run's are.

Each run is checkpointed in SQLite between generations, at most once a ``checkpoint_interval_s``, and the
checkpoints taken are written together in one transaction at most as often, and so are the finished runs (at
once when the last run of an experiment ends); a restarted coordinator resumes the experiments it finds running
from their last checkpoints and, runs being pure functions of (spec, run), reaches the same results. A run whose
grid was out when the coordinator stopped, or which had finished but was not written when it died, is not stored:
it is resumed from its last checkpoint like any unfinished run, evolves again to the same final controller (and
hands out its grid again).
"""
from __future__ import annotations

import logging
import math
import queue
import signal
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import zenoh

from coordinator.dispatch import Dispatcher, WorkItem
from coordinator.experiment import RunDriver, RunResult, setup
from coordinator.limits import MAX_EXPERIMENTS, MAX_WORK, SaidOnce
from coordinator.report import summary_object
from coordinator.store import Store, checkpoint_text, experiment_id
from plants.kinds import STATUS_REFUSED
from protocol import codec
from protocol.bus import BusOptions
from protocol.keys import Keys
from protocol.messages import (
    Ack,
    Batch,
    ErrorReply,
    Event,
    ExperimentStatus,
    NoWork,
    Progress,
    PullRequest,
    Result,
    StatusReply,
    StatusRequest,
    SubmitReply,
    SubmitRequest,
)
from protocol.results_version import RESULTS_VERSION, other_code
from protocol.session import open_session
from protocol.spec import ExperimentSpec, needs_environment, parse_spec
from workers.evaluate import grid_inputs, grid_summary

log = logging.getLogger("grn.coordinator")

NOT_RESUMED = "not resumed; submit it without resume to start it afresh"
_PARKED = object()   # a handler's reply meaning: the query is answered later


@dataclass
class _Experiment:
    eid: str
    spec: ExperimentSpec
    seq: int
    drivers: dict[int, RunDriver] = field(default_factory=dict)     # unfinished runs
    waiting: set[int] = field(default_factory=set)                 # runs with work on the bus
    results: dict[int, RunResult] = field(default_factory=dict)
    requests: int = 0
    simulated: int = 0                                             # rows delivered since this coordinator started
    checkpointed: dict[int, float] = field(default_factory=dict)   # run -> monotonic time of its last checkpoint
    items: dict[tuple, list[tuple[int, int, int]]] = field(default_factory=dict)  # item key -> (run, offset, n)
    pending: dict[int, RunDriver] = field(default_factory=dict)   # runs evolved, their grid out
    grids: dict[tuple, int] = field(default_factory=dict)         # grid item key -> run
    progress: object | None = None                                # its Progress publisher (on a bus)
    listened: bool = False            # some subscriber matches the progress key (kept by a matching listener)
    progress_listener: object | None = None
    payload: dict = field(init=False)                             # what every work item carries besides its rows

    def __post_init__(self) -> None:
        spec = self.spec
        self.payload = {"plant": spec.plant.model_dump(mode="json"), "model": spec.model.model_dump(mode="json"),
                        "seed": spec.seed}

    @property
    def done(self) -> bool:
        return len(self.results) == self.spec.runs


class Coordinator:
    """Serves experiments to workers over Zenoh. ``start()`` returns at once; ``stop()`` ends it."""

    def __init__(self, opts: BusOptions, db_path: str, *, lease_s: float = 30.0, max_batch: int = 1024,
                 generalise: bool = True, checkpoint_interval_s: float = 1.0, checkpoint_share: float = 0.02,
                 batch_target_s: float = 0.05, park_s: float = 0.5, resume_unfinished: bool = True,
                 max_experiments: int = MAX_EXPERIMENTS, max_work: int = MAX_WORK) -> None:
        self.opts = opts
        # what one client can make this coordinator hold: experiments queued or running, and one spec's work
        self.max_experiments = max_experiments
        self.max_work = max_work
        # a site's coordinator resumes what its database left running; a private one (``grn run``) only what
        # it is given
        self.resume_unfinished = resume_unfinished
        # batches are sized to take about batch_target_s on a worker (from its reported compute seconds per row), so a
        # generation of slow evaluations is spread in small pieces (no worker idles behind a long half of the
        # queue) while trivial ones still travel in large batches (few round trips)
        self.batch_target_s = batch_target_s
        self._row_cost: float | None = None
        self._cost_lock = threading.Lock()
        # a run is checkpointed at a generation boundary at most this often, and the checkpoints taken are written
        # together at most this often (one commit): a restart resumes from the last checkpoint written and
        # recomputes the generations since (the same results, RunDriver is deterministic)
        self.checkpoint_interval_s = checkpoint_interval_s
        # with an interval, also as seldom as keeps checkpoints (taking and writing them) under checkpoint_share of
        # the loop thread's time: the more runs, the longer each run's interval
        self.checkpoint_share = checkpoint_share
        self._checkpoints: dict[tuple[str, int], str] = {}   # (experiment, run) -> state taken, not yet written
        self._written = -math.inf                             # monotonic time of the last checkpoint write
        self._checkpoint_s = 0.0                              # seconds per checkpoint (taken and written), EWMA
        self._stored: list[tuple[_Experiment, RunResult]] = []  # finished runs not yet written, stored together
        self._runs_written = -math.inf                        # monotonic time of the last write of runs
        self.keys = Keys(opts.namespace)
        self.db_path = db_path
        self.dispatcher = Dispatcher(lease_s=lease_s, max_batch=max_batch)
        self.max_batch = max_batch
        # a finished run of a task with a generalisation grid has its grid evaluated by the workers (False: the
        # run is stored without it)
        self.generalise = generalise
        self.experiments: dict[str, _Experiment] = {}
        # a pull that finds no work waits up to park_s for some (0: answered NoWork at once), instead of the worker
        # asking again every 20 ms: idle workers cost the coordinator nothing, and get work as soon as there is some
        self.park_s = park_s
        self._parked: deque = deque()             # (query, PullRequest, deadline), oldest first
        self._parked_lock = threading.Lock()
        self._lock = threading.Lock()             # guards self.experiments for status replies
        self._submitted: queue.Queue = queue.Queue()
        self._finished: queue.Queue = queue.Queue()
        self._wake = threading.Event()
        self._serve = threading.Event()           # wakes the thread answering parked pulls: there is work
        self._stop = threading.Event()
        self._workers: set[str] = set()
        self._accepted: dict[str, ExperimentSpec] = {}  # submitted, not yet admitted by the loop
        self._seq = 0
        self._thread: threading.Thread | None = None
        self._answerer: threading.Thread | None = None
        self.session = None
        self.bad_messages = 0
        self._version_said = SaidOnce()           # workers of another results version (said once each)
        self.refused_results = 0                  # results not from their batch's lease holder, dropped
        self._refused_said = SaidOnce()           # their worker ids, said once each

    @property
    def refused_workers(self) -> set[str]:
        """Workers of another results version refused lately (the most recent ``REFUSED_WORKERS_KEPT``)."""
        return set(self._version_said)

    @property
    def workers(self) -> set[str]:
        """Workers whose liveliness token is present."""
        return set(self._workers)

    # ---- lifecycle -----------------------------------------------------------------------------------
    def start(self) -> Coordinator:
        Store(self.db_path).close()  # an unusable database raises StoreError here, not in the loop's thread
        self.session = open_session(self.opts)
        s = self.session
        self._decls = [
            s.declare_queryable(self.keys.submit, self._guard(self._on_submit)),
            s.declare_queryable(self.keys.status, self._guard(self._on_status)),
            s.declare_queryable(self.keys.work, self._guard(self._on_work, parks=True)),
            s.declare_queryable(self.keys.result, self._guard(self._on_result, parks=True)),
            s.declare_queryable(self.keys.summary_any, self._guard(self._on_summary)),
            s.liveliness().declare_subscriber(self.keys.workers_any, self._on_worker, history=True),
        ]
        self._token = s.liveliness().declare_token(self.keys.coordinator_token)
        self._thread = threading.Thread(target=self._loop, name="coordinator-loop", daemon=True)
        self._answerer = threading.Thread(target=self._answer_parked, name="coordinator-answers", daemon=True)
        self._thread.start()
        self._answerer.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        self._serve.set()
        for thread in (self._answerer, self._thread):
            if thread is not None:
                thread.join(timeout=30)
        if self.session is not None:
            for d in self._decls:
                d.undeclare()
            self._token.undeclare()
            self.session.close()
            self.session = None

    def __enter__(self) -> Coordinator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---- Zenoh callbacks (Zenoh threads) --------------------------------------------------------------
    def _guard(self, handler, parks: bool = False):
        """A queryable callback answering ``handler(payload, key)``'s reply (a message, or a list of them replied
        in order), or an ErrorReply. With ``parks``, the handler may ask for the query to be parked after its
        replies (``park=``; its reply, or the last of its list, is then ``_PARKED``): the query is answered later,
        by the thread answering parked pulls."""
        def wrapped(query) -> None:
            to_park: list[PullRequest] = []   # parked only once this callback has sent its replies
            try:
                payload = query.payload.to_bytes() if query.payload is not None else b""
                if parks:
                    reply = handler(payload, str(query.key_expr), park=to_park.append)
                else:
                    reply = handler(payload, str(query.key_expr))
            except codec.CodecError as exc:
                self.bad_messages += 1
                log.warning("refused message on %s: %s", query.key_expr, exc)
                reply = ErrorReply(code="bad_message", message=str(exc), field=None)
            except Exception as exc:  # noqa: BLE001 - a callback must always answer
                log.exception("error serving %s", query.key_expr)
                reply = ErrorReply(code="internal", message=f"{type(exc).__name__}: {exc}", field=None)
            replies = [r for r in (reply if isinstance(reply, list) else [reply]) if r is not _PARKED]
            try:
                for r in replies:
                    query.reply(query.key_expr, codec.encode(r))
            finally:
                if to_park:
                    # the last use of the query here: another thread may answer it from now on (doing so while
                    # this callback still replies would send the batch first, or fail on the binding's borrow)
                    self._park(query, to_park[0])
                else:
                    query.drop()  # final at once: the querier's get returns now, not at its timeout
        return wrapped

    def _on_submit(self, payload: bytes, key: str):
        try:
            msg = codec.decode(payload, SubmitRequest)
        except codec.CodecError as exc:
            field_name = getattr(exc, "field", None)
            return ErrorReply(code="invalid_spec", message=str(exc), field=field_name)
        missing = needs_environment(msg.spec)
        if missing is not None:
            return ErrorReply(code="invalid_spec", message=missing, field="plant.environment")
        refusal = self._over_bounds(msg.spec)
        if refusal is not None:
            return refusal
        try:
            setup(msg.spec)  # a spec can validate yet not build (e.g. more inputs than IMRO state positions)
        except (ValueError, TypeError) as exc:
            return ErrorReply(code="invalid_spec", message=f"spec cannot be built: {exc}", field="model")
        eid = experiment_id(msg.spec)
        if msg.resume:   # refused at once, in one line: resuming would mix two codes' results in one experiment
            store = Store(self.db_path)
            try:
                mixed = store.mixing(eid)
            finally:
                store.close()
            if mixed is not None:
                return ErrorReply(code="results_version", message=mixed, field="resume")
        with self._lock:
            self._accepted[eid] = msg.spec
        self._submitted.put((eid, msg.spec, msg.resume))
        self._wake.set()
        return SubmitReply(experiment=eid)

    def _over_bounds(self, spec: ExperimentSpec) -> ErrorReply | None:
        """The refusal of a spec beyond what this coordinator takes (``max_work``, ``max_experiments``), or None."""
        work = spec.runs * spec.budget.evaluations
        if work > self.max_work:
            return ErrorReply(code="too_much_work", field="budget.evaluations",
                              message=f"runs x budget.evaluations = {work:,} evaluations; this coordinator takes at "
                                      f"most {self.max_work:,} per spec (grn coordinator --max-work)")
        eid = experiment_id(spec)
        with self._lock:
            held = {e.eid for e in self.experiments.values() if not e.done} | set(self._accepted)
        if eid not in held and len(held) >= self.max_experiments:
            return ErrorReply(code="busy", field=None,
                              message=f"this coordinator holds {len(held)} experiments queued or running, its limit "
                                      "(grn coordinator --max-experiments); submit again when some are done")
        return None

    def _on_status(self, payload: bytes, key: str):
        msg = codec.decode(payload, StatusRequest) if payload else StatusRequest()
        with self._lock:
            exps = [e for e in self.experiments.values() if msg.experiment in (None, e.eid)]
            rows = [self._status_row(e) for e in exps]
            rows += [ExperimentStatus(experiment=eid, title=spec.title, state="queued", runs=spec.runs,
                                      budget=spec.budget.evaluations, workers=len(self._workers))
                     for eid, spec in self._accepted.items()
                     if eid not in self.experiments and msg.experiment in (None, eid)]
        if msg.experiment is not None and not rows:
            return ErrorReply(code="unknown_experiment", message=f"no experiment {msg.experiment!r}",
                              field="experiment")
        return StatusReply(experiments=rows, refused_results=self.refused_results, bad_messages=self.bad_messages)

    def _status_row(self, e: _Experiment) -> ExperimentStatus:
        """Counters from the runs themselves (stored and in progress), so they survive a restart and agree with
        what a watcher sees: a run counts as solved as soon as it reaches success."""
        # the loop thread may change the dicts; a copy is consistent enough (runs whose grid is out count here)
        drivers = list(e.drivers.values()) + list(e.pending.values())
        return ExperimentStatus(
            experiment=e.eid, title=e.spec.title, state="done" if e.done else "running", runs=e.spec.runs,
            runs_done=len(e.results),
            solved=sum(r.solved for r in e.results.values()) + sum(d.solved_at is not None for d in drivers),
            evaluations=sum(r.evaluations for r in e.results.values()) + sum(d.used for d in drivers),
            evaluations_left=sum(max(0, d.limit - d.used) for d in drivers), budget=e.spec.budget.evaluations,
            rows_simulated=e.simulated, workers=len(self._workers))

    def _on_work(self, payload: bytes, key: str, park=None):
        """A Batch for the pulling worker, or NoWork; with ``park``, a pull that finds no work is parked
        (answered as soon as there is work, or with NoWork after ``park_s``)."""
        return self._pull_reply(codec.decode(payload, PullRequest), park)

    def _pull_reply(self, msg: PullRequest, park=None):
        """A pull's reply: a Batch, or NoWork, or (with ``park``) _PARKED; an ErrorReply to a worker of another
        results version, which gets no work."""
        if msg.results_version != RESULTS_VERSION:
            return self._refuse(msg.worker, msg.results_version)
        batch = self._lease_batch(msg)
        if batch is not None:
            return batch
        if park is not None and self.park_s > 0:
            park(msg)
            return _PARKED
        return NoWork(retry_after_s=0.02)

    def _park(self, query, msg: PullRequest) -> None:
        with self._parked_lock:
            self._parked.append((query, msg, time.monotonic() + self.park_s))
        _notify(self._serve)   # work may have come in meanwhile: look at once

    def _answer_parked(self) -> None:
        """The thread answering parked pulls, woken when work is queued (and every 50 ms, to time pulls out):
        encoding and sending a batch then does not hold up the loop feeding the next runs."""
        while not self._stop.is_set():
            self._serve.wait(0.05)
            self._serve.clear()
            try:
                self._serve_parked()
            except Exception:  # noqa: BLE001 - a failed answer must not stop the answers; its lease expires
                log.exception("answering parked pulls")

    def _serve_parked(self, stopping: bool = False) -> None:
        """Answer parked pulls, oldest first, while there is work; then those parked ``park_s`` with NoWork
        (a worker asks again at once). A pull of a worker whose token has gone is dropped unanswered."""
        now = time.monotonic()
        while True:
            with self._parked_lock:
                if not self._parked:
                    return
                query, msg, deadline = self._parked[0]
                if msg.worker in self._workers and not stopping:
                    batch = self._lease_batch(msg)
                    if batch is None and deadline > now:
                        break
                else:
                    batch = None
                self._parked.popleft()
            self._answer(query, batch if batch is not None else NoWork(retry_after_s=0.0),
                         reply=stopping or msg.worker in self._workers)
        with self._parked_lock:   # no work for the oldest: time out the others that are due
            due = [p for p in self._parked if p[2] <= now]
            self._parked = deque(p for p in self._parked if p[2] > now)
        for query, _, _ in due:
            self._answer(query, NoWork(retry_after_s=0.0))

    def _answer(self, query, msg, reply: bool = True) -> None:
        try:
            if reply:
                query.reply(query.key_expr, codec.encode(msg))
        except Exception:  # noqa: BLE001 - the querier may have gone; its lease expires or is re-queued
            log.exception("answering a parked pull")
        finally:
            query.drop()

    def _lease_batch(self, msg: PullRequest) -> Batch | None:
        """Lease about ``batch_target_s`` of work (at most the worker's capacity) to ``msg.worker``, or None."""
        cost = self._row_cost
        if cost is None:
            # no cost measured yet: share the queue fairly among the live workers
            limit = min(msg.capacity, -(-self.dispatcher.queued_rows // max(1, len(self._workers))))
        else:
            # about batch_target_s of work: slow rollouts go out in small pieces (spread over the workers),
            # trivial ones in full batches (a short queue is not cut in halves: fewer round trips)
            limit = min(msg.capacity, max(1, int(self.batch_target_s / cost)))
        lease = self.dispatcher.pull(msg.worker, max(1, limit))
        if lease is None:
            return None
        runs = np.asarray(lease.runs)
        p = lease.payload
        grid = p.get("kind") == "grid"   # a run's generalisation grid: its rows' seeds travel with them
        return Batch(batch=lease.batch_id, experiment=lease.key[0], run=int(runs[0]),
                     generation=int(p["generation"]), plant=p["plant"], model=p["model"],
                     genomes=np.asarray(lease.genomes), starts=np.asarray(lease.starts),
                     indices=np.asarray(lease.indices), lease_s=self.dispatcher.lease_s, seed=int(p["seed"]),
                     runs=None if (runs == runs[0]).all() else runs, kind="grid" if grid else "evaluate",
                     max_steps=int(p["max_steps"]) if grid else None,
                     seeds=p["seeds"][lease.offset:lease.offset + lease.size] if grid else None)

    def _on_result(self, payload: bytes, key: str, park=None):
        """The Ack of a worker's result; for a result that is also the worker's next pull (``next_capacity``),
        the Ack and then the pull's reply (:meth:`_pull_reply`)."""
        msg = codec.decode(payload, Result)
        if msg.results_version != RESULTS_VERSION:   # its rows stay leased until the lease expires
            refusal = self._refuse(msg.worker, msg.results_version)
            return [Ack(batch=msg.batch, accepted=False, reason=refusal.message), refusal]
        out = self.dispatcher.complete(msg.batch, msg.worker, msg.fitness, msg.steps, msg.status, msg.reasons)
        if out.foreign:
            self._refused_result(msg.worker, out.reason)
        if out.accepted and msg.compute_s > 0:
            # the worker's own compute time, not the round trip: queueing and latency must not shrink batches
            per_row = msg.compute_s / msg.fitness.shape[0]
            with self._cost_lock:
                self._row_cost = per_row if self._row_cost is None else 0.8 * self._row_cost + 0.2 * per_row
        if out.finished is not None:
            self._finished.put(out.finished)
            _notify(self._wake)
        ack = Ack(batch=msg.batch, accepted=out.accepted, reason=out.reason)
        if msg.next_capacity == 0:
            return ack
        pull = PullRequest(worker=msg.worker, capacity=msg.next_capacity, results_version=msg.results_version)
        return [ack, self._pull_reply(pull, park)]

    def _refused_result(self, worker: str, reason: str | None) -> None:
        """Count a result that is not its lease holder's (dropped); log it once per worker id, remembering at most
        ``REFUSED_WORKERS_KEPT`` ids (invented ids cannot grow the set without limit)."""
        self.refused_results += 1
        if self._refused_said.first(worker):
            log.warning("result from worker %s dropped: %s (said once per worker)", worker, reason)

    def _refuse(self, worker: str, version: int) -> ErrorReply:
        """The ErrorReply to a worker whose code is of another results version (logged once per worker)."""
        text = other_code(f"worker {worker}", version)
        if self._version_said.first(worker):
            log.warning("%s", text)
        return ErrorReply(code="results_version", message=text, field="results_version")

    def _on_summary(self, payload: bytes, key: str):
        """A finished experiment's summary (for watchers that arrive after the end), read from the store."""
        eid = key.split("/")[-2]
        with self._lock:
            exp = self.experiments.get(eid)
            busy = eid in self._accepted or (exp is not None and not exp.done)
        if busy:
            return ErrorReply(code="not_ready", message=f"experiment {eid!r} is running", field=None)
        store = Store(self.db_path)
        try:
            state = store.status_of(eid)
            if state is None:
                return ErrorReply(code="unknown_experiment", message=f"no experiment {eid!r}", field="experiment")
            if state == "failed":
                reason = store.failure(eid)
                mixed = None if reason else store.mixing(eid, NOT_RESUMED)   # another results version's rows
                return ErrorReply(code="experiment_failed", message=f"experiment {eid} failed: {reason}" if reason
                                  else mixed or f"experiment {eid!r} failed to start (see the coordinator's log)",
                                  field="experiment")
            if state != "done":
                return ErrorReply(code="not_ready", message=f"experiment {eid!r} is not finished", field=None)
            return Event(experiment=eid, kind="experiment_done", run=None,
                         data=summary_object(eid, store.spec(eid), store.runs(eid), store.results_version(eid)))
        finally:
            store.close()

    def _on_worker(self, sample) -> None:
        try:
            worker = str(sample.key_expr).rsplit("/", 1)[-1]
            if sample.kind == zenoh.SampleKind.DELETE:
                self._workers.discard(worker)
                lost = self.dispatcher.worker_lost(worker)
                log.info("worker %s left%s", worker, f"; {len(lost)} batches re-queued" if lost else "")
                self._wake.set()
            else:
                if worker not in self._workers:
                    log.info("worker %s joined (%d workers)", worker, len(self._workers) + 1)
                self._workers.add(worker)
        except Exception:  # noqa: BLE001
            log.exception("liveliness callback")

    # ---- the loop (one thread owns the drivers and the store) -----------------------------------------
    def _loop(self) -> None:
        warm_up_search()
        store = Store(self.db_path)
        try:
            for eid in store.unfinished() if self.resume_unfinished else ():
                self._admit(store, eid, store.spec(eid), resume=True)   # not if another results version ran it
            while not self._stop.is_set():
                self._wake.wait(0.05)
                self._wake.clear()
                self._admit_submitted(store)
                self._deliver_finished(store)
                self._expire_leases()
                self._feed(store)
                _notify(self._serve)   # rows may be queued again (expired leases, lost workers)
        except Exception:  # noqa: BLE001
            log.exception("coordinator loop crashed")
            raise
        finally:
            try:
                if self._answerer is not None and self._stop.is_set():
                    self._answerer.join(timeout=30)
                self._serve_parked(stopping=True)
                self._write_runs(store, force=True)
                self._write_checkpoints(store, force=True)
            finally:
                store.close()

    def _admit_submitted(self, store: Store) -> None:
        """Admit every experiment submitted since the last pass."""
        while True:
            try:
                eid, spec, resume = self._submitted.get_nowait()
            except queue.Empty:
                return
            if eid not in self.experiments or self.experiments[eid].done:
                # a running experiment (its coordinator died) always resumes; an interrupted or finished one
                # only when asked, otherwise it starts afresh (so does a running one of other code, unasked)
                state = store.status_of(eid)
                self._admit(store, eid, spec, resume=state == "running" or (resume and state is not None),
                            fresh_if_mixed=not resume)
            with self._lock:
                self._accepted.pop(eid, None)

    def _deliver_finished(self, store: Store) -> None:
        """Hand every work item whose rows are all back to its runs, then store the runs that finished and write
        the checkpoints taken (if the last write is ``checkpoint_interval_s`` old)."""
        while True:
            try:
                fin = self._finished.get_nowait()
            except queue.Empty:
                break
            self._deliver(store, fin)
        self._write_runs(store)
        self._write_checkpoints(store)

    def _checkpoint_due(self, exp: _Experiment, run: int, now: float) -> bool:
        """Whether a run at a generation boundary is checkpointed now: its last checkpoint is older than the
        interval, or than the runs' checkpoints take under ``checkpoint_share`` of the loop (interval 0: always)."""
        if self.checkpoint_interval_s <= 0:
            return True
        runs = sum(len(e.drivers) for e in self.experiments.values())
        interval = max(self.checkpoint_interval_s, runs * self._checkpoint_s / self.checkpoint_share)
        return now - exp.checkpointed.get(run, -math.inf) >= interval

    def _take_checkpoint(self, exp: _Experiment, run: int, driver: RunDriver, now: float) -> None:
        t0 = time.perf_counter()
        self._checkpoints[(exp.eid, run)] = checkpoint_text(driver.state())   # written by _write_checkpoints
        exp.checkpointed[run] = now
        self._checkpoint_s = 0.9 * self._checkpoint_s + 0.1 * (time.perf_counter() - t0)

    def _write_checkpoints(self, store: Store, force: bool = False) -> None:
        """Write every checkpoint taken since the last write in one transaction (at most once an interval)."""
        now = time.monotonic()
        if self._checkpoints and (force or now - self._written >= self.checkpoint_interval_s):
            t0 = time.perf_counter()
            store.save_checkpoints(self._checkpoints)
            self._checkpoint_s += 0.1 * (time.perf_counter() - t0) / len(self._checkpoints)
            self._checkpoints = {}
            self._written = now

    def _expire_leases(self) -> None:
        """Re-queue the batches whose leases ran out (a hung worker's, or one whose token went unnoticed)."""
        late = self.dispatcher.expire()
        if late:
            log.info("%d batches re-queued: their leases expired (%s)", len(late), ", ".join(late[:3]))

    def _admit(self, store: Store, eid: str, spec: ExperimentSpec, resume: bool, fresh_if_mixed: bool = False) -> None:
        """Start (or resume from checkpoints and stored run results) an experiment. A resume never mixes results
        versions: when another one stored runs or checkpoints of it, the experiment starts afresh if
        ``fresh_if_mixed`` (nobody asked to keep them), else it fails with the reason (its rows kept)."""
        mixed = store.mixing(eid, NOT_RESUMED) if resume else None
        if mixed is not None and fresh_if_mixed:
            log.info("experiment %s starts afresh: %s", eid, mixed)
            resume = False
        elif mixed is not None:
            log.error("experiment %s cannot resume: %s", eid, mixed)
            store.set_status(eid, "failed")   # its rows kept: the reason is read from them (store.mixing)
            self._publish(self.keys.events(eid), Event(experiment=eid, kind="experiment_failed", run=None,
                                                       data={"reason": mixed}))
            return
        if not resume:
            store.begin(spec)
        elif store.status_of(eid) != "running":
            store.set_status(eid, "running")
        done = {r.run: r for r in store.runs(eid)} if resume else {}
        ckpt = store.checkpoints(eid) if resume else {}
        self._seq += 1
        exp = _Experiment(eid, spec, self._seq, results=done)
        try:
            for run in range(spec.runs):
                if run in done:
                    continue
                exp.drivers[run] = RunDriver.restore(spec, ckpt[run]) if run in ckpt else RunDriver(spec, run)
        except Exception as exc:  # noqa: BLE001 - one broken experiment must not stop the coordinator
            log.error("experiment %s cannot start: %s", eid, exc)
            store.finish(eid, status="failed", reason=f"cannot start: {exc}")
            self._publish(self.keys.events(eid), Event(experiment=eid, kind="experiment_failed", run=None,
                                                       data={"reason": str(exc)}))
            return
        if self.session is not None:
            exp.progress = self.session.declare_publisher(self.keys.progress(eid))
            # a listener keeps ``listened`` current: asking the publisher's matching status per generation costs
            # a call into Zenoh each time (declared first, so no change between the two is missed)
            exp.progress_listener = exp.progress.declare_matching_listener(
                lambda status: setattr(exp, "listened", status.matching))
            exp.listened = exp.progress.matching_status.matching
        with self._lock:
            self.experiments[eid] = exp
        restored = sum(run in ckpt for run in exp.drivers)
        log.info("experiment %s %s: %d runs stored, %d to go (%d from checkpoints)", eid,
                 "resumed" if resume else "started", len(done), len(exp.drivers), restored)
        if exp.done:
            self._close(store, exp)

    def _feed(self, store: Store) -> None:
        """Give every idle run its next request (a whole generation's pending rows). An experiment's requests
        travel together (per-row run ids) in items of up to one batch of work (``batch_target_s`` at the
        measured cost, at most ``max_batch`` rows), so that quick generations of many runs make few, full
        batches, while slow ones stay one run per item (a run then never waits for another's rows)."""
        cost = self._row_cost
        pack = self.max_batch if cost is None else max(1, min(self.max_batch, int(self.batch_target_s / cost)))
        for exp in list(self.experiments.values()):
            wave: list[tuple[int, object, int]] = []
            rows = 0
            for run, driver in list(exp.drivers.items()):
                if run in exp.waiting:
                    continue
                req = driver.request()
                if req is None:
                    self._finish_run(store, exp, run)
                    continue
                if wave and rows + len(req.genomes) > pack:   # items of at most a batch: no small leftovers
                    self._submit(exp, wave)
                    _notify(self._serve)   # idle workers start on it while the other runs are fed
                    wave, rows = [], 0
                wave.append((run, req, driver.generations))
                exp.waiting.add(run)
                rows += len(req.genomes)
            if wave:
                self._submit(exp, wave)
                _notify(self._serve)
        self._write_runs(store)

    def _submit(self, exp: _Experiment, wave: list) -> None:
        """One work item of the requests of ``wave`` [(run, EvalRequest, generation)], rows in wave order."""
        exp.requests += 1
        key = (exp.eid, exp.requests)
        segments, offset = [], 0
        for run, req, _ in wave:
            segments.append((run, offset, len(req.genomes)))
            offset += len(req.genomes)
        exp.items[key] = segments
        self.dispatcher.submit(WorkItem(
            key=key, genomes=np.concatenate([r.genomes for _, r, _ in wave]),
            starts=np.concatenate([r.starts for _, r, _ in wave]),
            indices=np.concatenate([r.indices for _, r, _ in wave]),
            runs=np.concatenate([np.full(len(r.genomes), run, dtype=np.int64) for run, r, _ in wave]),
            payload={**exp.payload, "generation": wave[0][2]}, priority=exp.seq))

    def _submit_grid(self, exp: _Experiment, run: int, driver: RunDriver) -> None:
        """The work item of a finished run's generalisation grid: its controller from every grid state, with the
        grid's steps and per-state seeds (:func:`workers.evaluate.grid_inputs`, as an in-process run has them)."""
        genomes, starts, seeds = grid_inputs(driver.task, driver.controller)
        key = (exp.eid, "grid", run)
        seeds.setflags(write=False)
        payload = {**exp.payload, "generation": driver.generations, "kind": "grid", "max_steps": driver.task.grid_steps,
                   "seeds": seeds}
        exp.pending[run] = driver
        exp.grids[key] = run
        try:
            self.dispatcher.submit(WorkItem(key=key, genomes=genomes, starts=starts,
                                            indices=np.arange(len(genomes), dtype=np.int64),
                                            runs=np.full(len(genomes), run, dtype=np.int64), payload=payload,
                                            priority=exp.seq))
        except ValueError:   # the same grid is out already: its result is delivered once, to this run
            log.info("the grid of run %d of %s is out already", run, exp.eid)

    def _deliver(self, store: Store, fin) -> None:
        eid = fin.key[0]
        exp = self.experiments.get(eid)
        refused = np.flatnonzero(np.asarray(fin.status) == STATUS_REFUSED)
        if exp is not None and refused.size:
            # a worker that cannot evaluate the spec at all (its module not allowed there, its environment other than
            # the submitter's, a setup error): every worker would refuse it again, so the experiment ends
            self._fail(store, exp, fin.reasons[refused[0]] or "a worker refused the batch")
            return
        if exp is not None and fin.key in exp.grids:
            self._deliver_grid(store, exp, exp.grids.pop(fin.key), fin)
            return
        segments = exp.items.pop(fin.key, None) if exp is not None else None
        if segments is None:
            return
        for run, offset, n in segments:
            if run in exp.drivers:
                self._deliver_run(store, exp, run, fin.fitness[offset:offset + n])

    def _deliver_run(self, store: Store, exp: _Experiment, run: int, fitness: np.ndarray) -> None:
        driver = exp.drivers[run]
        driver.deliver(fitness)
        exp.waiting.discard(run)
        exp.simulated += len(fitness)
        if driver.at_generation_boundary and not driver.finished:
            now = time.monotonic()
            if self._checkpoint_due(exp, run, now):
                self._take_checkpoint(exp, run, driver, now)
            self._progress(exp, run, driver)

    def _finish_run(self, store: Store, exp: _Experiment, run: int) -> None:
        """A run has evolved to its end: store it now, or, if its task has a grid, once the workers ran it."""
        driver = exp.drivers.pop(run)
        self._progress(exp, run, driver)
        if self.generalise and driver.has_grid:
            self._submit_grid(exp, run, driver)
        else:
            self._store_run(store, exp, driver.result())

    def _deliver_grid(self, store: Store, exp: _Experiment, run: int, fin) -> None:
        """A run's grid rows are back: its generalisation record, then the run is stored."""
        driver = exp.pending.pop(run, None)
        if driver is None:
            return
        exp.simulated += len(fin.steps)
        res = driver.result()
        res.generalisation = grid_summary(driver.task, fin.steps, fin.status)
        self._store_run(store, exp, res)

    def _store_run(self, store: Store, exp: _Experiment, res: RunResult) -> None:
        """A run's record: stored, announced and its experiment closed with the others of this pass."""
        exp.results[res.run] = res
        self._stored.append((exp, res))

    def _write_runs(self, store: Store, force: bool = False) -> None:
        """Store the runs finished since the last write in one transaction, announce them and close finished
        experiments: at once when one of them ends its experiment, else at most once a ``checkpoint_interval_s``
        (a commit waits for the disk, 10-20 ms, in which no run is fed). A finished run not yet written resumes
        from its last checkpoint after a crash, and evolves to the same result."""
        if not self._stored:
            return
        now = time.monotonic()
        if not (force or now - self._runs_written >= self.checkpoint_interval_s
                or any(exp.done for exp, _ in self._stored)):
            return
        self._runs_written = now
        stored, self._stored = self._stored, []
        store.add_runs([(exp.eid, res) for exp, res in stored])
        for exp, res in stored:
            self._publish(self.keys.events(exp.eid), Event(experiment=exp.eid, kind="run_done", run=res.run,
                                                           data=res.summary()))
        for exp in {exp.eid: exp for exp, _ in stored}.values():
            if exp.done:
                self._close(store, exp)

    def _fail(self, store: Store, exp: _Experiment, reason: str) -> None:
        """End ``exp`` as failed with ``reason`` (one line, kept in the store for ``grn list``, ``report`` and
        ``watch``): its queued and leased work is dropped, the runs it finished stay stored."""
        reason = (reason.splitlines() or [""])[0][:500]
        log.error("experiment %s failed: %s", exp.eid, reason)
        self.dispatcher.cancel(lambda key: key[0] == exp.eid)
        self._write_runs(store, force=True)
        with self._lock:
            self.experiments.pop(exp.eid, None)
        self._release(exp)
        store.finish(exp.eid, status="failed", reason=reason)
        self._publish(self.keys.events(exp.eid), Event(experiment=exp.eid, kind="experiment_failed", run=None,
                                                       data={"reason": reason}))

    def _release(self, exp: _Experiment) -> None:
        """Drop an ended experiment's checkpoints not yet written and its progress publisher."""
        self._checkpoints = {k: v for k, v in self._checkpoints.items() if k[0] != exp.eid}
        if exp.progress is not None:
            exp.progress_listener.undeclare()
            exp.progress.undeclare()
            exp.progress, exp.progress_listener = None, None

    def _close(self, store: Store, exp: _Experiment) -> None:
        self._release(exp)
        store.finish(exp.eid)
        runs = [exp.results[r] for r in sorted(exp.results)]
        self._publish(self.keys.events(exp.eid), Event(experiment=exp.eid, kind="experiment_done", run=None,
                                                       data=summary_object(exp.eid, exp.spec, runs)))
        log.info("experiment %s done", exp.eid)

    def _progress(self, exp: _Experiment, run: int, driver: RunDriver) -> None:
        """Publish a run's latest generation, if anyone subscribes to the experiment's progress (otherwise the
        message is not even built: on quick evaluations a generation ends hundreds of times a second)."""
        publisher = exp.progress
        if publisher is None or not exp.listened:
            return
        msg = Progress(experiment=exp.eid, run=run, generation=driver.generations, evaluations=driver.used,
                       best_fitness=float(driver.best), solved=driver.solved_at is not None,
                       layers=driver.search.summary())
        try:
            publisher.put(codec.encode(msg))
        except Exception:  # noqa: BLE001 - progress is best effort; results are in the store
            log.exception("publish on %s", self.keys.progress(exp.eid))

    def _publish(self, key: str, msg) -> None:
        if self.session is None:   # not on a bus (a coordinator driven by tests): nobody to tell
            return
        try:
            self.session.put(key, codec.encode(msg))
        except Exception:  # noqa: BLE001 - progress is best effort; results are in the store
            log.exception("publish on %s", key)


def warm_up_search() -> float:
    """Load (or compile) the searches' compiled kernels (ALPS parent selection, genome mutation) with a tiny run
    whose fitness is 0 everywhere, so that the first experiment's generations do not wait for them; returns the
    seconds taken."""
    t0 = time.perf_counter()
    driver = RunDriver(parse_spec({"plant": {"name": "pattern"}, "model": {"name": "imro"}, "runs": 1,
                                   "budget": {"evaluations": 60, "stop_at_success": False}}), 0)
    while (req := driver.request()) is not None:
        driver.deliver(np.zeros(len(req.genomes)))
    return time.perf_counter() - t0


def _notify(event: threading.Event) -> None:
    """Set ``event`` unless it is set (setting takes its lock and notifies its waiters each time). Its waiter
    clears it before it looks for work, so work put in before this call is seen either way."""
    if not event.is_set():
        event.set()


def describe_endpoints(opts: BusOptions) -> str:
    """``listening on A, connecting to B`` for a start-up line (what the user passed, or the loopback default)."""
    parts = [f"listening on {', '.join(opts.listen)}" if opts.listen else
             "listening nowhere" if opts.mode == "client" else "listening on loopback only"]
    if opts.connect:
        parts.append(f"connecting to {', '.join(opts.connect)}")
    if opts.config_file:
        parts.append(f"Zenoh config {opts.config_file}")
    return ", ".join(parts)


def serve(opts: BusOptions, db_path: str, lease_s: float = 30.0, max_experiments: int = MAX_EXPERIMENTS,
          max_work: int = MAX_WORK) -> None:
    """Run a coordinator until SIGTERM/SIGINT. In client mode, while nothing answers at its ``--connect``
    endpoints (a router started later), it says so once and retries."""
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    coord = Coordinator(opts, db_path, lease_s=lease_s, max_experiments=max_experiments, max_work=max_work)
    delay = 0.5
    while True:
        try:
            coord.start()
            break
        except zenoh.ZError:
            if delay == 0.5:
                print(f"coordinator: nothing answers at {', '.join(opts.connect) or 'its endpoints'} yet; retrying",
                      file=sys.stderr, flush=True)
            if stop.wait(delay):
                return
            delay = min(2 * delay, 5.0)
    print(f"coordinator: {describe_endpoints(opts)}; namespace {opts.namespace}; database {db_path}; "
          f"lease {lease_s:g} s; at most {max_experiments} experiments and {max_work:,} evaluations per spec",
          file=sys.stderr, flush=True)
    try:
        while not stop.wait(0.5):   # a timed wait: the signal handlers run promptly
            pass
    finally:
        coord.stop()
