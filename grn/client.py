"""Python client for a running coordinator (notebooks, scripts, ``grn submit/watch/status``); docs/api.md.

    with Client(BusOptions(connect=("tcp/127.0.0.1:7447",))) as c:
        eid = c.submit("examples/imro-single-pole.toml")  # a path, TOML text, a dict or an ExperimentSpec
        for msg in c.watch(eid):              # Progress and Event messages, live
            ...
        summary = c.summary(eid)              # the same object as ``grn run --json``

Nothing needs to be up first: opening the session and every query retry until a coordinator answers or
``wait_s`` passes (then ClientError, code ``no_session`` or ``no_reply``).
"""
from __future__ import annotations

import queue
import time
from collections.abc import Iterable, Iterator

import zenoh

from grn.errors import ClientError, SpecError, without_source_location
from grn.spec_input import SpecSource, as_spec
from protocol import codec
from protocol.bus import DEFAULT_ENDPOINT, BusOptions
from protocol.keys import Keys
from protocol.messages import ErrorReply, Event, Progress, StatusReply, StatusRequest, SubmitReply, SubmitRequest
from protocol.session import open_session, zenoh_config

__all__ = ["Client", "ClientError", "SpecError", "DEFAULT_OPTIONS"]

DEFAULT_OPTIONS = BusOptions(mode="client", connect=(DEFAULT_ENDPOINT,))
"""What ``Client()`` connects to: a coordinator (or router) on this host's default port, as ``grn submit``."""

RETRY_INTERVAL_S = 0.5  # the spacing of the attempts counted by the older ``retries=`` keyword
_BACKOFF_FIRST_S, _BACKOFF_MAX_S = 0.1, 2.0


class Client:
    """A Zenoh session speaking to the coordinator of ``opts.namespace``.

    Args:
        opts: where the bus is (default :data:`DEFAULT_OPTIONS`).
        timeout_s: how long one query waits for the coordinator's reply.
        wait_s: how long opening the session, and each query, keep retrying while no coordinator answers
            (one started after this client is waited for); then ClientError.

    Raises:
        ClientError: ``no_session`` if no session could be opened within ``wait_s`` (client mode, nothing
            listening), ``bus_error`` for a Zenoh config it cannot use.
    """

    def __init__(self, opts: BusOptions | None = None, timeout_s: float = 10.0, wait_s: float = 30.0) -> None:
        self.opts = opts or DEFAULT_OPTIONS
        self.keys = Keys(self.opts.namespace)
        self.timeout_s = timeout_s
        self.wait_s = wait_s
        self.session = self._open()

    # ------------------------------------------------------------------------------------------ session
    def _open(self) -> zenoh.Session:
        """The session, retrying with backoff while the open fails (a client-mode session before anything
        listens at its endpoints) until ``wait_s`` has passed."""
        try:
            zenoh_config(self.opts)  # a config error is final: do not retry it
        except (zenoh.ZError, ValueError) as exc:
            raise ClientError(f"unusable Zenoh configuration: {without_source_location(str(exc))}",
                              "bus_error") from None
        deadline = time.monotonic() + self.wait_s
        delay = _BACKOFF_FIRST_S
        while True:
            try:
                return open_session(self.opts)
            except zenoh.ZError as exc:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise ClientError(f"no coordinator or router answered at {self._where()} within "
                                      f"{self.wait_s:g} s ({without_source_location(str(exc))}); start one with "
                                      f"`grn coordinator{self._ns_flag()}` or `grn router`", "no_session") from None
                time.sleep(min(delay, left))
                delay = min(delay * 2, _BACKOFF_MAX_S)

    def close(self) -> None:
        try:
            self.session.close()
        except zenoh.ZError:  # a link to a hung peer can time the close out; nothing is lost
            pass

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _where(self) -> str:
        if self.opts.connect:
            return ", ".join(self.opts.connect)
        return f"this session's listeners ({', '.join(self.opts.listen)})" if self.opts.listen else "no endpoint"

    def _ns_flag(self) -> str:
        return "" if self.opts.namespace == "default" else f" --namespace {self.opts.namespace}"

    def _no_reply(self, wait_s: float, token_seen: bool, key: str) -> ClientError:
        within = f" within {wait_s:g} s" if wait_s > 0 else ""
        ns = "" if self.opts.namespace == "default" else f" in namespace {self.opts.namespace}"
        if token_seen:
            return ClientError(f"the coordinator{ns} at {self._where()} did not answer {key}{within}", "no_reply")
        return ClientError(f"no coordinator answered at {self._where()}{ns}{within}; start one with "
                           f"`grn coordinator{self._ns_flag()}`", "no_reply")

    # ------------------------------------------------------------------------------------------ queries
    def _coordinator_visible(self, timeout_s: float) -> bool:
        """Whether the coordinator's liveliness token is seen (a query to a queryable that is not routed waits
        out its whole timeout, so none is sent before)."""
        replies = self.session.liveliness().get(self.keys.coordinator_token, timeout=timeout_s)
        return any(r.ok is not None for r in replies)

    def _query(self, key: str, message=None, retries: int | None = None, wait_s: float | None = None):
        """The decoded reply to one request, retried until ``wait_s`` (default ``self.wait_s``; ``retries`` N
        means N attempts 0.5 s apart) passes without a coordinator's answer."""
        if retries is not None:
            wait_s = max(retries - 1, 0) * RETRY_INTERVAL_S
        wait_s = self.wait_s if wait_s is None else wait_s
        payload = codec.encode(message) if message is not None else None
        deadline = time.monotonic() + wait_s
        delay, token_seen = _BACKOFF_FIRST_S, False
        try:
            while True:
                if self._coordinator_visible(min(1.0, max(deadline - time.monotonic(), 0.2))):
                    token_seen = True
                    for reply in self.session.get(key, payload=payload, timeout=self.timeout_s):
                        return self._decode(key, reply)
                left = deadline - time.monotonic()
                if left <= 0:
                    raise self._no_reply(wait_s, token_seen, key)
                time.sleep(min(delay, left))
                delay = min(delay * 2, _BACKOFF_MAX_S)
        except zenoh.ZError as exc:
            raise ClientError(f"Zenoh failed on {key}: {without_source_location(str(exc))}", "bus_error") from None

    @staticmethod
    def _decode(key: str, reply):
        if reply.ok is None:
            text = reply.err.payload.to_bytes()[:300].decode("utf-8", "replace")
            raise ClientError(f"error reply on {key}: {without_source_location(text)}")
        try:
            msg = codec.decode(reply.ok.payload.to_bytes())
        except codec.CodecError as exc:
            raise ClientError(f"undecodable reply on {key}: {exc}", "bad_reply") from None
        if isinstance(msg, ErrorReply):
            raise ClientError(msg.message, msg.code, msg.field)
        return msg

    def submit(self, spec: SpecSource, assignments: Iterable[str] = (), *, retries: int | None = None,
               wait_s: float | None = None, resume: bool = False) -> str:
        """Submit an experiment; returns its id (the same spec always gets the same id).

        ``spec`` is an ExperimentSpec, a dict, TOML text, or the path (str or Path) of a .toml file;
        ``assignments`` are ``dotted.key=VALUE`` overrides, as ``grn submit --set``. ``resume``: an interrupted
        experiment keeps its stored runs and checkpoints (a running one always does); otherwise it starts afresh.

        Raises:
            SpecError: (a ClientError and a ValueError) the spec is unreadable or invalid, naming the field.
            ClientError: the coordinator refused it (``invalid_spec`` ...) or none answered (``no_reply``).
        """
        request = SubmitRequest(spec=as_spec(spec, assignments), resume=resume)
        msg = self._query(self.keys.submit, request, retries, wait_s)
        if not isinstance(msg, SubmitReply):
            raise ClientError(f"unexpected {type(msg).__name__} in reply to a submit", "bad_reply")
        return msg.experiment

    def status(self, experiment: str | None = None, *, wait_s: float | None = None) -> StatusReply:
        """The state and counters of one experiment, or of every one the coordinator knows."""
        msg = self._query(self.keys.status, StatusRequest(experiment=experiment), wait_s=wait_s)
        if not isinstance(msg, StatusReply):
            raise ClientError(f"unexpected {type(msg).__name__} in reply to a status request", "bad_reply")
        return msg

    def summary(self, experiment: str, *, wait_s: float | None = None) -> dict | None:
        """The finished experiment's summary (as ``grn run --json``), or None while it runs.

        Raises:
            ClientError: ``unknown_experiment``, ``experiment_failed``, ``no_reply`` ...
        """
        try:
            msg = self._query(self.keys.summary(experiment), wait_s=wait_s)
        except ClientError as exc:
            if exc.code == "not_ready":
                return None
            raise
        return msg.data if isinstance(msg, Event) else None

    def watch(self, experiment: str, poll_s: float = 1.0, patience_s: float = 120.0) -> Iterator[Progress | Event]:
        """Yield live Progress and Event messages until the experiment is done; the last is an
        ``experiment_done`` Event whose ``data`` is the summary (or ``experiment_failed``). Also ends correctly
        when the experiment had already finished, and waits through a coordinator restart: only
        ``patience_s`` without any answer or message raises ClientError."""
        inbox: queue.Queue = queue.Queue()
        heard = time.monotonic()

        def poll_summary() -> dict | None:
            nonlocal heard
            try:
                done = self.summary(experiment, wait_s=0)
            except ClientError as exc:
                if exc.code != "no_reply" or time.monotonic() - heard > patience_s:
                    raise
                return None  # no coordinator right now (restarting?): keep listening
            heard = time.monotonic()
            return done

        def failed() -> bool:
            """Whether the coordinator says the experiment failed."""
            try:
                poll_summary()
            except ClientError as exc:
                if exc.code == "experiment_failed":
                    return True
                raise
            return False

        def on_sample(sample) -> None:
            try:
                inbox.put(codec.decode(sample.payload.to_bytes()))
            except codec.CodecError:
                pass

        try:
            subs = [self.session.declare_subscriber(self.keys.progress(experiment), on_sample),
                    self.session.declare_subscriber(self.keys.events(experiment), on_sample)]
        except zenoh.ZError as exc:
            raise ClientError(f"cannot subscribe: {without_source_location(str(exc))}", "bus_error") from None
        try:
            while True:
                try:
                    msg = inbox.get(timeout=poll_s)
                except queue.Empty:
                    done = poll_summary()  # a missed final event (late watcher, dropped put)
                    if done is not None:
                        yield Event(experiment=experiment, kind="experiment_done", run=None, data=done)
                        return
                    continue
                if not isinstance(msg, (Progress, Event)) or msg.experiment != experiment:
                    continue  # any session may publish on these keys
                heard = time.monotonic()
                if isinstance(msg, Event) and msg.kind == "experiment_done":
                    # any session may publish on the events key: take the result from the coordinator
                    done = poll_summary()
                    if done is None:
                        continue
                    msg = Event(experiment=experiment, kind="experiment_done", run=None, data=done)
                if isinstance(msg, Event) and msg.kind == "experiment_failed" and not failed():
                    continue  # the same for a failure: only the coordinator's word ends the watch
                yield msg
                if isinstance(msg, Event) and msg.kind in ("experiment_done", "experiment_failed"):
                    return
        finally:
            for s in subs:
                s.undeclare()
