"""grn-control's Python API (docs/api.md): submit experiments to a coordinator, watch them, read their summaries.

    from grn import BusOptions, Client
    with Client(BusOptions(connect=("tcp/127.0.0.1:7447",))) as client:
        eid = client.submit("examples/imro-single-pole.toml")
        for msg in client.watch(eid):
            print(msg)

Every name is imported on first use (PEP 562), so ``import grn`` (and the ``grn`` command) stays cheap: the
client pulls in Zenoh, the spec and message models pydantic and numpy.
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__all__ = [
    # the client
    "Client", "ClientError", "SpecError", "DEFAULT_OPTIONS",
    # where the bus is
    "BusOptions", "DEFAULT_ENDPOINT",
    # specs
    "ExperimentSpec", "SpecSource", "as_spec", "load_spec", "parse_spec", "with_assignments",
    # this host's policy: modules a spec's plant.id may import (the operator's --allow-import)
    "allow_imports", "allowed_imports",
    # what the coordinator sends back
    "Progress", "Event", "StatusReply", "ExperimentStatus",
]

_HOME = {
    "Client": "grn.client", "DEFAULT_OPTIONS": "grn.client",
    "ClientError": "grn.errors", "SpecError": "grn.errors",
    "BusOptions": "protocol.bus", "DEFAULT_ENDPOINT": "protocol.bus",
    "ExperimentSpec": "protocol.spec", "load_spec": "protocol.spec", "parse_spec": "protocol.spec",
    "with_assignments": "protocol.spec",
    "SpecSource": "grn.spec_input", "as_spec": "grn.spec_input",
    "allow_imports": "plants.gymnasium_env", "allowed_imports": "plants.gymnasium_env",
    "Progress": "protocol.messages", "Event": "protocol.messages", "StatusReply": "protocol.messages",
    "ExperimentStatus": "protocol.messages",
}

if TYPE_CHECKING:
    from grn.client import DEFAULT_OPTIONS, Client
    from grn.errors import ClientError, SpecError
    from grn.spec_input import SpecSource, as_spec
    from plants.gymnasium_env import allow_imports, allowed_imports
    from protocol.bus import DEFAULT_ENDPOINT, BusOptions
    from protocol.messages import Event, ExperimentStatus, Progress, StatusReply
    from protocol.spec import ExperimentSpec, load_spec, parse_spec, with_assignments


def __getattr__(name: str) -> Any:
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module 'grn' has no attribute {name!r}")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
