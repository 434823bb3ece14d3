"""Zenoh session settings shared by every command (pure: :mod:`protocol.session` turns them into a zenoh.Config).

Multicast scouting is off (peers do not find each other by multicast on many cluster and container networks,
so endpoints are explicit); shared memory is off (it leaves files in /dev/shm); a hung peer's liveliness token
goes only after the link lease, so the lease is shortened to 2 s.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


@dataclass(frozen=True)
class BusOptions:
    mode: str = "peer"                      # peer | client | router
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    namespace: str = "default"
    config_file: str | None = None          # a Zenoh JSON5 file (TLS, user/password, access control)
    lease_ms: int = 2000
    extra: dict = field(default_factory=dict)
    insecure: bool = False                  # accept listening beyond loopback without TLS and authentication

    def overrides(self) -> dict[str, str]:
        """Zenoh config keys -> JSON5 values applied on top of the file (or of the defaults)."""
        if self.mode not in ("peer", "client", "router"):
            raise ValueError(f"mode must be peer, client or router, got {self.mode!r}")
        out = {
            "mode": self.mode,
            "scouting/multicast/enabled": False,
            "transport/shared_memory/enabled": False,
            "transport/link/tx/lease": self.lease_ms,
        }
        if self.connect:
            out["connect/endpoints"] = list(self.connect)
        if self.listen:
            out["listen/endpoints"] = list(self.listen)
        out.update(self.extra)
        return {k: json.dumps(v) for k, v in out.items()}
