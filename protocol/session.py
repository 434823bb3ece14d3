"""Open a Zenoh session from :class:`BusOptions`: the one place a ``zenoh.Config`` is built.

Zenoh listens on every interface unless told otherwise (a peer on ``tcp/[::]:0``, a router on ``tcp/[::]:7447``).
A session of this project listens only where the user said (``--listen``, or ``listen/endpoints`` in the
``--zenoh-config`` file); otherwise a peer or router binds one loopback port, and a client binds nothing.
"""
from __future__ import annotations

import json

import zenoh

from protocol.bus import BusOptions

LOOPBACK_LISTEN = "tcp/127.0.0.1:0"   # a free port on loopback: reachable from this host only


def zenoh_config(opts: BusOptions) -> zenoh.Config:
    """The Zenoh config of ``opts``: the file (or Zenoh's defaults), then the options on top of it."""
    conf = zenoh.Config.from_file(opts.config_file) if opts.config_file else zenoh.Config()
    overrides = opts.overrides()
    if "listen/endpoints" not in overrides and not _file_sets_listen(conf):
        overrides["listen/endpoints"] = json.dumps([] if opts.mode == "client" else [LOOPBACK_LISTEN])
    for key, value in overrides.items():
        conf.insert_json5(key, value)
    return conf


def _file_sets_listen(conf: zenoh.Config) -> bool:
    """True when the config file chose listen endpoints (Zenoh's default is a per-mode dict of wildcards)."""
    return json.loads(conf.get_json("listen/endpoints")) != json.loads(zenoh.Config().get_json("listen/endpoints"))


def open_session(opts: BusOptions) -> zenoh.Session:
    """A Zenoh session for ``opts``. Raises ``zenoh.ZError`` when a client finds nothing to connect to."""
    return zenoh.open(zenoh_config(opts))
