"""Hosts for the tests where a host matters: Linux network namespaces joined by veth pairs to one bridge, each
with its own address (10.201.N.H/24) and loopback, nothing routed beyond them. Made with ``ip`` (iproute2) as
root; every namespace, link and the bridge are deleted at the end, pass or fail."""
from __future__ import annotations

import os
import random
import shutil
import subprocess
import uuid
from dataclasses import dataclass, field

__all__ = ["Lan", "lan_available"]


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30, check=check)


def lan_available() -> str | None:
    """None if network namespaces can be made here, else why not."""
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    if os.geteuid() != 0:
        return "network namespaces need root"
    probe = f"grnp{uuid.uuid4().hex[:6]}"
    made = _ip("netns", "add", probe, check=False)
    if made.returncode != 0:
        return f"`ip netns add` failed: {made.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return None


@dataclass
class Lan:
    """``Lan(["router", "worker", "intruder"])``: one namespace per host name; ``address(name)``, ``ns(name)``."""

    names: list[str]
    tag: str = field(default_factory=lambda: uuid.uuid4().hex[:5])
    subnet: int = field(default_factory=lambda: random.randint(1, 254))
    _made: list[tuple[str, str]] = field(default_factory=list)   # ("netns" | "link", name), in creation order

    def __enter__(self) -> Lan:
        try:
            bridge = f"gb{self.tag}"
            self._add("link", bridge, ["link", "add", bridge, "type", "bridge"])
            _ip("link", "set", bridge, "up")
            for i, name in enumerate(self.names, start=1):
                ns, outside, inside = self.ns(name), f"g{self.tag}{i}a", f"g{self.tag}{i}b"
                self._add("netns", ns, ["netns", "add", ns])
                self._add("link", outside, ["link", "add", outside, "type", "veth", "peer", "name", inside])
                _ip("link", "set", inside, "netns", ns)
                _ip("link", "set", outside, "master", bridge)
                _ip("link", "set", outside, "up")
                _ip("-n", ns, "addr", "add", f"{self.address(name)}/24", "dev", inside)
                _ip("-n", ns, "link", "set", inside, "up")
                _ip("-n", ns, "link", "set", "lo", "up")
        except BaseException:
            self.__exit__()
            raise
        return self

    def _add(self, kind: str, name: str, args: list[str]) -> None:
        _ip(*args)
        self._made.append((kind, name))

    def ns(self, name: str) -> str:
        """The network namespace of host ``name`` (for ``ip netns exec``)."""
        return f"grn{self.tag}-{name}"

    def address(self, name: str) -> str:
        """Host ``name``'s address on the bridge."""
        return f"10.201.{self.subnet}.{self.names.index(name) + 1}"

    def __exit__(self, *exc) -> None:
        for kind, name in reversed(self._made):
            _ip(*(["netns", "del", name] if kind == "netns" else ["link", "del", name]), check=False)
        self._made.clear()
