"""The ``grn`` command: run experiments, report thesis tables, replay plants, draw figures."""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from grn import bus_commands as bus
from grn.specfile import fail, spec_from_file

DEFAULT_DB = os.environ.get("GRN_DB", "results/grn.sqlite")


def cmd_run(args) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from coordinator.local import run_experiment
    from coordinator.report import format_table, summarise
    from coordinator.store import Store
    from coordinator.report import summary_object

    spec = spec_from_file(args.spec, args.runs, args.seed, args.set)
    workers = (os.cpu_count() or 1) if args.workers is None else args.workers
    if workers > 0:
        from grn.bus_commands import run_on_bus
        args.workers = workers
        return run_on_bus(spec, args)
    store = Store(args.db)
    console = Console(stderr=True)
    solved = 0
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total} runs"),
                  TextColumn("{task.fields[solved]} solved"), TimeElapsedColumn(), console=console,
                  disable=args.json or not console.is_terminal) as progress:
        bar = progress.add_task(spec.title or args.spec, total=spec.runs, solved=0)

        def on_run(res) -> None:
            nonlocal solved
            solved += int(res.solved)
            progress.update(bar, advance=1, solved=solved)
            if not console.is_terminal and not args.json:
                print(f"run {res.run}: solved={res.solved} evaluations={res.evaluations} "
                      f"best={res.best_fitness:g}", file=sys.stderr)

        eid, runs = run_experiment(spec, store, jobs=args.jobs, on_run=on_run)
    if args.json:
        print(json.dumps(summary_object(eid, spec, runs)))
    else:
        print(format_table(f"{eid}  ({spec.title or args.spec})", summarise(runs)))
        print(f"\nstored in {args.db}; `grn report {eid}` prints it again")
    return 0


def cmd_report(args) -> int:
    from coordinator.report import format_table, summarise
    from coordinator.store import Store
    from coordinator.report import summary_object
    store = Store(args.db)
    try:
        eid = args.experiment or store.latest()
        spec, runs = store.spec(eid), store.runs(eid)
    except KeyError as exc:
        return fail(str(exc.args[0]))
    if args.json:
        print(json.dumps(summary_object(eid, spec, runs)))
    else:
        print(format_table(f"{eid}  ({spec.title})", summarise(runs)))
    return 0


def cmd_sweep(args) -> int:
    from grn import sweep
    return sweep.main(lambda sets: spec_from_file(args.spec, args.runs, args.seed, args.set + sets), args)


def cmd_compare(args) -> int:
    from coordinator.report import compare, format_comparison
    from coordinator.store import Store
    store = Store(args.db)
    try:
        sides = [(eid, store.spec(eid), store.runs(eid)) for eid in (args.baseline, args.variant)]
    except KeyError as exc:
        return fail(str(exc.args[0]))
    result = compare(*sides)
    print(json.dumps(result) if args.json else format_comparison(result))
    return 0


def cmd_list(args) -> int:
    from coordinator.store import Store
    rows = Store(args.db).overview()
    if args.json:
        print(json.dumps(rows))
        return 0
    for r in rows:
        rate = f"{100 * r['solved'] / r['stored']:.0f}% solved" if r["stored"] else "-"
        print(f"{r['experiment']}\t{r['status']}\t{r['stored']}/{r['runs']} runs\t{rate}\t{r['title']}")
    return 0


def cmd_genome(args) -> int:
    from coordinator.store import Store
    store = Store(args.db)
    try:
        spec, runs = store.spec(args.experiment), store.runs(args.experiment)
    except KeyError as exc:
        return fail(str(exc.args[0]))
    pick = [r for r in runs if r.run == args.run] if args.run is not None else sorted(
        runs, key=lambda r: (-r.best_fitness, r.run))[:1]
    if not pick:
        return fail(f"no run {args.run} in {args.experiment}")
    r = pick[0]
    print(json.dumps({"experiment": args.experiment, "run": r.run, "model": spec.model.model_dump(mode="json"),
                      "plant": spec.plant.model_dump(mode="json"), "genome": r.final_genome}))
    return 0


def cmd_simulate(args) -> int:
    import numpy as np

    from grn.simulate import plant_spec, replay_actions, replay_controller, task_for
    from pydantic import ValidationError
    try:
        options = dict(o.split("=", 1) for o in args.option)
    except ValueError:
        return fail("--option takes KEY=VALUE")
    try:
        spec, start = plant_spec(args.plant, options)
        task = task_for(spec)
        if args.actions is not None:
            actions = [float(a) for a in args.actions.split(",") if a.strip()]
            steps = replay_actions(task, actions, start)
        else:
            steps = replay_controller(task, args.controller, start, args.max_steps)
        for row in steps:
            print(json.dumps(row))
    except ValidationError as exc:
        return fail(f"invalid plant options:\n{exc}")
    except (ValueError, OSError, KeyError) as exc:
        return fail(str(exc))
    del np
    return 0


def cmd_plot(args) -> int:
    from coordinator.store import Store
    from grn import plots
    store = Store(args.db)
    try:
        eid = args.experiment or store.latest()
        files = plots.plot_experiment(store, eid, Path(args.out))
    except KeyError as exc:
        return fail(str(exc.args[0]))
    except ImportError:
        return fail("plotting needs matplotlib: pip install 'grn-control[plot]'")
    for f in files:
        print(f)
    return 0


def cmd_reproduce(args) -> int:
    from grn.reproduce import main as reproduce_main
    return reproduce_main(args)


def cmd_trace(args) -> int:
    from grn.trace import main as trace_main
    if args.every < 1:
        return fail("--every must be at least 1")
    return trace_main(spec_from_file(args.spec, None, args.seed, args.set), args.run, args.every, args.json)


def _add_set_flag(parser) -> None:
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="change a spec value, e.g. --set model.mutation_rate=0.05 (repeatable)")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="grn", description=__doc__)
    p.add_argument("--db", default=DEFAULT_DB, help=f"results database (default {DEFAULT_DB}, env GRN_DB)")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--db", dest="db_here", default=None, help="results database (overrides the global --db)")
    sub = p.add_subparsers(dest="command", required=True)
    _add = sub.add_parser
    sub.add_parser = lambda *a, **k: _add(*a, parents=[common], **k)  # every command takes --db too

    r = sub.add_parser("run", help="run an experiment spec (TOML) and print its table")
    r.add_argument("spec")
    r.add_argument("--runs", type=int)
    r.add_argument("--seed", type=int)
    _add_set_flag(r)
    r.add_argument("--workers", type=int, default=None,
                   help="worker processes over Zenoh on loopback (default: one per core; 0 = in this process)")
    r.add_argument("--jobs", type=int, default=None, help="with --workers 0: local processes (default: one per core)")
    r.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    r.set_defaults(func=cmd_run)

    tr = sub.add_parser("trace", help="one run generation by generation: each ALPS layer's size, best, mean age")
    tr.add_argument("spec")
    tr.add_argument("--run", type=int, default=0)
    tr.add_argument("--seed", type=int)
    _add_set_flag(tr)
    tr.add_argument("--every", type=int, default=1, help="print every K-th generation (and the last)")
    tr.add_argument("--json", action="store_true", help="one JSON object per line")
    tr.set_defaults(func=cmd_trace)

    rep = sub.add_parser("report", help="print a stored experiment's thesis-style table")
    rep.add_argument("experiment", nargs="?")
    rep.add_argument("--json", action="store_true")
    rep.set_defaults(func=cmd_report)

    sw = sub.add_parser("sweep", help="one experiment per combination of spec values, each beside the first")
    sw.add_argument("spec")
    sw.add_argument("--vary", action="append", required=True, metavar="KEY=V1,V2,...",
                    help="values to try, e.g. --vary model.mutation_rate=0.1,0.05 (repeat: every combination)")
    _add_set_flag(sw)
    sw.add_argument("--runs", type=int)
    sw.add_argument("--seed", type=int)
    sw.add_argument("--jobs", type=int, help="local processes for all runs of all combinations (default: per core)")
    sw.add_argument("--resume", action="store_true", help="keep the runs already stored for each combination")
    sw.add_argument("--json", action="store_true", help="one JSON list of {set, comparison}")
    sw.add_argument("--workers", type=int, default=None,
                    help="run on a coordinator in this process with N local workers over Zenoh")
    bus.add_bus_flags(sw, serves=False)  # --connect ENDPOINT: submit every combination to a running coordinator
    sw.set_defaults(func=cmd_sweep)

    cmp = sub.add_parser("compare", help="two stored experiments side by side, with significance tests")
    cmp.add_argument("baseline")
    cmp.add_argument("variant")
    cmp.add_argument("--json", action="store_true")
    cmp.set_defaults(func=cmd_compare)

    ls = sub.add_parser("list", help="stored experiments: status, runs stored, success rate")
    ls.add_argument("--json", action="store_true")
    ls.set_defaults(func=cmd_list)

    g = sub.add_parser("genome", help="print a run's final controller as JSON (for simulate --controller)")
    g.add_argument("experiment")
    g.add_argument("--run", type=int)
    g.set_defaults(func=cmd_genome)

    s = sub.add_parser("simulate", help="replay a plant, one JSON line per control step")
    s.add_argument("plant", help="single-pole, double-pole, acrobot, mountain-car, pattern-1..3")
    s.add_argument("--option", action="append", default=[], metavar="KEY=VALUE")
    how = s.add_mutually_exclusive_group(required=True)
    how.add_argument("--actions", help="comma-separated raw actions, e.g. 10,-10,10")
    how.add_argument("--controller", metavar="GENOME_FILE", help="output of `grn genome`")
    s.add_argument("--max-steps", type=int)
    s.set_defaults(func=cmd_simulate)

    pl = sub.add_parser("plot", help="draw an experiment's figures (PNG)")
    pl.add_argument("experiment", nargs="?")
    pl.add_argument("--out", default="results/figures")
    pl.set_defaults(func=cmd_plot)

    from grn import proteins_cli
    proteins_cli.add_commands(sub)

    ro = sub.add_parser("router", help="a Zenoh router (no zenohd is packaged; this is one)")
    bus.add_bus_flags(ro, serves=True)
    ro.set_defaults(func=bus.cmd_router)

    co = sub.add_parser("coordinator", help="serve experiments to workers over Zenoh")
    bus.add_bus_flags(co, serves=True)
    co.add_argument("--lease", type=float, default=30.0, help="seconds a worker may hold a batch")
    co.set_defaults(func=bus.cmd_coordinator)

    wo = sub.add_parser("worker", help="evaluate batches pulled from a coordinator")
    bus.add_bus_flags(wo, serves=False)
    wo.add_argument("--jobs", type=int, default=None, help="worker processes (default: one per core)")
    wo.add_argument("--verbose", action="store_true")
    wo.set_defaults(func=bus.cmd_worker)

    su = sub.add_parser("submit", help="submit a spec to a running coordinator; prints the experiment id")
    su.add_argument("spec")
    su.add_argument("--runs", type=int)
    su.add_argument("--seed", type=int)
    _add_set_flag(su)
    bus.add_bus_flags(su, serves=False)
    su.set_defaults(func=bus.cmd_submit)

    wa = sub.add_parser("watch", help="follow an experiment live; ends with its table")
    wa.add_argument("experiment")
    wa.add_argument("--json", action="store_true", help="one JSON object per event, then the summary")
    bus.add_bus_flags(wa, serves=False)
    wa.set_defaults(func=bus.cmd_watch)

    st = sub.add_parser("status", help="experiments known to the coordinator")
    st.add_argument("experiment", nargs="?")
    bus.add_bus_flags(st, serves=False)
    st.set_defaults(func=bus.cmd_status)

    rp = sub.add_parser("reproduce", help="run thesis tables and compare with the thesis's numbers")
    rp.add_argument("tables", nargs="*", help="e.g. 6.2 6.3 (default: all known)")
    rp.add_argument("--runs", type=int)
    _add_set_flag(rp)
    rp.add_argument("--jobs", type=int)
    rp.add_argument("--markdown", help="write the comparison as markdown to this file")
    rp.add_argument("--list", action="store_true")
    rp.add_argument("--only", action="append", metavar="TEXT", help="rows whose spec file name contains TEXT")
    rp.add_argument("--stored", action="store_true", help="compare already stored results, run nothing")
    rp.add_argument("--resume", action="store_true",
                    help="keep the runs already stored for a row's spec (also under another --runs: 20 runs "
                         "grow to 100 by running 80) and run only the missing ones")
    rp.add_argument("--workers", type=int, default=None,
                    help="run the rows on a coordinator in this process with N local workers over Zenoh")
    bus.add_bus_flags(rp, serves=False)  # --connect ENDPOINT: submit the rows to a running coordinator
    rp.set_defaults(func=cmd_reproduce)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "db_here", None):
        args.db = args.db_here
    try:
        return args.func(args)
    except BrokenPipeError:     # `grn list | head`: the reader left; say nothing more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
