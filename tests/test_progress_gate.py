"""The coordinator builds progress messages only while someone subscribes to them: the flag its publisher's
matching listener keeps follows a subscriber declared after the experiment started, and its undeclaration."""
from __future__ import annotations

from coordinator.service import Coordinator
from grn import BusOptions, Client
from protocol.keys import Keys
from protocol.session import open_session
from tests.integration.conftest import endpoint, free_ports, wait_for

SPEC = {"title": "progress gate", "runs": 1, "seed": 2, "plant": {"name": "pattern"}, "model": {"name": "imro"},
        "budget": {"evaluations": 60}}


def test_the_progress_flag_follows_a_subscriber(tmp_path):
    address, namespace = endpoint(free_ports(1)[0]), "gate"
    coordinator = Coordinator(BusOptions(listen=(address,), namespace=namespace), str(tmp_path / "db.sqlite"))
    coordinator.start()
    try:
        with Client(BusOptions(connect=(address,), namespace=namespace), wait_s=20) as client:
            eid = client.submit(SPEC)   # no worker: the experiment stays running
        wait_for(lambda: eid in coordinator.experiments, 10, "the experiment admitted")
        exp = coordinator.experiments[eid]
        assert exp.progress is not None and not exp.listened

        session = open_session(BusOptions(connect=(address,), namespace=namespace))
        try:
            subscriber = session.declare_subscriber(Keys(namespace).progress(eid), lambda sample: None)
            wait_for(lambda: exp.listened, 10, "a matching subscriber sets the flag")
            subscriber.undeclare()
            wait_for(lambda: not exp.listened, 10, "its undeclaration clears it")
            wildcard = session.declare_subscriber(Keys(namespace).progress_any, lambda sample: None)
            wait_for(lambda: exp.listened, 10, "a subscriber to every experiment's progress matches too")
            wildcard.undeclare()
            wait_for(lambda: not exp.listened, 10, "the wildcard's undeclaration clears it")
        finally:
            session.close()
    finally:
        coordinator.stop()
