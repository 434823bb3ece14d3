"""Python client for a running coordinator (notebooks, ``grn submit/watch/status``).

    with Client(BusOptions(connect=("tcp/127.0.0.1:7447",))) as c:
        eid = c.submit(spec)
        for msg in c.watch(eid):          # Progress and Event messages, live
            ...
        summary = c.summary(eid)          # the same object as ``grn run --json``
"""
from __future__ import annotations

import queue
import time
from typing import Iterator

import zenoh

from protocol import codec
from protocol.bus import BusOptions
from protocol.session import open_session
from protocol.keys import Keys
from protocol.messages import ErrorReply, Event, Progress, StatusReply, StatusRequest, SubmitReply, SubmitRequest
from protocol.spec import ExperimentSpec


class ClientError(RuntimeError):
    """The coordinator refused a request or did not answer."""

    def __init__(self, message: str, code: str = "error", field: str | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.field = field


class Client:
    def __init__(self, opts: BusOptions, timeout_s: float = 10.0) -> None:
        self.opts = opts
        self.keys = Keys(opts.namespace)
        self.timeout_s = timeout_s
        try:
            self.session = open_session(opts)
        except zenoh.ZError as exc:
            raise ClientError(f"cannot open a Zenoh session ({', '.join(opts.connect) or 'no endpoint'}): {exc}",
                              "no_session") from None

    def close(self) -> None:
        try:
            self.session.close()
        except zenoh.ZError:  # a link to a hung peer can time the close out; nothing is lost
            pass

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _query(self, key: str, message=None, retries: int = 1):
        payload = codec.encode(message) if message is not None else None
        for attempt in range(retries):
            for reply in self.session.get(key, payload=payload, timeout=self.timeout_s):
                if reply.ok is None:
                    raise ClientError(f"error reply on {key}: {reply.err.payload.to_bytes()[:300]!r}")
                msg = codec.decode(reply.ok.payload.to_bytes())
                if isinstance(msg, ErrorReply):
                    raise ClientError(msg.message, msg.code, msg.field)
                return msg
            if attempt + 1 < retries:
                time.sleep(0.5)
        raise ClientError(f"no coordinator answered on {key} (is one running on this namespace?)", "no_reply")

    def submit(self, spec: ExperimentSpec, retries: int = 1) -> str:
        """Submit a validated spec; returns the experiment id."""
        msg = self._query(self.keys.submit, SubmitRequest(spec=spec), retries)
        assert isinstance(msg, SubmitReply)
        return msg.experiment

    def status(self, experiment: str | None = None) -> StatusReply:
        return self._query(self.keys.status, StatusRequest(experiment=experiment))

    def summary(self, experiment: str) -> dict | None:
        """The finished experiment's summary, or None while it runs."""
        try:
            msg = self._query(self.keys.summary(experiment))
        except ClientError as exc:
            if exc.code == "not_ready":
                return None
            raise
        return msg.data if isinstance(msg, Event) else None

    def watch(self, experiment: str, poll_s: float = 1.0, patience_s: float = 120.0) -> Iterator[Progress | Event]:
        """Yield live Progress and Event messages until the experiment is done (its last Event carries the
        summary). Also ends correctly when the experiment had already finished, and waits through a
        coordinator restart: only ``patience_s`` without any answer or message raises ClientError."""
        inbox: queue.Queue = queue.Queue()
        heard = time.monotonic()

        def poll_summary() -> dict | None:
            nonlocal heard
            try:
                done = self.summary(experiment)
            except ClientError as exc:
                if exc.code != "no_reply" or time.monotonic() - heard > patience_s:
                    raise
                return None  # no coordinator right now (restarting?): keep listening
            heard = time.monotonic()
            return done

        def on_sample(sample) -> None:
            try:
                inbox.put(codec.decode(sample.payload.to_bytes()))
            except codec.CodecError:
                pass

        subs = [self.session.declare_subscriber(self.keys.progress(experiment), on_sample),
                self.session.declare_subscriber(self.keys.events(experiment), on_sample)]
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
                heard = time.monotonic()
                if isinstance(msg, Event) and msg.kind == "experiment_done":
                    # any session may publish on the events key: take the result from the coordinator
                    done = poll_summary()
                    if done is None:
                        continue
                    msg = Event(experiment=experiment, kind="experiment_done", run=None, data=done)
                yield msg
                if isinstance(msg, Event) and msg.kind in ("experiment_done", "experiment_failed"):
                    return
        finally:
            for s in subs:
                s.undeclare()
