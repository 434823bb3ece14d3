"""The coordinator builds progress messages only while someone subscribes to them: the flag its publisher's
matching listener keeps follows a subscriber declared after the experiment started, and its undeclaration."""
from __future__ import annotations

import socket
import time

from coordinator.service import Coordinator
from grn import BusOptions, Client
from protocol.keys import Keys
from protocol.session import open_session

SPEC = {"title": "progress gate", "runs": 1, "seed": 2, "plant": {"name": "pattern"}, "model": {"name": "imro"},
        "budget": {"evaluations": 60}}


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def wait_for(predicate, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


def test_the_progress_flag_follows_a_subscriber(tmp_path):
    endpoint, namespace = free_endpoint(), "gate"
    coordinator = Coordinator(BusOptions(listen=(endpoint,), namespace=namespace), str(tmp_path / "db.sqlite"))
    coordinator.start()
    try:
        with Client(BusOptions(connect=(endpoint,), namespace=namespace), wait_s=20) as client:
            eid = client.submit(SPEC)   # no worker: the experiment stays running
        assert wait_for(lambda: eid in coordinator.experiments)
        exp = coordinator.experiments[eid]
        assert exp.progress is not None and not exp.listened

        session = open_session(BusOptions(connect=(endpoint,), namespace=namespace))
        try:
            subscriber = session.declare_subscriber(Keys(namespace).progress(eid), lambda sample: None)
            assert wait_for(lambda: exp.listened), "a matching subscriber sets the flag"
            subscriber.undeclare()
            assert wait_for(lambda: not exp.listened), "its undeclaration clears it"
            wildcard = session.declare_subscriber(Keys(namespace).progress_any, lambda sample: None)
            assert wait_for(lambda: exp.listened), "a subscriber to every experiment's progress matches too"
            wildcard.undeclare()
            assert wait_for(lambda: not exp.listened)
        finally:
            session.close()
    finally:
        coordinator.stop()
