"""Open a Zenoh session from :class:`BusOptions`: the one place a ``zenoh.Config`` is built.

Zenoh listens on every interface unless told otherwise (a peer on ``tcp/[::]:0``, a router on ``tcp/[::]:7447``).
A session of this project listens only where the user said (``--listen``, or ``listen/endpoints`` in the
``--zenoh-config`` file); otherwise a peer or router binds one loopback port, and a client binds nothing.

No open door beyond loopback (as Redis's protected mode): a session told to listen on any other address refuses
to open unless that endpoint is TLS (``tls/``, ``quic/``) and every peer authenticates (mutual TLS, or Zenoh's
user/password), as a site from ``grn site init`` is; ``--insecure`` (``BusOptions.insecure``) accepts an open
network explicitly.
"""
from __future__ import annotations

import ipaddress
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


class ExposureError(ValueError):
    """A session that would listen beyond loopback without TLS and authentication (one line: what to do)."""


_SECURE_PROTOCOLS = ("tls", "quic")
_LOCAL_PROTOCOLS = ("unixsock-stream", "unixpipe", "vsock")


def _host(endpoint: str) -> tuple[str, str]:
    """(protocol, host) of a Zenoh endpoint such as ``tcp/10.0.0.1:7447`` or ``tls/[::1]:7447#...``."""
    proto, _, rest = endpoint.partition("/")
    address = rest.split("?", 1)[0].split("#", 1)[0]
    host = address[1:address.index("]")] if address.startswith("[") and "]" in address else address.rsplit(":", 1)[0]
    return proto, host


def is_loopback(endpoint: str) -> bool:
    """Whether ``endpoint`` can be reached from this host only (a loopback address, ``localhost``, a local socket)."""
    proto, host = _host(endpoint)
    if proto in _LOCAL_PROTOCOLS:
        return True
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False   # a host name or an unspecified address (0.0.0.0, ::) may be reached from the network


def _json(conf: zenoh.Config, key: str):
    try:
        return json.loads(conf.get_json(key))
    except (zenoh.ZError, ValueError):
        return None


def check_exposure(conf: zenoh.Config, insecure: bool = False) -> None:
    """Raise :class:`ExposureError` when ``conf`` listens beyond loopback without TLS and authentication."""
    if insecure:
        return
    endpoints = _json(conf, "listen/endpoints")
    if isinstance(endpoints, dict):   # Zenoh's per-mode defaults
        endpoints = endpoints.get(str(_json(conf, "mode")), [])
    open_ones = [e for e in endpoints or [] if isinstance(e, str) and not is_loopback(e)]
    if not open_ones:
        return
    authenticated = (_json(conf, "transport/link/tls/enable_mtls") is True
                     or bool(_json(conf, "transport/auth/usrpwd/dictionary_file")))
    plain = [e for e in open_ones if _host(e)[0] not in _SECURE_PROTOCOLS]
    if plain or not authenticated:
        shown = ", ".join(plain or open_ones)
        raise ExposureError(f"refusing to listen on {shown} without TLS and authentication: make a site with "
                            "`grn site init DIR --router-host HOST` and pass --site DIR, or pass --insecure to "
                            "accept an open network")


def _file_sets_listen(conf: zenoh.Config) -> bool:
    """True when the config file chose listen endpoints (Zenoh's default is a per-mode dict of wildcards)."""
    return json.loads(conf.get_json("listen/endpoints")) != json.loads(zenoh.Config().get_json("listen/endpoints"))


def open_session(opts: BusOptions) -> zenoh.Session:
    """A Zenoh session for ``opts``. Raises ``zenoh.ZError`` when a client finds nothing to connect to, and
    :class:`ExposureError` when it would listen beyond loopback without TLS and authentication."""
    conf = zenoh_config(opts)
    check_exposure(conf, opts.insecure)
    return zenoh.open(conf)
