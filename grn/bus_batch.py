"""Run a list of experiment specs on a coordinator over Zenoh and collect their summaries as they finish (used
by ``grn reproduce`` and ``grn sweep`` with ``--connect`` or ``--workers``)."""
from __future__ import annotations

import sys
import time

from coordinator.store import experiment_id
from grn.bus_commands import client_for, on_running_bus
from grn.client import ClientError
from grn.local_bus import LocalBus
from protocol.results_version import RESULTS_VERSION, RESUME_HINT, UNRECORDED, label
from protocol.spec import ExperimentSpec


def run_specs_on_bus(args, specs: list[ExperimentSpec], labels: list[str], emit, patience_s: float = 120.0) -> int:
    """Every spec submitted at once to a coordinator: the one at ``--connect`` (its workers on any host; the
    runs are stored in its database) or, with ``--workers N``, a coordinator in this process with N local
    workers over Zenoh on loopback (stored in ``--db``). ``emit(i, eid, summary, note)`` gets each experiment's
    summary (:func:`coordinator.report.summary_object`) as it finishes. With ``--resume`` an experiment the
    coordinator has finished before is taken from its store; an unfinished one is resumed there in any case.
    A coordinator that stops answering (restarting) is waited for ``patience_s``. Returns the exit code."""

    def serve(client) -> int:
        t0 = time.time()
        pending: dict[int, str] = {}
        failed = 0
        for i, spec in enumerate(specs):
            eid = experiment_id(spec)
            try:
                finished = _finished_summary(client, eid) if args.resume else None
                if finished is not None and finished.get("results_version", UNRECORDED) != RESULTS_VERSION:
                    print(f"{labels[i]}: {stored_elsewhere(eid, finished)}", file=sys.stderr)
                    failed += 1
                elif finished is not None:
                    emit(i, eid, finished, ", stored")
                else:
                    client.submit(spec, retries=20)
                    pending[i] = eid
            except ClientError as exc:
                print(f"{labels[i]}: {exc}", file=sys.stderr)
                failed += 1
        heard = time.monotonic()
        while pending:
            for i, eid in list(pending.items()):
                try:
                    finished = client.summary(eid)
                    heard = time.monotonic()
                except ClientError as exc:
                    if exc.code == "no_reply" and time.monotonic() - heard < patience_s:
                        break       # no coordinator right now (restarting? it resumes from its store): wait
                    print(f"{labels[i]}: {exc}", file=sys.stderr)
                    failed += 1
                    del pending[i]
                    continue
                if finished is not None:
                    emit(i, eid, finished, f", done at {time.time() - t0:.0f} s")
                    del pending[i]
            time.sleep(0.2)
        return 1 if failed else 0

    if on_running_bus(args):
        with client_for(args) as client:
            return serve(client)
    with LocalBus(args.workers, args.db) as bus:
        bus.wait_for_workers()
        return serve(bus.client)


def stored_elsewhere(eid: str, summary: dict) -> str:
    """The refusal of a finished experiment's summary from another results version (a --resume takes it whole)."""
    version = summary.get("results_version", UNRECORDED)     # None: several; absent: a coordinator without versions
    by = label(version) if isinstance(version, int) else "several results versions"
    return (f"{eid}: {summary.get('run_count', '?')} runs stored by {by}, this code is version {RESULTS_VERSION}; "
            f"{RESUME_HINT}")


def _finished_summary(client, eid: str) -> dict | None:
    """The coordinator's stored summary of a finished experiment, or None (running or never seen)."""
    try:
        return client.summary(eid)
    except ClientError as exc:
        if exc.code == "unknown_experiment":
            return None
        raise
