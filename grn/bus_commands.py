"""``grn router | coordinator | worker | submit | watch | status``: the commands that talk over Zenoh.

The coordinator, worker and report modules load numba and scipy (seconds): they are imported inside the
commands that need them, so that ``grn --help`` and the client commands start at once.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import re
import signal
import sys
import threading

import zenoh
from rich.console import Console

from grn import site
from grn.client import Client, ClientError
from grn.errors import without_source_location
from grn.live_view import follow
from grn.specfile import spec_from_file
from protocol.bus import DEFAULT_ENDPOINT, BusOptions
from protocol.keys import NAMESPACE_MAX_LENGTH, check_id
from protocol.session import ExposureError, check_exposure, open_session, zenoh_config

DEFAULT_TIMEOUT_S = 30.0


def add_bus_flags(p: argparse.ArgumentParser, *, serves: bool, waits: bool = True, role: str = "client") -> None:
    """The shared bus flags. ``serves``: the command listens by default (router, coordinator); ``waits``: it
    waits ``--timeout`` seconds for a coordinator; ``role``: its files in a ``--site`` directory."""
    g = p.add_argument_group("bus (every process listens only where told: loopback unless --listen)")
    g.add_argument("--site", metavar="DIR",
                   help=f"a site from `grn site init`: mutual TLS and access control with the {role} role's "
                        "certificate and Zenoh config (default connect: the site's router)")
    g.add_argument("--role", choices=site.ROLES, default=role,
                   help="with --site: whose certificate and rights to use (default: %(default)s)")
    g.add_argument("--site-name", metavar="NAME", default=None,
                   help="with --site: a certificate issued by `grn site issue DIR ROLE NAME` (default: the role's "
                        "own, common name ROLE)")
    g.add_argument("--insecure", action="store_true",
                   help="accept listening beyond loopback without TLS and authentication (anyone who reaches the "
                        "port joins the bus)")
    g.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", type=_endpoint,
                   help=f"Zenoh endpoint to connect to, repeatable (default: {DEFAULT_ENDPOINT}"
                        f"{', unless this command listens' if serves else ''})")
    g.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", type=_endpoint,
                   help=(f"endpoint to listen on, repeatable, e.g. tcp/0.0.0.0:7447 for other hosts (default: "
                         f"{DEFAULT_ENDPOINT}, or a free loopback port when --connect is given)") if serves else
                   "endpoint to listen on (default: none)")
    g.add_argument("--mode", choices=("peer", "client", "router"), default=None,
                   help="Zenoh session mode (default: router for `grn router`, peer for the coordinator, client "
                        "for the others)")
    g.add_argument("--namespace", default=os.environ.get("GRN_NAMESPACE", "default"), type=_namespace,
                   help="key namespace: coordinators and workers meet only within one (default: %(default)s, "
                        "env GRN_NAMESPACE)")
    g.add_argument("--zenoh-config", metavar="FILE", type=_readable_file,
                   help="Zenoh JSON5 config file for TLS, user/password, access control (default: none)")
    if waits and not serves:
        g.add_argument("--timeout", type=_seconds, default=DEFAULT_TIMEOUT_S, metavar="SECONDS",
                       help="wait this long for a coordinator to answer (default: %(default)g)")


# a Zenoh locator: protocol/address, optionally ?metadata and #configuration (e.g. tcp/10.0.0.1:7447, tls/host:7447)
_ENDPOINT = re.compile(r"^[a-z][a-z0-9+-]*/[^\s/?#][^\s]*$")


def _endpoint(text: str) -> str:
    """``--connect`` / ``--listen``'s type: a Zenoh endpoint, else a one-line usage error."""
    if not _ENDPOINT.match(text):
        raise argparse.ArgumentTypeError(f"{text!r} is not a Zenoh endpoint (expected PROTOCOL/ADDRESS, "
                                         f"e.g. {DEFAULT_ENDPOINT})")
    return text


def _readable_file(text: str) -> str:
    """``--zenoh-config``'s type: a file that exists and can be read."""
    if not os.path.isfile(text) or not os.access(text, os.R_OK):
        raise argparse.ArgumentTypeError(f"{text}: no such readable file")
    return text


def _seconds(text: str) -> float:
    """``--timeout``'s type: seconds >= 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def _namespace(text: str) -> str:
    """``--namespace``'s type: a key-safe name, else a one-line usage error."""
    try:
        return check_id(text, "namespace", NAMESPACE_MAX_LENGTH)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def bus_options(args: argparse.Namespace, *, serves: bool, mode: str = "peer") -> BusOptions:
    """The command's :class:`BusOptions` from its flags (with ``--site``: its role's config and TLS files, the
    site's router as the default endpoint, client mode for everything but the router). Refuses, in one line
    (:class:`ExposureError`), a session that would listen beyond loopback without TLS and authentication."""
    site_dir, role = getattr(args, "site", None), getattr(args, "role", "client")
    if site_dir:
        return _site_options(args, site_dir, role)
    connect, listen = tuple(args.connect), tuple(args.listen)
    if serves and not listen and (mode == "router" or not connect):
        listen = (DEFAULT_ENDPOINT,)   # a router always serves; a coordinator that connects listens on loopback only
    if not serves and not connect and not listen:
        connect = (DEFAULT_ENDPOINT,)
    if args.mode is None and not serves:
        # zenoh peers exchange data only over links they open to each other, never through a router: a worker
        # or client that reaches the bus through a router must be a client of it
        mode = "client"
    return _checked(BusOptions(mode=args.mode or mode, connect=connect, listen=listen, namespace=args.namespace,
                               config_file=args.zenoh_config, insecure=getattr(args, "insecure", False)))


def _site_options(args: argparse.Namespace, site_dir: str, role: str) -> BusOptions:
    """A site's session: the router listens on the site's TLS port; every other role connects to it as a Zenoh
    client (the router enforces every role's rights) and listens nowhere."""
    if args.zenoh_config:
        raise ExposureError("--site and --zenoh-config both give the Zenoh config: pass one")
    name = getattr(args, "site_name", None)
    try:   # not a site, or a role or name this site has no files for: one line
        config_file = str(site.role_config(site_dir, role, name))
        where = site.load_site(site_dir)
    except ValueError as exc:
        print(f"--site: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    router = role == "router"
    connect = tuple(args.connect) or (() if router else (where.endpoint,))
    listen = tuple(args.listen) or ((f"tls/0.0.0.0:{where.port}",) if router else ())
    return _checked(BusOptions(mode=args.mode or ("router" if router else "client"), connect=connect, listen=listen,
                               namespace=args.namespace, config_file=config_file,
                               insecure=getattr(args, "insecure", False),
                               extra=site.tls_paths(site_dir, role, name)))


def _checked(opts: BusOptions) -> BusOptions:
    check_exposure(zenoh_config(opts), opts.insecure)   # refused here, in one line, before any process starts
    return opts


def _logging(verbose: bool) -> None:
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")


def _wait_for_signal() -> None:
    """Block until SIGINT or SIGTERM."""
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    while not stop.wait(0.5):   # a timed wait: the signal handlers run promptly
        pass


def cmd_router(args: argparse.Namespace) -> int:
    opts = bus_options(args, serves=True, mode="router")
    try:
        session = open_session(opts)
    except zenoh.ZError as exc:   # the port is taken, a certificate file is missing ...: one line
        print(f"router: cannot start: {without_source_location(str(exc))}", file=sys.stderr)
        return 2
    with session:
        print(f"router: listening on {', '.join(opts.listen)}"
              f"{'; connecting to ' + ', '.join(opts.connect) if opts.connect else ''}", file=sys.stderr, flush=True)
        _wait_for_signal()
    return 0


def cmd_coordinator(args: argparse.Namespace) -> int:
    _logging(True)
    from coordinator.service import serve
    serve(bus_options(args, serves=True), args.db, lease_s=args.lease, max_experiments=args.max_experiments,
          max_work=args.max_work)
    return 0


def cmd_worker(args: argparse.Namespace) -> int:
    _logging(args.verbose)
    from workers.service import serve, serve_many
    opts = bus_options(args, serves=False)
    jobs = args.jobs or os.cpu_count() or 1
    if jobs == 1:
        serve(opts, announce=not args.quiet)
    else:
        serve_many(opts, jobs)
    return 0


def on_running_bus(args: argparse.Namespace) -> bool:
    """Whether a batch command (reproduce, sweep) goes to a running coordinator (``--connect`` or ``--site``)
    rather than to a private bus or local processes."""
    return bool(args.connect or getattr(args, "site", None))


def client_for(args: argparse.Namespace) -> Client:
    """A client of the coordinator the command's bus flags name, waiting ``--timeout`` for it."""
    return Client(bus_options(args, serves=False), wait_s=args.timeout)


def cmd_submit(args: argparse.Namespace) -> int:
    spec = spec_from_file(args.spec, args.runs, args.seed, args.set)
    try:
        with client_for(args) as c:
            print(c.submit(spec))
    except ClientError as exc:
        print(f"submit refused ({exc.code}{', field ' + exc.field if exc.field else ''}): {exc}", file=sys.stderr)
        return 2
    return 0


def cmd_status(args: argparse.Namespace) -> int:
    try:
        with client_for(args) as c:
            reply = c.status(args.experiment)
    except ClientError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    if not reply.experiments:
        print("no experiments (the coordinator holds none queued, running or finished since it started)")
    for e in reply.experiments:
        print(f"{e.experiment}\t{e.state}\truns {e.runs_done}/{e.runs}\tsolved {e.solved}\t"
              f"evaluations {e.evaluations}\tworkers {e.workers}\t{e.title}")
    if reply.refused_results or reply.bad_messages:
        print(f"dropped: {reply.refused_results} results not from their lease holder, {reply.bad_messages} bad "
              "messages (the coordinator's log names the workers)")
    return 0


def watch(client: Client, eid: str, *, as_json: bool) -> dict | None:
    """Follow an experiment: JSON lines on stdout, or progress on stderr (a live view on a terminal, plain lines
    otherwise). Returns the final summary (None if the experiment failed)."""
    if as_json:
        return follow(client, eid, console=Console(stderr=True, quiet=True), live=False,
                      on_message=lambda msg: print(json.dumps(msg.model_dump(mode="json")), flush=True))
    console = Console(stderr=True)
    return follow(client, eid, console=console, live=console.is_terminal)


def failure_of(client: Client, eid: str) -> str | None:
    """The coordinator's one line on why ``eid`` failed (None if it does not say)."""
    try:
        client.summary(eid, wait_s=0)
    except ClientError as exc:
        return str(exc) if exc.code == "experiment_failed" else None
    return None


def cmd_watch(args: argparse.Namespace) -> int:
    try:
        with client_for(args) as c:
            summary = watch(c, args.experiment, as_json=args.json)
            reason = None if summary is not None else failure_of(c, args.experiment)
    except ClientError as exc:
        print(str(exc), file=sys.stderr)
        return 1 if exc.code == "experiment_failed" else 2
    if summary is None:
        print(reason or f"experiment {args.experiment} failed (see the coordinator's log)", file=sys.stderr)
        return 1
    _print_summary(summary, args.json)
    return 0


def _print_summary(summary: dict, as_json: bool) -> None:
    from coordinator.report import format_table
    if as_json:
        print(json.dumps(summary))
    else:
        print(format_table(f"{summary['experiment']}  ({summary['spec'].get('title', '')})", summary))
