"""Run every run of an experiment on local processes (one run per task) and store the results.

Runs are independent pure functions of (spec, run), so the table does not depend on the number of jobs.
"""
from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable

from coordinator.experiment import RunResult, run_one
from coordinator.store import Store
from protocol.spec import ExperimentSpec


def _run(spec_json: str, run: int) -> RunResult:
    from protocol.spec import ExperimentSpec
    from workers.evaluate import evaluate, generalisation
    return run_one(ExperimentSpec.model_validate_json(spec_json), run, evaluate, generalisation)


def default_jobs() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def run_experiment(spec: ExperimentSpec, store: Store, jobs: int | None = None,
                   on_run: Callable[[RunResult], None] | None = None,
                   resume: bool = False) -> tuple[str, list[RunResult]]:
    """Run all ``spec.runs`` runs with ``jobs`` processes (0 or 1 = in this process). With ``resume``, runs
    already stored for this spec are kept and only the missing ones run (a run depends only on spec, seed and
    run index; the stored runs must come from the same code)."""
    eid = store.begin(spec, keep_runs=resume)
    jobs = default_jobs() if jobs is None else jobs
    results: list[RunResult] = [r for r in store.runs(eid) if r.run < spec.runs] if resume else []
    todo = sorted(set(range(spec.runs)) - {r.run for r in results})
    payload = spec.model_dump_json()
    if jobs <= 1:
        for r in todo:
            res = _run(payload, r)
            store.add_run(eid, res)
            results.append(res)
            if on_run:
                on_run(res)
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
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
