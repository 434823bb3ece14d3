"""``grn router | coordinator | worker | submit | watch | status`` and ``grn run --workers N`` over Zenoh."""
from __future__ import annotations

import json
import logging
import os
import socket
import subprocess
import sys
import time
import uuid

from protocol.bus import DEFAULT_ENDPOINT


def add_bus_flags(p, *, serves: bool) -> None:
    """The shared --connect/--listen/--mode/--namespace/--zenoh-config flags."""
    g = p.add_argument_group("bus")
    g.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help=f"endpoint to connect to (default {DEFAULT_ENDPOINT} unless this command listens)")
    g.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help=f"endpoint to listen on (default {DEFAULT_ENDPOINT} for router and coordinator)"
                   if serves else "endpoint to listen on")
    g.add_argument("--mode", choices=("peer", "client", "router"), default=None)
    g.add_argument("--namespace", default=os.environ.get("GRN_NAMESPACE", "default"))
    g.add_argument("--zenoh-config", metavar="FILE", help="Zenoh JSON5 config (TLS, auth, access control)")


def bus_options(args, *, serves: bool, mode: str = "peer"):
    from protocol.bus import BusOptions
    connect, listen = tuple(args.connect), tuple(args.listen)
    if serves and not listen and (mode == "router" or not connect):
        listen = (DEFAULT_ENDPOINT,)   # a router always serves; a coordinator that connects listens on loopback only
    if not serves and not connect and not listen:
        connect = (DEFAULT_ENDPOINT,)
    if args.mode is None and not serves:
        # zenoh peers exchange data only over links they open to each other, never through a router: a worker
        # or client that reaches the bus through a router must be a client of it
        mode = "client"
    return BusOptions(mode=args.mode or mode, connect=connect, listen=listen, namespace=args.namespace,
                      config_file=args.zenoh_config)


def _logging(verbose: bool) -> None:
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")


def cmd_router(args) -> int:
    import signal
    import threading

    from protocol.session import open_session
    opts = bus_options(args, serves=True, mode="router")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    with open_session(opts):
        print(f"router listening on {', '.join(opts.listen)}", file=sys.stderr, flush=True)
        stop.wait()
    return 0


def cmd_coordinator(args) -> int:
    _logging(True)
    from coordinator.service import serve
    serve(bus_options(args, serves=True), args.db, lease_s=args.lease)
    return 0


def cmd_worker(args) -> int:
    _logging(args.verbose)
    from workers.service import serve, serve_many
    opts = bus_options(args, serves=False)
    jobs = args.jobs or os.cpu_count() or 1
    if jobs == 1:
        serve(opts)
    else:
        serve_many(opts, jobs)
    return 0


def _client(args):
    from grn.client import Client
    return Client(bus_options(args, serves=False))


def cmd_submit(args) -> int:
    from grn.specfile import spec_from_file
    from grn.client import ClientError
    spec = spec_from_file(args.spec, args.runs, args.seed, args.set)
    try:
        with _client(args) as c:
            print(c.submit(spec))
    except ClientError as exc:
        print(f"submit refused ({exc.code}{', field ' + exc.field if exc.field else ''}): {exc}", file=sys.stderr)
        return 2
    return 0


def cmd_status(args) -> int:
    from grn.client import ClientError
    try:
        with _client(args) as c:
            reply = c.status(args.experiment)
    except ClientError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    for e in reply.experiments:
        print(f"{e.experiment}\t{e.state}\truns {e.runs_done}/{e.runs}\tsolved {e.solved}\t"
              f"evaluations {e.evaluations}\tworkers {e.workers}\t{e.title}")
    return 0


def watch(client, eid: str, *, as_json: bool, total_runs: int | None = None) -> dict | None:
    """Follow an experiment; JSON lines or a rich live view. Returns the final summary."""
    from rich.console import Console
    from rich.live import Live
    from rich.table import Table

    from protocol.messages import Event, Progress
    console = Console(stderr=True)
    runs: dict[int, Progress] = {}
    started = time.monotonic()
    summary = None

    def view() -> Table:
        evals = sum(p.evaluations for p in runs.values())
        rate = evals / max(time.monotonic() - started, 1e-9)
        solved = sum(p.solved for p in runs.values())
        t = Table(title=f"{eid}  solved {solved}/{total_runs or '?'}  {rate:,.0f} evaluations/s")
        for col in ("run", "generation", "evaluations", "best fitness", "solved"):
            t.add_column(col, justify="right")
        for r in sorted(runs)[-20:]:
            p = runs[r]
            t.add_row(str(r), str(p.generation), str(p.evaluations), f"{p.best_fitness:g}", "yes" if p.solved else "")
        return t

    live = None if as_json or not console.is_terminal else Live(view(), console=console, refresh_per_second=4)
    if live:
        live.start()
    try:
        for msg in client.watch(eid):
            if as_json:
                print(json.dumps(msg.model_dump(mode="json")), flush=True)
            if isinstance(msg, Progress):
                runs[msg.run] = msg
            elif isinstance(msg, Event) and msg.kind == "experiment_done":
                summary = msg.data
            if live:
                live.update(view())
    finally:
        if live:
            live.stop()
    return summary


def cmd_watch(args) -> int:
    from grn.client import ClientError
    try:
        with _client(args) as c:
            summary = watch(c, args.experiment, as_json=args.json)
    except ClientError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    _print_summary(summary, args.json)
    return 0


def _print_summary(summary: dict | None, as_json: bool) -> None:
    from coordinator.report import format_table
    if summary is None:
        return
    if as_json:
        print(json.dumps(summary))
    else:
        print(format_table(f"{summary['experiment']}  ({summary['spec'].get('title', '')})", summary))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LocalBus:
    """A coordinator in this process and ``workers`` worker processes on loopback (``with LocalBus(...)``)."""

    def __init__(self, workers: int, db: str) -> None:
        from coordinator.service import Coordinator
        from protocol.bus import BusOptions
        from workers.evaluate import generalisation
        self.endpoint = f"tcp/127.0.0.1:{_free_port()}"
        self.namespace = f"run-{uuid.uuid4().hex[:8]}"
        self.coordinator = Coordinator(BusOptions(listen=(self.endpoint,), namespace=self.namespace), db,
                                       generalise=generalisation)
        self.n_workers = workers
        self.procs: list[subprocess.Popen] = []

    def __enter__(self) -> "LocalBus":
        from grn.client import Client
        from protocol.bus import BusOptions
        self.coordinator.start()
        cmd = [sys.executable, "-m", "grn.cli", "worker", "--connect", self.endpoint, "--namespace",
               self.namespace, "--jobs", "1"]
        self.procs = [subprocess.Popen(cmd, stdin=subprocess.DEVNULL) for _ in range(self.n_workers)]
        self.client = Client(BusOptions(connect=(self.endpoint,), namespace=self.namespace))
        return self

    def wait_for_workers(self, timeout_s: float = 120.0) -> None:
        """Block until every worker has announced itself (warmed up, token declared)."""
        deadline = time.monotonic() + timeout_s
        while len(self.coordinator.workers) < self.n_workers:
            if time.monotonic() > deadline:
                raise TimeoutError(f"{len(self.coordinator.workers)} of {self.n_workers} workers came up")
            time.sleep(0.05)

    def run(self, spec, *, live_view: bool = False) -> dict:
        eid = self.client.submit(spec, retries=20)
        summary = watch(self.client, eid, as_json=False, total_runs=spec.runs) if live_view else None
        while summary is None:
            summary = self.client.summary(eid)
            if summary is None:
                time.sleep(0.05)
        return summary

    def __exit__(self, *exc) -> None:
        self.client.close()
        for p in self.procs:
            p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
        self.coordinator.stop()


def evaluate_on_bus(spec, workers: int, db: str, *, live_view: bool = False) -> dict:
    """Run one experiment on a fresh :class:`LocalBus`; returns the summary."""
    with LocalBus(workers, db) as bus:
        return bus.run(spec, live_view=live_view)


def run_on_bus(spec, args) -> int:
    """``grn run --workers N``: a coordinator in this process and N worker processes on loopback."""
    summary = evaluate_on_bus(spec, args.workers, args.db, live_view=not args.json)
    _print_summary(summary, args.json)
    if not args.json:
        print(f"\nstored in {args.db}; `grn report {summary['experiment']}` prints it again")
    return 0
