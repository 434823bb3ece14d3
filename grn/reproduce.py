"""``grn reproduce``: run thesis table rows (the specs of :mod:`grn.thesis_tables`, built in memory) and print
ours beside the thesis's, with Welch's t-test p-values computed from the summary statistics (n = 50 unless the
table says otherwise). Nothing is written but the results database and the ``--markdown`` file."""
from __future__ import annotations

import sys
import time
from collections import Counter
from pathlib import Path

from coordinator.local import run_experiments
from coordinator.report import Stat, describe, fisher_p, format_p, pooled, summarise, welch_p
from coordinator.store import ResultsVersionError, Store, StoreError, experiment_id
from grn.bus_batch import run_specs_on_bus
from grn.bus_commands import on_running_bus
from grn.thesis_tables import ROWS, Row, pole_length_siblings
from protocol.results_version import mix_message
from protocol.spec import ExperimentSpec, parse_spec, with_assignments
from protocol.spec_errors import format_errors


def table_order(table: str) -> tuple[int, ...]:
    """A thesis table number as a sort key: ``"4.11"`` -> (4, 11), after (4, 5)."""
    return tuple(int(part) for part in table.split("."))


def row_spec(row: Row, runs: int | None = None, assignments: list[str] | None = None) -> ExperimentSpec:
    """The row's spec with ``--set KEY=VALUE`` assignments, then ``--runs``.

    Raises:
        ValueError: a malformed assignment, or (pydantic.ValidationError) a value the spec refuses."""
    sets = list(assignments or []) + ([f"runs={runs}"] if runs is not None else [])
    return parse_spec(with_assignments(row.spec, sets))


def _fmt(x, d=0) -> str:
    return "-" if x is None else f"{x:.{d}f}"


def _solved_evaluations(summary: dict) -> Stat:
    """Evaluations to success over a summary's solved runs (all None when none was solved)."""
    e = summary["evaluations_to_success"]
    return Stat.from_dict(e) if e["n"] else describe([])


def compare(row: Row, summary: dict) -> dict:
    """Ours vs the thesis for one row: cells for the markdown table."""
    t = row.thesis
    n_thesis = 100 if row.table == "7.7" else 50
    cells = {"table": row.table, "row": row.label, "runs": summary["run_count"]}
    if row.metric in ("evaluations", "generalisation") and "mean" in t or row.metric == "evaluations":
        ours = _solved_evaluations(summary)
        cells["success"] = f"{100 * summary['success_rate']:.0f}% / {_fmt(t.get('success'))}%"
        cells["ours"] = f"{ours.mean_sd()} med {_fmt(ours.median)} [{_fmt(ours.best)}, {_fmt(ours.worst)}]"
        cells["thesis"] = (f"{_fmt(t.get('mean'))}({_fmt(t.get('sd'))})"
                           + (f" med {_fmt(t['median'])}" if t.get("median") is not None else "")
                           + (f" [{_fmt(t.get('best'))}, {_fmt(t.get('worst'))}]" if "best" in t else ""))
        n_b = round(n_thesis * (t.get("success") or 0) / 100)
        cells["p"] = format_p(welch_p(ours, t["mean"], t["sd"], n_b)) if t.get("mean") is not None else "-"
    if "final_mean" in t:
        ours_f = Stat.from_dict(summary["final_fitness"])
        cells["final"] = (f"{ours_f.mean_sd()} med {_fmt(ours_f.median)} / {t['final_mean']}({t['final_sd']}) "
                          f"med {t['final_median']}, "
                          f"p {format_p(welch_p(ours_f, t['final_mean'], t['final_sd'], n_thesis))}")
    if row.metric == "pi":
        from plants.pi import binary_value, correct_decimals
        f = summary["final_fitness"]
        cells["success"] = "-"
        if row.spec["plant"]["mode"] == "binary":
            cells["ours"] = (f"median {f['median']:.0f} bits = {binary_value(int(f['median'])):.10g}, "
                             f"best {f['best']:.0f} bits = {binary_value(int(f['best'])):.10g}")
            cells["thesis"] = f"median {t['median']}, best {t['best']}"
        else:
            cells["ours"] = (f"median {correct_decimals(f['median'])} decimals (error {-f['median']:.2g}), "
                             f"best {correct_decimals(f['best'])} decimals (error {-f['best']:.2g})")
            cells["thesis"] = (f"median {t['median_decimals']} decimals ({t['median']}), best {t['best_decimals']} "
                               f"in double precision ({t['best']}), 23 in extended precision")
        cells["p"] = "-"
    if row.metric == "trajectory":
        ours = Stat.from_dict(summary["best_trajectory"])
        cells["success"] = f"{100 * summary['success_rate']:.0f}% / -"
        cells["ours"] = f"{ours.mean_sd(1)} [{_fmt(ours.best)}, {_fmt(ours.worst)}]"
        cells["thesis"] = f"{t['mean']}({t['sd']}) [{t['best']}, {t['worst']}]"
        cells["p"] = format_p(welch_p(ours, t["mean"], t["sd"], n_thesis))
    if row.metric in ("generalisation", "mountain"):
        key = "generalisation" if row.metric == "generalisation" else "generalisation_percent"
        g = summary.get(key)
        if g:
            ours = Stat.from_dict(g)
            cells["gen_ours"] = f"{ours.mean_sd(1)} med {_fmt(ours.median, 1)}"
            cells["gen_thesis"] = f"{t['gen_mean']}({t['gen_sd']}) med {t['gen_median']}"
            cells["gen_p"] = format_p(welch_p(ours, t["gen_mean"], t["gen_sd"], n_thesis))
        if row.metric == "mountain":
            cells["success"] = f"{100 * summary['success_rate']:.0f}% / -"
            gl = summary.get("generalisation_length", {})
            gs = summary.get("generalisation_length_solved", {})
            cells["ours"] = f"length {_fmt(gl.get('mean'), 1)}({_fmt(gl.get('sd'), 1)}); solved runs " \
                            f"{_fmt(gs.get('mean'), 1)}({_fmt(gs.get('sd'), 1)})"
            cells["thesis"] = f"length {t['len_mean']}({t['len_sd']}); solved runs " \
                              f"{t['len_solved_mean']}({t['len_solved_sd']})"
            cells["p"] = "-"
    return cells


HEADER = ("| Table | Row | Runs | Success ours / thesis | Ours: mean(SD) median [best, worst] | Thesis | Welch p "
          "| Final fitness ours / thesis | Generalisation ours | Thesis | p |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|")


def markdown_row(c: dict) -> str:
    return (f"| {c['table']} | {c['row']} | {c['runs']} | {c.get('success', '-')} | {c.get('ours', '-')} | "
            f"{c.get('thesis', '-')} | {c.get('p', '-')} | {c.get('final', '-')} | {c.get('gen_ours', '-')} | "
            f"{c.get('gen_thesis', '-')} | "
            f"{c.get('gen_p', '-')} |")


POOLED_HEADER = ("| Table | Our 1.0 m row | Runs | Success ours / thesis's 0.5, 1.0, 2.0 m rows pooled | Fisher p "
                 "| Evaluations to success ours / pooled | Welch p | Final fitness ours / pooled | Welch p |\n"
                 "|---|---|---|---|---|---|---|---|---|")


def compare_pooled(row: Row, siblings: list[Row], summary: dict) -> str:
    """Our 1.0 m row against the thesis's three pole-length rows of its table taken as one sample of 150 runs
    (its code ran the 1.0 m pole in all three): success by Fisher's exact test, the rest by Welch's t-test."""
    n_row = 50
    solved = [round(n_row * r.thesis["success"] / 100) for r in siblings]
    n_thesis, solved_thesis = n_row * len(siblings), sum(solved)
    runs = summary["run_count"]
    solved_ours = round(summary["success_rate"] * runs)
    ours_e = _solved_evaluations(summary)
    thesis_e = pooled([Stat(r.thesis["mean"], r.thesis["sd"], None, None, None, k)
                       for r, k in zip(siblings, solved) if r.thesis.get("mean") is not None])
    ours_f = Stat.from_dict(summary["final_fitness"])
    thesis_f = pooled([Stat(r.thesis["final_mean"], r.thesis["final_sd"], None, None, None, n_row) for r in siblings])
    p_e = welch_p(ours_e, thesis_e.mean, thesis_e.sd, thesis_e.n)   # None when either side has < 2 solved runs
    return (f"| {row.table} | {row.label} | {runs} | {100 * solved_ours / max(runs, 1):.0f}% / "
            f"{100 * solved_thesis / n_thesis:.0f}% ({solved_thesis}/{n_thesis}) | "
            f"{format_p(fisher_p(solved_ours, runs, solved_thesis, n_thesis))} | "
            f"{ours_e.mean_sd()} / {thesis_e.mean_sd()} | {format_p(p_e)} | "
            f"{ours_f.mean_sd()} / {thesis_f.mean_sd()} | "
            f"{format_p(welch_p(ours_f, thesis_f.mean, thesis_f.sd, thesis_f.n))} |")


def _selection(args) -> str:
    tables = f"tables {' '.join(args.tables)}" if args.tables else "any table"
    return tables + (f" with --only {' '.join(args.only)}" if args.only else "")


def _specs(rows: list[Row], args) -> list[ExperimentSpec]:
    """Every row's spec under ``--set`` / ``--runs``.

    Raises:
        ValueError: one line per problem of the first row refused, each naming the row and the field."""
    sets = list(args.set) + ([f"runs={args.runs}"] if args.runs is not None else [])
    specs = []
    for row in rows:
        try:
            specs.append(row_spec(row, args.runs, args.set))
        except ValueError as exc:   # pydantic's ValidationError is a ValueError
            raise ValueError("\n".join(format_errors(exc, f"row {row.slug}", sets))) from None
    return specs


STORED_HINT = "run the rows again without --stored (or pass the --db holding this version's runs)"


def check_versions(store: Store, specs: list[ExperimentSpec], *, stored: bool) -> None:
    """Refuse (ResultsVersionError, the first row's line) a table that would mix results versions: with
    ``stored``, any row's runs stored by other code than this; otherwise (resuming) any row's runs or
    checkpoints, as :meth:`Store.check_resumable`. Checked for every row before anything is printed or run."""
    for spec in specs:
        eid = experiment_id(spec)
        if not stored:
            store.check_resumable(eid)
            continue
        line = mix_message(eid, Counter(store.run_versions(eid).values()), {}, STORED_HINT)
        if line is not None:
            raise ResultsVersionError(line)


def _fail(msg: str) -> int:
    print(msg, file=sys.stderr)
    return 2


def main(args) -> int:
    rows = [r for r in ROWS if (not args.tables or r.table in args.tables)
            and (not args.only or any(o in r.slug for o in args.only))]
    if not rows:
        return _fail(f"no thesis rows in {_selection(args)} (`grn reproduce --list` names them)")
    # --set applies to every selected row (a variant of the whole table); --only narrows the rows first
    try:
        specs = _specs(rows, args)
    except ValueError as exc:
        return _fail(str(exc))
    if args.list:   # in table order (3.3 before 4.5 before 4.11), the rows of a table as the thesis lists them
        for row, spec in sorted(zip(rows, specs), key=lambda rs: table_order(rs[0].table)):
            print(f"{row.table}\t{row.label}\t{row.slug}\t{experiment_id(spec)}")
        return 0
    try:   # --stored reads: it neither creates a database nor adds tables to one; --connect stores remotely
        store = Store.open_existing(args.db) if args.stored else None if on_running_bus(args) else Store(args.db)
        if store is not None and (args.stored or args.resume):
            check_versions(store, specs, stored=args.stored)
    except StoreError as exc:
        return _fail(str(exc))
    print(HEADER, flush=True)
    done: dict[int, str] = {}
    pooled_lines: dict[int, str] = {}

    def pooled_table() -> str:  # "" for tables without pole-length rows
        return "\n".join([POOLED_HEADER] + [pooled_lines[k] for k in sorted(pooled_lines)]) if pooled_lines else ""

    def write_markdown() -> None:  # table order, whatever order the rows finish in
        if args.markdown:
            text = "\n".join([HEADER] + [done[k] for k in sorted(done)]) + "\n"
            Path(args.markdown).write_text(text + (f"\n{pooled_table()}\n" if pooled_lines else ""))

    def emit(i: int, eid: str, summary: dict, took: str) -> None:
        cells = compare(rows[i], summary)
        cells["row"] = f"{rows[i].label} (`{eid}`{took})"
        done[i] = markdown_row(cells)
        print(done[i], flush=True)
        siblings = pole_length_siblings(rows[i])
        if siblings:
            pooled_lines[i] = compare_pooled(rows[i], siblings, summary)
        write_markdown()

    def print_pooled() -> None:
        if pooled_lines:
            print("\n" + pooled_table(), flush=True)

    if args.stored:
        for i, spec in enumerate(specs):
            eid = experiment_id(spec)
            try:
                runs = store.runs(eid)
            except KeyError:
                runs = []
            if not runs:
                print(f"(not stored yet: {rows[i].label})", file=sys.stderr)
                continue
            emit(i, eid, summarise(runs), "")
    elif on_running_bus(args) or args.workers:
        rc = run_specs_on_bus(args, specs, [r.label for r in rows], emit)
        print_pooled()
        return rc
    else:
        # one pool for every run of every row: a long run never idles a core while other rows wait
        t0 = time.time()
        for i, eid, runs in run_experiments(specs, store, jobs=args.jobs, resume=args.resume):
            emit(i, eid, summarise(runs), f", done at {time.time() - t0:.0f} s")
    print_pooled()
    return 0
