"""``grn export``: stored experiments as CSV for pandas or R, one row per run or, with ``--curves``, one row per
change of a run's best-so-far fitness. Read-only: the database is opened read-only and never created.

Columns of the runs table: experiment, run, solved, evaluations_to_success, evaluations, best_fitness,
best_steps, void_evaluations, final_is_success, then ``generalisation_<key>`` for each number of the final
controller's generalisation test (score, states, mean_length) when an experiment has one. The curves table:
experiment, run, evaluation, best_fitness (the best so far from that evaluation on; the store keeps the curve at
each change, not every generation). Booleans are ``true`` / ``false``, a missing value is empty.
"""
from __future__ import annotations

import csv
import sys
from collections.abc import Iterable, Iterator
from typing import TextIO

from coordinator.experiment import RunResult
from coordinator.store import Store, StoreError

__all__ = ["RUN_COLUMNS", "CURVE_COLUMNS", "run_rows", "curve_rows", "write_csv", "main"]

RUN_COLUMNS = ("experiment", "run", "solved", "evaluations_to_success", "evaluations", "best_fitness", "best_steps",
               "void_evaluations", "final_is_success")
CURVE_COLUMNS = ("experiment", "run", "evaluation", "best_fitness")


def _generalisation_numbers(r: RunResult) -> dict:
    """The scalar results of a run's generalisation test (not its per-start-state lists)."""
    return {f"generalisation_{k}": v for k, v in (r.generalisation or {}).items() if not isinstance(v, list)}


def run_rows(experiments: Iterable[tuple[str, list[RunResult]]]) -> tuple[list[str], list[dict]]:
    """(columns, rows) of the runs table; generalisation columns in the order first met."""
    columns, rows = list(RUN_COLUMNS), []
    for eid, runs in experiments:
        for r in runs:
            extra = _generalisation_numbers(r)
            columns += [k for k in extra if k not in columns]
            rows.append({"experiment": eid, "run": r.run, "solved": r.solved,
                         "evaluations_to_success": r.evaluations_to_success, "evaluations": r.evaluations,
                         "best_fitness": r.best_fitness, "best_steps": r.best_steps,
                         "void_evaluations": r.void_evaluations, "final_is_success": r.final_is_success, **extra})
    return columns, rows


def curve_rows(experiments: Iterable[tuple[str, list[RunResult]]]) -> Iterator[dict]:
    """One row per (evaluation, best so far) point of every run's stored curve."""
    for eid, runs in experiments:
        for r in runs:
            for evaluation, best in r.curve:
                yield {"experiment": eid, "run": r.run, "evaluation": evaluation, "best_fitness": best}


def _cell(v) -> object:
    if isinstance(v, bool):
        return "true" if v else "false"
    return "" if v is None else v   # csv writes a float as repr(): it reads back exactly


def write_csv(out: TextIO, columns: Iterable[str], rows: Iterable[dict]) -> None:
    writer = csv.writer(out, lineterminator="\n")
    columns = list(columns)
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(row.get(c)) for c in columns])


def main(db: str, experiments: list[str], curves: bool, out_path: str | None) -> int:
    """Export ``experiments`` (default: the latest stored) from ``db`` to ``out_path`` (default stdout)."""
    try:
        store = Store.open_existing(db)
    except StoreError as exc:
        print(exc, file=sys.stderr)
        return 2
    try:
        data = []
        for eid in experiments or [store.latest()]:
            store.spec(eid)     # KeyError naming an experiment the database does not hold
            data.append((eid, store.runs(eid)))
    except KeyError as exc:
        print(exc.args[0], file=sys.stderr)
        return 2
    finally:
        store.close()
    columns, rows = (CURVE_COLUMNS, curve_rows(data)) if curves else run_rows(data)
    if out_path is None:
        write_csv(sys.stdout, columns, rows)
        return 0
    try:
        with open(out_path, "w", newline="", encoding="utf-8") as fh:
            write_csv(fh, columns, rows)
    except OSError as exc:
        print(f"cannot write {out_path}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    return 0
