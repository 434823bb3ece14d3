"""The errors of the Python API (cheap to import: no Zenoh, no pydantic)."""
from __future__ import annotations

import re

__all__ = ["ClientError", "SpecError", "without_source_location"]

# Zenoh's errors end with the Rust source of the failure: "...!  at /root/.cargo/git/.../orchestrator.rs:447."
_SOURCE_LOCATION = re.compile(r"\s*\bat\s+\S+\.rs:\d+(?::\d+)?\.?")


class ClientError(RuntimeError):
    """The coordinator refused a request, or none answered.

    ``code`` is machine-readable: ``no_reply`` (no coordinator answered within the wait), ``no_session`` (no
    Zenoh session could be opened within the wait), ``bus_error`` (Zenoh failed otherwise), ``invalid_spec``
    (:class:`SpecError`), or the code of the coordinator's ErrorReply (``invalid_spec``, ``unknown_experiment``,
    ``experiment_failed`` ...). ``field`` is the offending spec field, if any.
    """

    def __init__(self, message: str, code: str = "error", field: str | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.field = field


class SpecError(ClientError, ValueError):
    """A spec that cannot be read or is invalid; the one-line message names the field (also in ``field``)."""

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message, "invalid_spec", field)


def without_source_location(text: str) -> str:
    """``text`` without the Rust source paths Zenoh appends to its error messages."""
    return _SOURCE_LOCATION.sub("", text).strip()
