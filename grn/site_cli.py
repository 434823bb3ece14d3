"""``grn site init DIR --router-host HOST[,HOST...]`` and ``grn site issue DIR worker|client NAME``: make a site's
CA, certificates and Zenoh configs (:mod:`grn.site`). Paths are printed, private keys never are."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from grn import site


def add_commands(sub) -> None:
    """The ``site`` command and its ``init`` and ``issue`` subcommands."""
    p = sub.add_parser("site", help="make a site: a CA, a certificate per role, mutual TLS and access control")
    actions = p.add_subparsers(dest="site_command", required=True, metavar="ACTION")
    init = actions.add_parser("init", help="a new site in DIR (new or empty)")
    init.add_argument("directory", metavar="DIR", help="where to write the site (a new or empty directory)")
    init.add_argument("--router-host", action="append", required=True, metavar="HOST[,HOST...]",
                      help="DNS names and IP addresses the router is reached at (its certificate's names; "
                           "repeatable); the others connect to the first")
    init.add_argument("--port", type=int, default=site.DEFAULT_PORT, help="the router's TLS port")
    init.add_argument("--days", type=int, default=825, help="how long the certificates are valid")
    init.set_defaults(func=cmd_init)
    issue = actions.add_parser("issue", help="one more worker or client certificate (restart the router after)")
    issue.add_argument("directory", metavar="DIR", help="a site made by `grn site init`")
    issue.add_argument("role", choices=site.ISSUABLE_ROLES, help="whose certificate: worker or client")
    issue.add_argument("name", help="a-z, 0-9, '-', '_': the certificate's common name is ROLE-NAME")
    issue.add_argument("--days", type=int, default=825, help="how long the certificate is valid")
    issue.set_defaults(func=cmd_issue)


def cmd_init(args: argparse.Namespace) -> int:
    hosts = [h for text in args.router_host for h in text.split(",") if h.strip()]
    try:
        made = site.init_site(Path(args.directory), hosts, days=args.days, port=args.port)
    except ValueError as exc:
        print(f"grn site init: {exc}", file=sys.stderr)
        return 2
    print(f"site {made.directory}: CA, certificates and Zenoh configs for {', '.join(site.ROLES)}; the router "
          f"at {made.endpoint}")
    print(f"  router:      grn router --site {args.directory}")
    print(f"  coordinator: grn coordinator --site {args.directory}")
    print(f"  workers:     grn worker --site {args.directory}      (copy ca.pem, worker-*.pem, zenoh-worker.json5, "
          "site.json)")
    print(f"  clients:     grn submit SPEC --site {args.directory}")
    print("keep ca-key.pem on this host only: it signs new certificates (grn site issue)")
    return 0


def cmd_issue(args: argparse.Namespace) -> int:
    try:
        made = site.issue(Path(args.directory), args.role, args.name, days=args.days)
    except ValueError as exc:
        print(f"grn site issue: {exc}", file=sys.stderr)
        return 2
    print(f"{made.role} certificate {made.common_name}: {made.certificate.name}, {made.private_key.name}, "
          f"{made.config.name}; use --site {args.directory} --site-name {made.name}")
    print(f"the router's access control now admits {made.common_name}: restart the router "
          f"({made.router_config.name})")
    return 0
