"""Every Zenoh key expression of grn-control, built in one place.

All keys live under ``grn/<namespace>/``; several coordinators (and their workers) can share one router by
using different namespaces. Namespaces and ids are restricted to lowercase letters, digits, ``-`` and ``_``,
so no key built here can contain a wildcard (``*``, ``**``), a verbatim chunk (``@``), Zenoh's reserved
characters (``$``, ``#``, ``?``) or an extra ``/``: a worker or experiment id can never subscribe to, or
publish on, more than its own key.

Keys (``<ns>`` the namespace, ``<id>`` a worker id, ``<eid>`` an experiment id):

- ``grn/<ns>/submit``   (``submit``)   queryable: SubmitRequest -> SubmitReply | ErrorReply
- ``grn/<ns>/status``   (``status``)   queryable: StatusRequest -> StatusReply | ErrorReply
- ``grn/<ns>/work``     (``work``)     queryable: PullRequest -> Batch | NoWork
- ``grn/<ns>/result``   (``result``)   queryable: Result -> Ack (then Batch | NoWork for a Result that is also a pull)
- ``grn/<ns>/workers/<id>`` (``worker_token(id)``), ``grn/<ns>/workers/*`` (``workers_any``): liveliness
- ``grn/<ns>/coordinator`` (``coordinator_token``): liveliness of the coordinator
- ``grn/<ns>/exp/<eid>/progress`` (``progress(eid)``), ``grn/<ns>/exp/*/progress`` (``progress_any``): Progress
- ``grn/<ns>/exp/<eid>/events`` (``events(eid)``), ``grn/<ns>/exp/*/events`` (``events_any``): Event
- ``grn/<ns>/exp/<eid>/summary`` (``summary(eid)``), ``grn/<ns>/exp/*/summary`` (``summary_any``): queryable
  replying a finished experiment's summary (an ``experiment_done`` Event) or an ErrorReply
"""
from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = ["Keys", "ROOT", "ID_PATTERN", "NAMESPACE_MAX_LENGTH", "ID_MAX_LENGTH", "check_id"]

ROOT = "grn"
ID_PATTERN = r"[a-z0-9_-]+"  # the charset of namespaces and ids (no Zenoh wildcard or separator)
NAMESPACE_MAX_LENGTH = 64
ID_MAX_LENGTH = 128
_ID_RE = re.compile(ID_PATTERN)


def check_id(value: object, what: str = "id", max_length: int = ID_MAX_LENGTH) -> str:
    """Return ``value`` if it is a key-safe id (1-``max_length`` chars of a-z, 0-9, '-', '_').

    Raises:
        ValueError: naming ``what``, the rule and the value that came.
    """
    if not isinstance(value, str) or not (1 <= len(value) <= max_length) or not _ID_RE.fullmatch(value):
        raise ValueError(f"{what} must be 1-{max_length} characters of a-z, 0-9, '-', '_'; got {value!r}")
    return value


@dataclass(frozen=True, slots=True)
class Keys:
    """The key expressions of one namespace: ``Keys("lab").submit == "grn/lab/submit"``.

    Raises:
        ValueError: if ``namespace`` (or an id passed to a method) is not 1-64 (ids: 1-128) characters of
            a-z, 0-9, '-', '_'.
    """

    namespace: str = "default"

    def __post_init__(self) -> None:
        check_id(self.namespace, "namespace", NAMESPACE_MAX_LENGTH)

    @property
    def prefix(self) -> str:
        """``grn/<ns>``: the root of every key of this namespace."""
        return f"{ROOT}/{self.namespace}"

    # --- queryables (request/reply) ---
    @property
    def submit(self) -> str:
        """Coordinator queryable taking SubmitRequest, replying SubmitReply or ErrorReply."""
        return f"{self.prefix}/submit"

    @property
    def status(self) -> str:
        """Coordinator queryable taking StatusRequest, replying StatusReply or ErrorReply."""
        return f"{self.prefix}/status"

    @property
    def work(self) -> str:
        """Coordinator queryable taking PullRequest, replying Batch or NoWork."""
        return f"{self.prefix}/work"

    @property
    def result(self) -> str:
        """Coordinator queryable taking Result, replying Ack."""
        return f"{self.prefix}/result"

    # --- liveliness ---
    def worker_token(self, worker_id: str) -> str:
        """Liveliness token of worker ``worker_id``."""
        return f"{self.prefix}/workers/{check_id(worker_id, 'worker id')}"

    @property
    def workers_any(self) -> str:
        """Liveliness key expression matching every worker token of this namespace."""
        return f"{self.prefix}/workers/*"

    @property
    def coordinator_token(self) -> str:
        """Liveliness token of the coordinator."""
        return f"{self.prefix}/coordinator"

    # --- publications ---
    def progress(self, experiment_id: str) -> str:
        """Where the Progress of experiment ``experiment_id`` is published."""
        return f"{self.prefix}/exp/{check_id(experiment_id, 'experiment id')}/progress"

    def events(self, experiment_id: str) -> str:
        """Where the Events of experiment ``experiment_id`` are published."""
        return f"{self.prefix}/exp/{check_id(experiment_id, 'experiment id')}/events"

    @property
    def progress_any(self) -> str:
        """Key expression matching the progress key of every experiment."""
        return f"{self.prefix}/exp/*/progress"

    @property
    def events_any(self) -> str:
        """Key expression matching the events key of every experiment."""
        return f"{self.prefix}/exp/*/events"

    def summary(self, experiment_id: str) -> str:
        """Queryable replying the summary of finished experiment ``experiment_id``."""
        return f"{self.prefix}/exp/{check_id(experiment_id, 'experiment id')}/summary"

    @property
    def summary_any(self) -> str:
        """Key expression matching the summary key of every experiment (the coordinator's queryable)."""
        return f"{self.prefix}/exp/*/summary"
