"""The Zenoh-facing worker: announce (liveliness token), pull a batch, evaluate it, return the result.

Stateless: a batch carries its plant and model specs, genomes and start states. Pull with leases balances
fast and slow hosts by itself; a batch that cannot be evaluated is answered with an error result (every
row -inf with the reason), never a crashed worker. SIGTERM finishes the batch in hand, then leaves.
"""
from __future__ import annotations

import hashlib
import json
import logging
import multiprocessing as mp
import os
import signal
import socket
import sys
import threading
import time
import uuid

import numpy as np
import zenoh
from pydantic import ValidationError

from plants.gymnasium_plant import GymTask
from plants.kinds import STATUS_REFUSED
from plants.registry import evaluation_seeds
from protocol import codec
from protocol.bus import BusOptions
from protocol.keys import Keys
from protocol.messages import MAX_CAPACITY, Ack, Batch, ErrorReply, NoWork, PullRequest, Result
from protocol.results_version import RESULTS_VERSION
from protocol.session import open_session
from protocol.spec import ExperimentSpec
from protocol.spec_errors import format_errors
from workers.evaluate import evaluate, grid_rows
from workers.gym_rollout import warm_up_gym
from workers.lifetime import die_with_parent
from workers.setup import setup

log = logging.getLogger("grn.worker")



class _Setups:
    """(task, model) per distinct plant/model spec, built once per worker process."""

    def __init__(self) -> None:
        self._cache: dict[str, tuple] = {}

    def get(self, plant: dict, model: dict):
        key = hashlib.sha256(json.dumps([plant, model], sort_keys=True).encode()).hexdigest()
        if key not in self._cache:
            spec = ExperimentSpec.model_validate({"plant": plant, "model": model})
            task, built = setup(spec)
            if isinstance(task, GymTask):
                task.verify()   # this host's environment is the one the submitter described
            self._cache[key] = task, built
            if len(self._cache) > 64:
                self._cache.pop(next(iter(self._cache)))
        return self._cache[key]


def evaluate_batch(batch: Batch, setups: _Setups, worker: str) -> Result:
    """Evaluate every row (a grid batch's rows with :func:`grid_rows`, for its max_steps and seeds); a bad batch
    gets -inf rows with the reason instead of an exception."""
    n = batch.genomes.shape[0]
    t0 = time.perf_counter()
    try:
        task, model = setups.get(batch.plant, batch.model)
        if batch.kind == "grid":
            ev = grid_rows(task, model, batch.genomes, batch.starts, batch.seeds, batch.max_steps)
        else:
            runs = batch.row_runs()
            seeds = np.empty(n, dtype=np.int64)
            for run in np.unique(runs):
                rows = runs == run
                seeds[rows] = evaluation_seeds(batch.seed, int(run), batch.indices[rows])
            ev = evaluate(task, model, batch.genomes, batch.starts, seeds)
        return Result(batch=batch.batch, worker=worker, results_version=RESULTS_VERSION, fitness=ev.fitness,
                      steps=ev.steps.astype(np.int64), status=ev.status.astype(np.int64), reasons=ev.reasons(),
                      compute_s=time.perf_counter() - t0)
    except ValidationError as exc:   # the batch's plant or model spec, refused here: its first problem, one line
        reason = f"batch refused: {format_errors(exc)[0]}"
        log.warning("%s %s", batch.batch, reason)
        return refused_result(batch, worker, reason)
    except Exception as exc:  # noqa: BLE001 - any failure of one batch is reported, the worker keeps serving
        reason = f"batch refused: {type(exc).__name__}: {exc}"
        log.warning("%s %s", batch.batch, reason)
        return refused_result(batch, worker, reason)


def pull_request(worker: str, capacity: int) -> PullRequest:
    """A pull for up to ``capacity`` rows from a worker of this code's results version."""
    return PullRequest(worker=worker, capacity=capacity, results_version=RESULTS_VERSION)


def refused_result(batch: Batch, worker: str, reason: str) -> Result:
    """The Result of a batch that cannot be evaluated: every row -inf, refused, with ``reason``."""
    n = batch.genomes.shape[0]
    return Result(batch=batch.batch, worker=worker, results_version=RESULTS_VERSION, fitness=np.full(n, -np.inf),
                  steps=np.zeros(n, np.int64), status=np.full(n, STATUS_REFUSED, np.int64), reasons=[reason] * n)


def warm_up() -> float:
    """Compile (or load from cache) the rollout before announcing; returns seconds taken."""
    t0 = time.perf_counter()
    task, model = setup(ExperimentSpec.model_validate({"plant": {"name": "pattern"}, "model": {"name": "imro"}}))
    g = model.random(np.random.default_rng(0), 1)
    evaluate(task, model, g, task.starts(0, 0, np.arange(1)))
    warm_up_gym(model, g[0], task.obs_spec.shape[0])
    return time.perf_counter() - t0


class Worker:
    """One single-threaded worker loop on its own Zenoh session."""

    def __init__(self, opts: BusOptions, worker_id: str | None = None, poll_s: float = 0.5,
                 timeout_s: float = 10.0, announce: bool = False) -> None:
        self.opts = opts
        self.keys = Keys(opts.namespace)
        self.id = worker_id or f"{socket.gethostname().split('.')[0].lower()}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        self.id = "".join(c if c in "abcdefghijklmnopqrstuvwxyz0123456789-_" else "-" for c in self.id.lower())[:64]
        self.poll_s = poll_s
        self.timeout_s = timeout_s
        self.stopping = threading.Event()
        self.setups = _Setups()
        self.batches_done = 0
        self._seen = False   # the coordinator's token was seen and its queryables answered since
        self.serving = False  # warmed up: a stop request now finishes the batch in hand instead of exiting
        self.announce = announce
        self._waiting_said = False
        self._refusal_said = ""
        self.refused_s = 5.0

    def run(self) -> None:
        seconds = warm_up()
        self.serving = True
        log.info("worker %s warmed up in %.2f s", self.id, seconds)
        self._run_session()

    def _run_session(self) -> None:
        """Open the session, announce this worker (its liveliness token) and serve until stopped."""
        session = self._open()
        if session is None:
            return
        with session:
            token = session.liveliness().declare_token(self.keys.worker_token(self.id))
            try:
                self._serve(session)
            finally:
                token.undeclare()

    def answer(self, batch: Batch) -> Result:
        """The Result of one batch: :func:`evaluate_batch`."""
        result = evaluate_batch(batch, self.setups, self.id)
        log.info("batch %s evaluated in %.3f s; delivering", batch.batch, result.compute_s)
        return result

    def _serve(self, session) -> None:
        """Pull a batch, answer it, and deliver the result, which is also the next pull (its reply may hold the
        next batch), until stopped; a batch in hand when stopped is answered first."""
        batch = None
        while batch is not None or not self.stopping.is_set():
            if batch is None:
                if not self._seen and not self._coordinator_visible(session):
                    continue
                batch = self._pull(session)
                if batch is None:
                    continue
            log.info("batch %s: %d rows of run %d of %s", batch.batch, batch.genomes.shape[0], batch.run,
                     batch.experiment)
            result = self.answer(batch)
            self.batches_done += 1
            batch = self._deliver(session, result)

    def _open(self):
        """Open the session, retrying with backoff: in client mode zenoh.open fails while nothing listens
        yet (a worker started before its router or coordinator). None if stopped meanwhile."""
        delay = 0.2
        while not self.stopping.is_set():
            try:
                return open_session(self.opts)
            except zenoh.ZError as exc:
                if self.announce and delay == 0.2:
                    print(f"worker: nothing answers at {', '.join(self.opts.connect)} yet; retrying",
                          file=sys.stderr, flush=True)
                log.info("no bus yet (%s); retrying in %.1f s", str(exc).split(" at /")[0], delay)
                self.stopping.wait(delay)
                delay = min(delay * 2, 5.0)
        return None

    def _coordinator_visible(self, session) -> bool:
        """A get to a queryable that is not (yet) routed waits out its whole timeout: pull only while the
        coordinator's liveliness token is seen."""
        if any(r.ok is not None for r in session.liveliness().get(self.keys.coordinator_token, timeout=1.0)):
            self._seen = True
            if self._waiting_said and self.announce:
                print("worker: coordinator found; serving", file=sys.stderr, flush=True)
            self._waiting_said = False
            return True
        if self.announce and not self._waiting_said:
            print(f"worker: waiting for a coordinator on namespace {self.opts.namespace} "
                  f"({', '.join(self.opts.connect) or 'loopback'}); retrying", file=sys.stderr, flush=True)
        self._waiting_said = True
        self.stopping.wait(self.poll_s)
        return False

    def _ask(self, session, key: str, message, timeout_s: float | None = None):
        """One query; returns the first decoded reply or None (no coordinator, timeout, error reply)."""
        replies = self._ask_all(session, key, message, timeout_s)
        return replies[0] if replies else None

    def _ask_all(self, session, key: str, message, timeout_s: float | None = None) -> list:
        """One query; its decoded replies in order (error and undecodable replies logged and left out)."""
        # no consolidation: a result's reply is two messages on one key (its Ack, then the next batch or NoWork)
        replies = list(session.get(key, payload=codec.encode(message), timeout=timeout_s or self.timeout_s,
                                   consolidation=zenoh.ConsolidationMode.NONE))
        if not replies:
            self._seen = False  # no coordinator answered: wait for its token again
        out = []
        for reply in replies:
            if reply.ok is None:
                log.warning("error reply on %s: %s", key, reply.err.payload.to_bytes()[:200])
                continue
            try:
                out.append(codec.decode(reply.ok.payload.to_bytes()))
            except codec.CodecError as exc:
                log.warning("undecodable reply on %s: %s", key, exc)
        return out

    def _pull(self, session) -> Batch | None:
        msg = self._ask(session, self.keys.work, pull_request(self.id, MAX_CAPACITY), timeout_s=2.0)
        if isinstance(msg, Batch):
            return msg
        if isinstance(msg, NoWork):
            self.stopping.wait(min(msg.retry_after_s, 1.0))
        elif isinstance(msg, ErrorReply):
            self._refused(msg)
        else:  # no coordinator (yet): do not spin
            self.stopping.wait(self.poll_s)
        return None

    def _refused(self, reply: ErrorReply) -> None:
        """A coordinator's refusal of this worker's pull, said once (on stderr too for an announced worker); a worker
        of another results version asks again after ``refused_s`` (the coordinator may be replaced), else after
        ``poll_s``."""
        text = f"worker {self.id}: refused by the coordinator ({reply.code}): {reply.message}"
        if text != self._refusal_said:
            log.error("%s", text)
            if self.announce:
                print(text, file=sys.stderr, flush=True)
            self._refusal_said = text
        self.stopping.wait(self.refused_s if reply.code == "results_version" else self.poll_s)

    def _deliver(self, session, result: Result) -> Batch | None:
        """Deliver ``result`` as the next pull too (unless stopping); returns the next batch if its reply has one.
        NoWork is waited out as after a pull."""
        for _ in range(5):  # the coordinator may be restarting: retry, the result is idempotent
            capacity = 0 if self.stopping.is_set() else MAX_CAPACITY
            replies = self._ask_all(session, self.keys.result, result.model_copy(update={"next_capacity": capacity}))
            ack = next((m for m in replies if isinstance(m, Ack)), None)
            for refusal in (m for m in replies if isinstance(m, ErrorReply)):
                self._refused(refusal)
            if ack is not None:
                if not ack.accepted:
                    log.info("result %s not accepted: %s", result.batch, ack.reason)
                nxt = next((m for m in replies if isinstance(m, (Batch, NoWork))), None)
                if isinstance(nxt, NoWork):
                    self.stopping.wait(min(nxt.retry_after_s, 1.0))
                return nxt if isinstance(nxt, Batch) else None
            if self.stopping.wait(0.5):
                return None
        return None


def serve(opts: BusOptions, worker_id: str | None = None, *, announce: bool = True,
          parent_pid: int | None = None) -> None:
    """Run one worker until SIGTERM/SIGINT (the batch in hand is finished first; during the warm-up it exits at
    once). ``parent_pid``: a child of ``serve_many`` that dies with its parent."""
    if parent_pid is not None:
        die_with_parent(parent_pid)
    w = Worker(opts, worker_id, announce=announce)
    if announce and parent_pid is None:
        print(f"worker {w.id}: {'connecting to ' + ', '.join(opts.connect) if opts.connect else 'on loopback'}; "
              f"namespace {opts.namespace}; 1 process", file=sys.stderr, flush=True)

    def stop(*_):
        w.stopping.set()
        if not w.serving:
            raise SystemExit(0)   # still compiling: nothing in hand to finish

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    w.run()


def serve_many(opts: BusOptions, jobs: int) -> None:
    """``jobs`` worker processes (one per core by default); SIGTERM is passed on to each."""
    ctx = mp.get_context("spawn")
    print(f"worker host {socket.gethostname()}: {jobs} processes, "
          f"{'connecting to ' + ', '.join(opts.connect) if opts.connect else 'on loopback'}; "
          f"namespace {opts.namespace}",
          file=sys.stderr, flush=True)
    procs = [ctx.Process(target=serve, args=(opts,), kwargs={"announce": i == 0, "parent_pid": os.getpid()},
                         daemon=False) for i in range(jobs)]
    for p in procs:
        p.start()

    def stop(*_):
        for p in procs:
            if p.is_alive():
                p.terminate()

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    for p in procs:
        p.join()
