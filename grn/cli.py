"""The ``grn`` command: run experiments, report thesis tables, replay plants, draw figures.

The commands import what they need inside their ``cmd_*`` function: the coordinator, the reports (scipy) and the
rollouts (numba) take seconds to load, which ``grn --help``, ``grn list`` and the bus clients should not pay.
"""
from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from coordinator.limits import MAX_EXPERIMENTS, MAX_WORK
from grn import bus_commands as bus
from grn.defaults import DEFAULT_DB
from grn.parser import OneLineParser
from grn.specfile import fail, spec_from_file

DESCRIPTION = ("Evolve gene-regulatory-network controllers (IMRO, FGRN, RNN) after Krohn's thesis: run experiments "
               "and thesis tables, on\nthis host or over Zenoh on many, report and compare them, replay plants, draw "
               "figures.")
DB_HELP = (f"results database, an SQLite file (default: {DEFAULT_DB}"
           + (", from GRN_DB)" if "GRN_DB" in os.environ else "; set GRN_DB to change it)"))


def cmd_run(args) -> int:
    from grn import run_command  # imports the coordinator and numba: not for `grn --help`
    spec = spec_from_file(args.spec, args.runs, args.seed, args.set)
    workers = (os.cpu_count() or 1) if args.workers is None else args.workers
    again = shlex.join(["grn", *args.argv, *([] if "--resume" in args.argv else ["--resume"])])
    return run_command.run(spec, run_command.RunOptions(
        spec_path=args.spec, db=args.db, workers=workers, jobs=args.jobs, resume=args.resume, as_json=args.json,
        resume_command=again))


def cmd_warmup(args) -> int:
    from rich.console import Console

    from grn.local_bus import warm_kernels
    seconds = warm_kernels(Console(stderr=True))
    print("rollout kernels already compiled" if seconds is None else f"rollout kernels compiled in {seconds:.0f} s",
          file=sys.stderr)
    return 0


def cmd_report(args) -> int:
    from coordinator.report import format_table, summarise, summary_object
    from coordinator.store import Store
    store = Store(args.db, create=False)
    try:
        eid = args.experiment or store.latest()
        spec, runs = store.spec(eid), store.runs(eid)
    except KeyError as exc:
        return fail(str(exc.args[0]))
    reason = store.failure(eid) if store.status_of(eid) == "failed" else None
    if args.json:
        print(json.dumps({**summary_object(eid, spec, runs, store.results_version(eid)),
                          **({"failed": reason} if reason else {})}))
    else:
        print(format_table(f"{eid}  ({spec.title})", summarise(runs)))
        if reason:
            print(f"experiment {eid} failed: {reason}")
    return 0


def cmd_sweep(args) -> int:
    from grn import sweep
    return sweep.main(lambda sets: spec_from_file(args.spec, args.runs, args.seed, args.set + sets), args)


def cmd_compare(args) -> int:
    """Two experiments side by side. Experiments of different results versions (different code) are compared
    all the same, since measuring a change of code is a use of it, after one warning line on stderr."""
    from coordinator.report import compare, format_comparison
    from coordinator.store import Store
    from protocol.results_version import versions_warning
    store = Store(args.db, create=False)
    try:
        sides = [(eid, store.spec(eid), store.runs(eid)) for eid in (args.baseline, args.variant)]
    except KeyError as exc:
        return fail(str(exc.args[0]))
    result = compare(*sides)
    result["results_versions"] = {"baseline": store.versions(args.baseline), "variant": store.versions(args.variant)}
    warning = versions_warning(args.baseline, result["results_versions"]["baseline"], args.variant,
                               result["results_versions"]["variant"])
    if warning:
        print(warning, file=sys.stderr)
    print(json.dumps(result) if args.json else format_comparison(result))
    return 0


def cmd_list(args) -> int:
    from coordinator.store import Store
    from protocol.results_version import versions_cell
    rows = Store(args.db, create=False).overview()
    if args.json:
        print(json.dumps(rows))
        return 0
    for r in rows:
        rate = f"{100 * r['solved'] / r['stored']:.0f}% solved" if r["stored"] else "-"
        print(f"{r['experiment']}\t{r['status']}\t{r['stored']}/{r['runs']} runs\t{rate}\t"
              f"{versions_cell(r['results_versions'])}\t{r['title']}"
              + (f"\t({r['reason']})" if r.get("reason") else ""))
    return 0


def cmd_genome(args) -> int:
    from coordinator.store import Store
    store = Store(args.db, create=False)
    try:
        spec, runs = store.spec(args.experiment), store.runs(args.experiment)
    except KeyError as exc:
        return fail(str(exc.args[0]))
    pick = [r for r in runs if r.run == args.run] if args.run is not None else sorted(
        runs, key=lambda r: (-r.best_fitness, r.run))[:1]
    if not pick:
        return fail(f"no run {args.run} in {args.experiment}")
    from grn.policy import genome_record  # with the seed and evaluation index grn.policy replays it by
    print(json.dumps({"experiment": args.experiment, **genome_record(spec, pick[0])}))
    return 0


def cmd_simulate(args) -> int:
    from pydantic import ValidationError

    from grn.simulate import numbers, plant_spec, replay_actions, replay_controller, task_for
    from protocol.spec_errors import format_errors
    options = dict(o.split("=", 1) for o in args.option)   # --option's type checked KEY=VALUE
    try:
        spec, start = plant_spec(args.plant, options)
        task = task_for(spec)
        if args.actions is not None:
            steps = replay_actions(task, numbers(args.actions, "--actions"), start)
        else:
            steps = replay_controller(task, args.controller, start, args.max_steps)
        for row in steps:
            print(json.dumps(row))
    except ValidationError as exc:
        return fail("; ".join(line.replace("--option: plant.", "--option ", 1)
                              for line in format_errors(exc, "--option")))
    except (ValueError, OSError) as exc:
        return fail(str(exc))
    return 0


def cmd_plot(args) -> int:
    from coordinator.store import Store, StoreError
    from grn import plots
    if Path(args.out).exists() and not Path(args.out).is_dir():
        return fail(f"--out {args.out}: is a file; --out names the directory the figures go to")
    try:
        store = Store.open_existing(args.db)
    except StoreError as exc:
        return fail(str(exc))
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


def cmd_export(args) -> int:
    from grn import export
    return export.main(args.db, args.experiment, args.curves, args.out)


def cmd_trace(args) -> int:
    from grn.trace import main as trace_main
    return trace_main(spec_from_file(args.spec, None, args.seed, args.set), args.run, args.every, args.json)


def _add_set_flag(parser) -> None:
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", type=_assignment,
                        help="change a spec value, e.g. --set model.mutation_rate=0.05 (repeatable; VALUE is read "
                             "as TOML, else as text)")


def _int_at_least(minimum: int):
    """An argparse ``type``: an integer >= ``minimum``, else a one-line error naming the option."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value
    parse.__name__ = f"integer >= {minimum}"
    return parse


COUNT, NATURAL = _int_at_least(1), _int_at_least(0)


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def _assignment(text: str) -> str:
    """``--set``'s type: ``dotted.key=VALUE``."""
    key, sep, _ = text.partition("=")
    if not sep or not all(part.strip() for part in key.split(".")):
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE with a dotted KEY such as model.mutation_rate=0.05, "
                                         f"got {text!r}")
    return text


def _key_value(text: str) -> str:
    """``--option``'s type: ``KEY=VALUE``."""
    if not text.partition("=")[0].strip() or "=" not in text:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE such as pole_length=2, got {text!r}")
    return text


class _Help(argparse.RawDescriptionHelpFormatter):
    """Keeps the examples epilogs as written; an option's help shows its default unless it states one."""

    def _get_help_string(self, action) -> str:
        text = action.help or ""
        default = action.default
        if ("default" in text or default is None or default is False or default is argparse.SUPPRESS
                or default == [] or (not action.option_strings and action.nargs not in ("?", "*"))):
            return text
        return f"{text} (default: {str(default).replace('%', '%%')})"


def _version() -> str:
    try:
        return version("grn-control")
    except PackageNotFoundError:
        return "unknown (not installed)"


EXAMPLES = {
    "grn": "grn run examples/imro-single-pole.toml --runs 5\ngrn report",
    "grn run": "grn run examples/imro-single-pole.toml --runs 5      # one worker per core on a local bus\n"
               "grn run spec.toml --workers 0 --jobs 4 --set model.mutation_rate=0.05",
    "grn warmup": "grn warmup",
    "grn trace": "grn trace examples/imro-single-pole.toml --run 3 --every 10",
    "grn report": "grn report                          # the newest stored experiment\n"
                  "grn --db results/other.sqlite report EXPERIMENT --json",
    "grn sweep": "grn sweep examples/imro-single-pole.toml --vary model.mutation_rate=0.1,0.05 --runs 20\n"
                 "grn sweep spec.toml --vary search.layer_size=25,50 --vary model.state_size=8,16 --resume",
    "grn compare": "grn compare imro-single-pole-table-6-2-1a2b3c4d imro-variant-5e6f7a8b",
    "grn list": "grn list\ngrn list --db results/other.sqlite --json",
    "grn genome": "grn genome EXPERIMENT --run 3 > controller.json",
    "grn simulate": "grn simulate single-pole --actions 10,-10,10 --option start=0,0,0.1,0\n"
                    "grn simulate single-pole --controller controller.json --max-steps 1000",
    "grn plot": "grn plot                            # the newest stored experiment, into results/figures\n"
                "grn plot EXPERIMENT --out figures",
    "grn export": "grn export > runs.csv                # the newest stored experiment\n"
                  "grn export EXPERIMENT --curves --out curves.csv",
    "grn proteins": "grn proteins show fractal seeds\ngrn proteins stats landscape --samples 10000",
    "grn proteins show": "grn proteins show fractal -0.7386,0.2633,0.9506\n"
                         "grn proteins show landscape 10,200,0,127,100,40 --png protein.png",
    "grn proteins stats": "grn proteins stats landscape --samples 10000 --json",
    "grn site": "grn site init site --router-host bus.lab.example,10.0.0.5\ngrn site issue site worker gpu1",
    "grn site init": "grn site init site --router-host bus.lab.example --router-host 10.0.0.5 --port 7447",
    "grn site issue": "grn site issue site worker gpu1      # then restart the router\n"
                      "grn site issue site client alice",
    "grn router": "grn router --site site                # tls/0.0.0.0:7447, the site's access control\n"
                  "grn router                            # tcp/127.0.0.1:7447, this host only",
    "grn coordinator": "grn coordinator --site site --db results/shared.sqlite\n"
                       "grn coordinator                     # listens on tcp/127.0.0.1:7447",
    "grn worker": "grn worker --site site --jobs 8\n"
                  "grn worker                          # one process per core, to tcp/127.0.0.1:7447",
    "grn submit": "grn submit examples/imro-single-pole.toml --runs 10\n"
                  "grn submit spec.toml --site site",
    "grn watch": "grn watch EXPERIMENT\ngrn watch EXPERIMENT --json --site site",
    "grn status": "grn status\ngrn status EXPERIMENT --site site",
    "grn reproduce": "grn reproduce --list\ngrn reproduce 6.2 --runs 10 --markdown table-6.2.md",
}
"""Each command's examples, shown at the end of its ``--help``."""


def _finish(parser: argparse.ArgumentParser) -> None:
    """Give every (sub)command the help formatter and its examples epilog."""
    parser.formatter_class = _Help
    if parser.prog in EXAMPLES:
        parser.epilog = "examples:\n" + "\n".join(f"  {line}" for line in EXAMPLES[parser.prog].splitlines())
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in set(action.choices.values()):
                _finish(child)


def _add_allow_import_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--allow-import", action="append", default=[], metavar="MOD[,MOD...]",
                        help="modules a spec's plant.id (module:Env-v0, module:Class) may import on this host, "
                             "repeatable (default: only grn.envs; env GRN_ALLOW_IMPORT adds more)")


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="grn", description=f"{DESCRIPTION}\n\nResults are stored in {DEFAULT_DB} unless --db PATH "
                      "or GRN_DB says otherwise.")
    p.add_argument("--version", action="version", version=f"grn {_version()}")
    p.add_argument("--db", default=DEFAULT_DB, metavar="PATH", help=DB_HELP)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--db", dest="db_here", default=None, metavar="PATH", help=DB_HELP)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add = sub.add_parser
    sub.add_parser = lambda *a, **k: _add(*a, parents=[common], **k)  # every command takes --db too

    r = sub.add_parser("run", help="run an experiment spec (TOML) and print its table")
    r.add_argument("spec", help="experiment spec file (TOML; see examples/)")
    r.add_argument("--runs", type=COUNT, metavar="N", help="number of runs (default: the spec's runs)")
    r.add_argument("--seed", type=NATURAL, help="seed of the experiment (default: the spec's seed)")
    _add_set_flag(r)
    r.add_argument("--workers", type=NATURAL, default=None, metavar="N",
                   help="N worker processes on a local Zenoh bus, with a coordinator in this process (default: one "
                        "per core); 0 = no bus, see --jobs")
    r.add_argument("--jobs", type=NATURAL, default=None, metavar="N",
                   help="with --workers 0 only: N local processes without the bus (0 or 1: in this process; "
                        "default: one per core)")
    r.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    r.add_argument("--resume", action="store_true",
                   help="continue an interrupted run of this spec from its stored runs and checkpoints")
    _add_allow_import_flag(r)
    r.set_defaults(func=cmd_run)

    wu = sub.add_parser("warmup", help="compile the rollout kernels into the cache (once per install; for images)")
    wu.set_defaults(func=cmd_warmup)

    tr = sub.add_parser("trace", help="one run generation by generation: each ALPS layer's size, best, mean age")
    tr.add_argument("spec", help="experiment spec file (TOML)")
    tr.add_argument("--run", type=NATURAL, default=0, help="which run of the spec (its index)")
    tr.add_argument("--seed", type=NATURAL, help="seed of the experiment (default: the spec's seed)")
    _add_set_flag(tr)
    tr.add_argument("--every", type=COUNT, default=1, metavar="K", help="print every K-th generation (and the last)")
    tr.add_argument("--json", action="store_true", help="one JSON object per line")
    tr.set_defaults(func=cmd_trace)

    rep = sub.add_parser("report", help="print a stored experiment's thesis-style table")
    rep.add_argument("experiment", nargs="?", help="experiment id, as `grn list` shows (default: the newest)")
    rep.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    rep.set_defaults(func=cmd_report)

    sw = sub.add_parser("sweep", help="one experiment per combination of spec values, each beside the first")
    sw.add_argument("spec", help="experiment spec file (TOML), the base of every combination")
    sw.add_argument("--vary", action="append", required=True, metavar="KEY=V1,V2,...",
                    help="values to try, e.g. --vary model.mutation_rate=0.1,0.05 (repeat: every combination)")
    _add_set_flag(sw)
    sw.add_argument("--runs", type=COUNT, metavar="N", help="runs per combination (default: the spec's runs)")
    sw.add_argument("--seed", type=NATURAL, help="seed of every combination (default: the spec's seed)")
    sw.add_argument("--jobs", type=NATURAL, metavar="N",
                    help="without --workers: N local processes for all runs of all combinations (default: one per "
                         "core)")
    sw.add_argument("--resume", action="store_true", help="keep the runs already stored for each combination")
    sw.add_argument("--json", action="store_true", help="one JSON list of {set, comparison}")
    sw.add_argument("--workers", type=NATURAL, default=None, metavar="N",
                    help="N worker processes on a local Zenoh bus, with a coordinator in this process (default: no "
                         "bus, see --jobs)")
    bus.add_bus_flags(sw, serves=False)  # --connect ENDPOINT: submit every combination to a running coordinator
    sw.set_defaults(func=cmd_sweep)

    cmp = sub.add_parser("compare", help="two stored experiments side by side, with significance tests")
    cmp.add_argument("baseline", help="experiment id of the baseline")
    cmp.add_argument("variant", help="experiment id compared with it")
    cmp.add_argument("--json", action="store_true", help="print the comparison as one JSON object")
    cmp.set_defaults(func=cmd_compare)

    ls = sub.add_parser("list", help="stored experiments: status, runs stored, success rate")
    ls.add_argument("--json", action="store_true", help="print the list as one JSON array")
    ls.set_defaults(func=cmd_list)

    g = sub.add_parser("genome", help="print a run's final controller as JSON (for simulate --controller)")
    g.add_argument("experiment", help="experiment id, as `grn list` shows")
    g.add_argument("--run", type=NATURAL, help="run index (default: the run with the best final fitness)")
    g.set_defaults(func=cmd_genome)

    s = sub.add_parser("simulate", help="replay a plant, one JSON line per control step")
    s.add_argument("plant", help="single-pole, double-pole, acrobot, mountain-car, pendulum, pattern-1..3")
    s.add_argument("--option", action="append", default=[], metavar="KEY=VALUE", type=_key_value,
                   help="a plant option, e.g. pole_length=2, or start=0,0,0.1,0 for the initial state (repeatable)")
    how = s.add_mutually_exclusive_group(required=True)
    how.add_argument("--actions", help="comma-separated raw actions, e.g. 10,-10,10")
    how.add_argument("--controller", metavar="GENOME_FILE", help="output of `grn genome`")
    s.add_argument("--max-steps", type=COUNT, metavar="N",
                   help="with --controller: stop after N steps (default: the plant's own limit)")
    s.set_defaults(func=cmd_simulate)

    pl = sub.add_parser("plot", help="draw an experiment's figures (PNG; default the latest stored experiment)")
    pl.add_argument("experiment", nargs="?", help="experiment id (default: the latest stored one)")
    pl.add_argument("--out", default="results/figures", help="directory for the PNG files (default %(default)s)")
    pl.set_defaults(func=cmd_plot)

    ex = sub.add_parser("export", help="stored runs as CSV for pandas / R (read-only; default the latest experiment)",
                        description="CSV of stored experiments: one row per run (outcome, evaluations, best "
                                    "fitness, generalisation numbers), or with --curves one row per change of a "
                                    "run's best-so-far fitness (the store keeps no per-generation data).")
    ex.add_argument("experiment", nargs="*", help="experiment ids (default: the latest stored one)")
    ex.add_argument("--csv", action="store_true", help="comma-separated values with a header row (the default)")
    ex.add_argument("--curves", action="store_true",
                    help="rows of (experiment, run, evaluation, best_fitness): each run's best so far at each change")
    ex.add_argument("--out", metavar="FILE", help="write here instead of stdout")
    ex.set_defaults(func=cmd_export)

    from grn import proteins_cli, site_cli
    proteins_cli.add_commands(sub)
    site_cli.add_commands(sub)

    ro = sub.add_parser("router", help="a Zenoh router (no zenohd is packaged; this is one)")
    bus.add_bus_flags(ro, serves=True, role="router")
    ro.set_defaults(func=bus.cmd_router)

    co = sub.add_parser("coordinator", help="serve experiments to workers over Zenoh")
    bus.add_bus_flags(co, serves=True, role="coordinator")
    co.add_argument("--lease", type=_positive_float, default=30.0, metavar="SECONDS",
                    help="how long a worker may hold a batch before it goes to another worker")
    co.add_argument("--max-experiments", type=COUNT, default=MAX_EXPERIMENTS, metavar="N",
                    help="experiments queued or running at once; a submit beyond is refused")
    co.add_argument("--max-work", type=COUNT, default=MAX_WORK, metavar="EVALUATIONS",
                    help="largest runs x budget.evaluations of one spec; a larger spec is refused")
    _add_allow_import_flag(co)
    co.set_defaults(func=bus.cmd_coordinator)

    wo = sub.add_parser("worker", help="evaluate batches pulled from a coordinator")
    bus.add_bus_flags(wo, serves=False, waits=False, role="worker")
    wo.add_argument("--jobs", type=COUNT, default=None, metavar="N",
                    help="N processes on this worker host, each pulling batches (default: one per core)")
    wo.add_argument("--verbose", action="store_true", help="log at INFO level on stderr")
    wo.add_argument("--quiet", action="store_true", help="no start-up or waiting lines (a worker of `grn run`)")
    _add_allow_import_flag(wo)
    wo.set_defaults(func=bus.cmd_worker)

    su = sub.add_parser("submit", help="submit a spec to a running coordinator; prints the experiment id")
    su.add_argument("spec", help="experiment spec file (TOML)")
    su.add_argument("--runs", type=COUNT, metavar="N", help="number of runs (default: the spec's runs)")
    su.add_argument("--seed", type=NATURAL, help="seed of the experiment (default: the spec's seed)")
    _add_set_flag(su)
    bus.add_bus_flags(su, serves=False)
    _add_allow_import_flag(su)
    su.set_defaults(func=bus.cmd_submit)

    wa = sub.add_parser("watch", help="follow an experiment live; ends with its table")
    wa.add_argument("experiment", help="experiment id, as `grn submit` printed it")
    wa.add_argument("--json", action="store_true", help="one JSON object per event, then the summary")
    bus.add_bus_flags(wa, serves=False)
    wa.set_defaults(func=bus.cmd_watch)

    st = sub.add_parser("status", help="experiments known to the coordinator")
    st.add_argument("experiment", nargs="?", help="experiment id (default: every experiment)")
    bus.add_bus_flags(st, serves=False)
    st.set_defaults(func=bus.cmd_status)

    rp = sub.add_parser("reproduce", help="run thesis tables and compare with the thesis's numbers")
    rp.add_argument("tables", nargs="*", help="e.g. 6.2 6.3 (default: all known)")
    rp.add_argument("--runs", type=COUNT, metavar="N",
                    help="runs per row (default: the row's, as in the thesis: 50 or 100)")
    _add_set_flag(rp)
    rp.add_argument("--jobs", type=NATURAL, metavar="N",
                    help="without --workers: N local processes for all rows (default: one per core)")
    rp.add_argument("--markdown", metavar="FILE", help="write the comparison as markdown to this file")
    rp.add_argument("--list", action="store_true",
                    help="list the rows (table, label, slug, experiment id); run nothing")
    rp.add_argument("--only", action="append", metavar="TEXT", help="rows whose slug (see --list) contains TEXT")
    rp.add_argument("--stored", action="store_true",
                    help="compare already stored results (of this code's results version), run nothing")
    rp.add_argument("--resume", action="store_true",
                    help="keep the runs already stored for a row's spec (also under another --runs: 20 runs "
                         "grow to 100 by running 80) and run only the missing ones")
    rp.add_argument("--workers", type=NATURAL, default=None, metavar="N",
                    help="N worker processes on a local Zenoh bus, with a coordinator in this process (default: no "
                         "bus, see --jobs)")
    bus.add_bus_flags(rp, serves=False)  # --connect ENDPOINT: submit the rows to a running coordinator
    rp.set_defaults(func=cmd_reproduce)
    _finish(p)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    args.argv = argv    # as typed: `grn run` repeats it with --resume after an interruption
    if getattr(args, "db_here", None):
        args.db = args.db_here
    if getattr(args, "allow_import", None):
        from plants.gymnasium_env import allow_imports
        try:
            allow_imports(m for text in args.allow_import for m in text.split(","))
        except ValueError as exc:
            return fail(str(exc))
    try:
        return args.func(args)
    except BrokenPipeError:     # `grn list | head`: the reader left; say nothing more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as exc:    # noqa: BLE001 - a refusal is one line; anything else stays a traceback
        line = _refusal(exc)
        if line is None:
            raise
        return fail(line)


_REFUSALS = (("coordinator.store", "StoreError"), ("grn.errors", "ClientError"),
             ("protocol.session", "ExposureError"))


def _refusal(exc: BaseException) -> str | None:
    """The one-line message of a refusal (an unusable results database, a coordinator that refused or did not
    answer), else None. Only a module already imported can have raised one, so none is imported here."""
    for module, name in _REFUSALS:
        cls = getattr(sys.modules.get(module), name, None)
        if isinstance(cls, type) and isinstance(exc, cls):
            return (str(exc).splitlines() or [type(exc).__name__])[0]
    return None


if __name__ == "__main__":
    sys.exit(main())
