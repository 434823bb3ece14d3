"""Run every run of an experiment on local processes (one run per task) and store the results.

Runs are independent pure functions of (spec, run), so the table does not depend on the number of jobs.
"""
from __future__ import annotations

import os
import signal
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager

from coordinator.experiment import RunResult, run_one
from coordinator.store import Store, experiment_id
from protocol.spec import ExperimentSpec
from workers.evaluate import evaluate, generalisation
from workers.lifetime import die_with_parent


def _run(spec_json: str, run: int) -> RunResult:
    return run_one(ExperimentSpec.model_validate_json(spec_json), run, evaluate, generalisation)


def _child_start(parent: int) -> None:
    """A pool process leaves SIGINT to its parent (which stops the pool) and dies with it: SIGTERM, which the
    kernel sends when the parent dies, gets its default action back (a forked child inherits the parent's
    handler, which turns SIGTERM into a clean interrupt of the parent's own loop)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    die_with_parent(parent)


@contextmanager
def _pool(jobs: int) -> Iterator[ProcessPoolExecutor]:
    """A process pool whose processes are terminated at once when the block ends by an exception (an interrupt:
    a run in hand may take minutes, and its result would be lost anyway)."""
    pool = ProcessPoolExecutor(max_workers=jobs, initializer=_child_start, initargs=(os.getpid(),))
    try:
        yield pool
    except BaseException:
        procs = list((pool._processes or {}).values())  # the executor has no public way to stop running tasks
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            proc.terminate()
        for proc in procs:
            proc.join(timeout=3)
        raise
    pool.shutdown(wait=True)


def default_jobs() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _begin(spec: ExperimentSpec, store: Store, resume: bool) -> tuple[str, list[RunResult], list[int]]:
    """Register ``spec``: its id, the runs kept (when resuming) and the run indices still to run. A resume is
    refused (ResultsVersionError) when another results version stored runs of this experiment."""
    if resume:
        store.check_resumable(experiment_id(spec))
    eid = store.begin(spec, keep_runs=resume)
    kept = [r for r in store.runs(eid) if r.run < spec.runs] if resume else []
    if resume:      # runs of the same spec stored with another run count (e.g. 20 runs grown to 100)
        have = {r.run for r in kept}
        for r in store.runs_of_same_spec(spec):
            if r.run not in have:
                store.add_run(eid, r)
                kept.append(r)
        kept.sort(key=lambda r: r.run)
    return eid, kept, sorted(set(range(spec.runs)) - {r.run for r in kept})


def run_experiment(spec: ExperimentSpec, store: Store, jobs: int | None = None,
                   on_run: Callable[[RunResult], None] | None = None,
                   resume: bool = False) -> tuple[str, list[RunResult]]:
    """Run all ``spec.runs`` runs with ``jobs`` processes (0 or 1 = in this process). With ``resume``, runs
    already stored for this spec are kept and only the missing ones run (a run depends only on spec, seed and
    run index; stored runs of another results version refuse the resume)."""
    eid, results, todo = _begin(spec, store, resume)
    jobs = default_jobs() if jobs is None else jobs
    payload = spec.model_dump_json()
    if jobs <= 1:
        for r in todo:
            res = _run(payload, r)
            store.add_run(eid, res)
            results.append(res)
            if on_run:
                on_run(res)
    else:
        with _pool(jobs) as pool:
            futures = [pool.submit(_run, payload, r) for r in todo]
            for fut in as_completed(futures):
                res = fut.result()
                store.add_run(eid, res)
                results.append(res)
                if on_run:
                    on_run(res)
    store.finish(eid)
    results.sort(key=lambda r: r.run)
    return eid, results


def run_experiments(specs: list[ExperimentSpec], store: Store, jobs: int | None = None, resume: bool = False):
    """Run several experiments through one pool of ``jobs`` processes, so that a long run of one experiment
    never leaves a core idle while another experiment has runs waiting. Yields ``(i, eid, results)`` for
    ``specs[i]`` as each experiment completes (in completion order); results are those of run_experiment.
    With ``resume``, every experiment is checked first: one with runs of another results version refuses the
    whole call (ResultsVersionError) before any run starts."""
    jobs = default_jobs() if jobs is None else jobs
    if resume:
        for spec in specs:
            store.check_resumable(experiment_id(spec))
    if jobs <= 1:
        for i, spec in enumerate(specs):
            yield (i, *run_experiment(spec, store, jobs=1, resume=resume))
        return
    if not specs:
        return
    eids, results, left = (list(x) for x in zip(*(_begin(spec, store, resume) for spec in specs)))
    for i in range(len(specs)):
        if not left[i]:
            store.finish(eids[i])
            yield i, eids[i], sorted(results[i], key=lambda r: r.run)
    with _pool(jobs) as pool:
        futures = {pool.submit(_run, spec.model_dump_json(), r): i
                   for i, spec in enumerate(specs) for r in left[i]}
        remaining = [len(x) for x in left]
        for fut in as_completed(futures):
            i = futures[fut]
            res = fut.result()
            store.add_run(eids[i], res)
            results[i].append(res)
            remaining[i] -= 1
            if remaining[i] == 0:
                store.finish(eids[i])
                yield i, eids[i], sorted(results[i], key=lambda r: r.run)
