"""``grn run``: one experiment on a private local bus (a coordinator here, N worker processes over Zenoh on
loopback) or, with ``--workers 0``, on local processes without a bus; stored in the results database.

SIGINT and SIGTERM stop it cleanly: every child process ends within a few seconds, the experiment is recorded as
``interrupted`` (its stored runs and per-generation checkpoints kept), one line says how to go on, and the exit
code is 130 (SIGINT) or 143 (SIGTERM). ``--resume`` continues from the stored runs and checkpoints; runs are
pure functions of (spec, run), so the result equals that of an uninterrupted run.
"""
from __future__ import annotations

import json
import shlex
import signal
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from coordinator.local import run_experiment
from coordinator.report import format_table, summary_object
from coordinator.store import Store, experiment_id
from grn.defaults import DEFAULT_DB
from grn.local_bus import evaluate_on_bus
from protocol.spec import ExperimentSpec


class Interrupted(Exception):
    """SIGINT or SIGTERM arrived; ``code`` is the conventional exit status (128 + signal number)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.code = 128 + signum


@contextmanager
def signals_as_interrupted() -> Iterator[None]:
    """Within the block, the first SIGINT or SIGTERM raises :class:`Interrupted` in the main thread; later ones are
    ignored, so that the clean-up they started is not itself cut short."""
    def handler(signum, _frame):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise Interrupted(signum)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


@dataclass(frozen=True)
class RunOptions:
    spec_path: str
    db: str
    workers: int              # worker processes on a local bus; 0 = local processes without a bus
    jobs: int | None          # with workers == 0: local processes (None: one per core)
    resume: bool = False
    as_json: bool = False
    resume_command: str = ""  # what to type to continue after an interruption


def run(spec: ExperimentSpec, opts: RunOptions) -> int:
    """Run ``spec`` to its end, print its table (or JSON summary); returns the exit code."""
    console = Console(stderr=True)
    try:
        with signals_as_interrupted():
            if opts.workers > 0:
                summary = evaluate_on_bus(spec, opts.workers, opts.db, resume=opts.resume, view=not opts.as_json,
                                          live=console.is_terminal)
            else:
                summary = _run_in_process(spec, opts, console)
    except Interrupted as exc:
        return _interrupted(spec, opts, exc.code)
    if opts.as_json:
        print(json.dumps(summary))
    else:
        print(format_table(f"{summary['experiment']}  ({spec.title or opts.spec_path})", summary))
        db = "" if opts.db == DEFAULT_DB else f" --db {shlex.quote(str(opts.db))}"
        print(f"\nstored in {opts.db}; `grn report {summary['experiment']}{db}` prints it again")
    return 0


def _run_in_process(spec: ExperimentSpec, opts: RunOptions, console: Console) -> dict:
    store = Store(opts.db)
    solved = 0
    plain = not console.is_terminal and not opts.as_json
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total} runs"),
                  TextColumn("{task.fields[solved]} solved"), TimeElapsedColumn(), console=console,
                  disable=opts.as_json or not console.is_terminal) as progress:
        bar = progress.add_task(spec.title or opts.spec_path, total=spec.runs, solved=0)

        def on_run(res) -> None:
            nonlocal solved
            solved += int(res.solved)
            progress.update(bar, advance=1, solved=solved)
            if plain:
                print(f"run {res.run} done: solved={res.solved} evaluations={res.evaluations} "
                      f"best={res.best_fitness:g}", file=sys.stderr, flush=True)

        eid, runs = run_experiment(spec, store, jobs=opts.jobs, on_run=on_run, resume=opts.resume)
    return summary_object(eid, spec, runs)


def _interrupted(spec: ExperimentSpec, opts: RunOptions, code: int) -> int:
    """Record the experiment as interrupted and say how to continue."""
    eid = experiment_id(spec)
    store = Store(opts.db)
    try:
        if store.status_of(eid) == "running":
            store.set_status(eid, "interrupted")
        stored = len(store.runs(eid))
    finally:
        store.close()
    again = opts.resume_command or f"grn run {opts.spec_path} --resume"
    print(f"interrupted: {stored}/{spec.runs} runs stored; `{again}` continues",
          file=sys.stderr, flush=True)
    return code
