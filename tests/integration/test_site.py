"""A site from ``grn site init``: every peer authenticated by mutual TLS and held to its role by the router's
access control. In-test Zenoh sessions hold each role's certificate (or none, or one of another CA) and try what
that role may not do, each beside a positive control that shows the same operation arrives when it is allowed.
Where a host matters (a worker on another machine, an intruder on the network), the hosts are network namespaces
on one bridge (tests/integration/hosts.py)."""
from __future__ import annotations

import json
import queue
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh

from grn import site
from plants.kinds import STATUS_REFUSED
from protocol import codec
from protocol.bus import BusOptions
from protocol.keys import Keys
from protocol.messages import Ack, Batch, ErrorReply, NoWork, Result, StatusReply, StatusRequest, SubmitRequest
from protocol.results_version import RESULTS_VERSION
from protocol.session import open_session
from protocol.spec import load_spec, parse_spec
from tests.integration.conftest import free_ports, make_site, wait_for
from tests.integration.hosts import Lan, lan_available
from workers.service import pull_request

pytestmark = pytest.mark.integration

SMALL = parse_spec({"title": "site", "plant": {"name": "single-pole"}, "model": {"name": "imro"}, "runs": 1,
                    "seed": 5, "budget": {"evaluations": 50}})


class Site:
    """A site's router and coordinator (real processes) and in-test sessions holding any role's certificate."""

    def __init__(self, bus, *, coordinator: bool = True) -> None:
        (self.port,) = free_ports(1)
        self.bus = bus
        self.dir = make_site(bus.dir / "site", self.port)
        self.endpoint = f"tls/localhost:{self.port}"
        self.keys = Keys(bus.namespace)
        bus.wait_listening(bus.start("router", "router", "--site", str(self.dir), "--listen",
                                     f"tls/127.0.0.1:{self.port}"))
        if coordinator:
            self.coordinator = bus.start("coordinator", "coordinator", "--site", str(self.dir), "--db",
                                         str(bus.dir / "c.sqlite"))
            bus.wait_status(self.endpoint, "--site", str(self.dir))

    def session(self, role: str | None, directory: Path | None = None):
        """A client-mode session with ``role``'s certificate (None: TLS with the site's CA but no certificate)."""
        d = directory or self.dir
        if role is None:
            conf = {"transport/link/tls/root_ca_certificate": str(d / "ca.pem")}
            opts = BusOptions(mode="client", connect=(self.endpoint,), namespace=self.bus.namespace, extra=conf)
        else:
            opts = BusOptions(mode="client", connect=(self.endpoint,), namespace=self.bus.namespace,
                              config_file=str(site.role_config(d, role)), extra=site.tls_paths(d, role))
        s = open_session(opts)
        self.bus.sessions.append(s)
        return s


def replies(session, key: str, payload: bytes, timeout: float = 3.0) -> list:
    """Every decoded reply to one query (undecodable ones as bytes)."""
    out = []
    for r in session.get(key, payload=payload, timeout=timeout, consolidation=zenoh.ConsolidationMode.NONE):
        if r.ok is not None:
            raw = r.ok.payload.to_bytes()
            try:
                out.append(codec.decode(raw))
            except codec.CodecError:
                out.append(raw)
    return out


def received(subscriber_session, key: str, publish, wait_s: float = 1.5) -> list[bytes]:
    """What a subscriber on ``key`` gets while ``publish()`` runs (a few times: declarations take a moment)."""
    inbox: queue.Queue = queue.Queue()
    sub = subscriber_session.declare_subscriber(key, lambda sample: inbox.put(sample.payload.to_bytes()))
    try:
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            publish()
            time.sleep(0.2)
        out = []
        while not inbox.empty():
            out.append(inbox.get())
        return out
    finally:
        sub.undeclare()


def _status() -> bytes:
    return codec.encode(StatusRequest())


@pytest.mark.slow
def test_each_certificate_does_only_what_its_role_needs(bus):
    s = Site(bus)
    keys = s.keys
    worker, client, coordinator = s.session("worker"), s.session("client"), s.session("coordinator")

    # a worker certificate announces itself and pulls work, but cannot submit, ask the status, or serve any key
    tokens = [worker.liveliness().declare_token(keys.worker_token("w1"))]   # the coordinator answers announced workers
    pull = codec.encode(pull_request("w1", 8))
    wait_for(lambda: any(isinstance(m, NoWork) for m in replies(worker, keys.work, pull)), 20,
             "a worker certificate's pull answered")
    assert replies(worker, keys.submit, codec.encode(SubmitRequest(spec=SMALL))) == []
    assert replies(worker, keys.status, _status()) == []
    rogue = worker.declare_queryable(keys.status, lambda q: q.reply(q.key_expr, b"rogue"))
    try:
        time.sleep(0.5)
        answers = replies(client, keys.status, _status())
        assert answers and all(isinstance(m, StatusReply) for m in answers), answers   # only the coordinator's
    finally:
        rogue.undeclare()
    rogue = worker.declare_queryable(keys.work, lambda q: q.reply(q.key_expr, b"rogue"))
    try:
        time.sleep(0.5)
        other = s.session("worker")
        assert b"rogue" not in replies(other, keys.work, codec.encode(pull_request("w2", 8)))
    finally:
        rogue.undeclare()

    # progress: the coordinator's certificate publishes it (positive control), a worker's or client's does not
    progress = keys.progress("exp-1")
    assert received(client, progress, lambda: coordinator.put(progress, b"from the coordinator"))
    assert received(client, progress, lambda: worker.put(progress, b"from a worker")) == []
    assert received(s.session("client"), progress, lambda: client.put(progress, b"from a client")) == []

    # a client certificate asks the status but cannot announce a worker, pull work or post a result
    assert any(isinstance(m, StatusReply) for m in replies(client, keys.status, _status()))
    tokens.append(client.liveliness().declare_token(keys.worker_token("c1")))
    assert replies(client, keys.work, codec.encode(pull_request("c1", 8))) == []
    assert replies(client, keys.work, codec.encode(pull_request("w1", 8))) == []   # nor as an announced worker
    result = Result(batch="b" * 32, worker="c1", results_version=RESULTS_VERSION, fitness=np.zeros(1),
                    steps=np.zeros(1, np.int64), status=np.zeros(1, np.int64), reasons=[None])
    assert replies(client, keys.result, codec.encode(result)) == []
    assert s.coordinator.alive, s.coordinator.tail()


def test_no_certificate_or_another_cas_cannot_connect(bus):
    s = Site(bus, coordinator=False)
    other = make_site(bus.dir / "other", s.port)    # a site of its own: same role names, another CA
    for role, directory in ((None, s.dir), ("client", other), ("worker", other)):
        with pytest.raises(zenoh.ZError):
            s.session(role, directory)
    res = bus.grn("status", "--connect", f"tcp/127.0.0.1:{s.port}", "--timeout", "2")   # plain TCP to TLS
    assert res.returncode != 0
    s.session("client")   # the site's own certificate connects


@pytest.mark.slow
def test_the_canary_payloads_run_nothing_on_a_site_and_every_service_stays_up(bus):
    s = Site(bus)
    canary = bus.dir / "canary.txt"
    hostile_plant = {"name": "gymnasium", "id": "subprocess:getoutput", "kwargs": {"cmd": f"echo ran >> {canary}"},
                     "max_episode_steps": 10}
    # a client that skips its own checks puts the spec straight onto the submit key
    message = msgpack.unpackb(codec.encode(SubmitRequest(spec=SMALL)))
    message["spec"]["plant"] = hostile_plant
    (reply,) = replies(s.session("client"), s.keys.submit, msgpack.packb(message), timeout=10)
    assert isinstance(reply, ErrorReply) and reply.code == "invalid_spec"
    assert "importing module 'subprocess' is not allowed on this host" in reply.message

    # a rogue work queryable (only the coordinator's certificate may declare one: say it was stolen) hands a real
    # worker a batch carrying that plant; the worker refuses it with the reason and keeps asking
    s.coordinator.kill()
    rogue = s.session("coordinator")
    token = rogue.liveliness().declare_token(s.keys.coordinator_token)
    results: queue.Queue = queue.Queue()
    batch = Batch(batch="c" * 32, experiment="exp-1", run=0, generation=0, plant=hostile_plant,
                  model=SMALL.model.model_dump(mode="json"), genomes=np.zeros((2, 4)), starts=np.zeros((2, 1)),
                  indices=np.arange(2, dtype=np.int64), lease_s=5.0, seed=1)

    def on_work(query):
        query.reply(query.key_expr, codec.encode(batch))

    def on_result(query):
        msg = codec.decode(query.payload.to_bytes())
        results.put(msg)
        query.reply(query.key_expr, codec.encode(Ack(batch=msg.batch, accepted=True)))
        query.reply(query.key_expr, codec.encode(NoWork(retry_after_s=0.2)))

    decls = [rogue.declare_queryable(s.keys.work, on_work), rogue.declare_queryable(s.keys.result, on_result)]
    worker = bus.start("worker", "worker", "--site", str(s.dir), "--jobs", "1", "--verbose")
    try:
        first = wait_for(lambda: results.get(timeout=1), 120, "the worker's answer to the rogue batch",
                         diagnostics=bus.diagnostics)
        assert isinstance(first, Result) and (first.status == STATUS_REFUSED).all()
        assert "importing module 'subprocess' is not allowed on this host" in first.reasons[0]
        wait_for(lambda: results.get(timeout=1), 30, "a second answer: the worker keeps serving")
        assert worker.alive and not canary.exists()
    finally:
        for d in decls:
            d.undeclare()
        token.undeclare()


@pytest.fixture
def lan(bus):
    why = lan_available()
    if why is not None:
        pytest.skip(f"hosts as network namespaces: {why}")
    with Lan(["hub", "compute", "intruder"]) as hosts:
        yield hosts


@pytest.mark.slow
def test_a_worker_on_another_host_joins_and_an_intruder_on_the_network_cannot(bus, lan, tmp_path):
    """The router and coordinator on host ``hub`` (the router on its network address), a worker on ``compute``
    with only the worker's files of the site, an intruder on ``intruder`` with none: the experiment gives the
    in-process result; the intruder's plain TCP and certificate-less TLS reach nothing."""
    from coordinator.experiment import run_one
    from workers.evaluate import evaluate

    (port,) = free_ports(1)
    hub = lan.address("hub")
    full = site.init_site(tmp_path / "site", [hub], port=port).directory
    worker_files = tmp_path / "worker-site"
    worker_files.mkdir()
    for name in ("site.json", "ca.pem", "worker-cert.pem", "worker-key.pem", "zenoh-worker.json5"):
        (worker_files / name).write_bytes((full / name).read_bytes())
    bus.wait_listening(bus.start("router", "router", "--site", str(full), host=lan.ns("hub")))
    bus.start("coordinator", "coordinator", "--site", str(full), "--db", str(tmp_path / "c.sqlite"),
              host=lan.ns("hub"))
    bus.start("worker", "worker", "--site", str(worker_files), "--jobs", "1", host=lan.ns("compute"))
    spec = tmp_path / "small.toml"
    spec.write_text('title = "lan"\nruns = 1\nseed = 5\n[plant]\nname = "single-pole"\n[model]\nname = "imro"\n'
                    '[budget]\nevaluations = 200\n')
    submit = bus.start("submit", "submit", str(spec), "--site", str(full), host=lan.ns("hub"))
    assert submit.wait(90) == 0, submit.tail()
    eid = submit.stdout().strip()
    watch = bus.start("watch", "watch", eid, "--json", "--site", str(full), host=lan.ns("hub"))
    assert watch.wait(120) == 0, watch.tail()
    want = run_one(load_spec(spec), 0, evaluate)
    assert json.loads(watch.stdout().splitlines()[-1])["runs"] == [json.loads(json.dumps(want.summary()))]

    for flags in (("--connect", f"tcp/{hub}:{port}"), ("--connect", f"tls/{hub}:{port}", "--mode", "client")):
        intruder = bus.start("intruder", "status", *flags, "--timeout", "3", host=lan.ns("intruder"))
        assert intruder.wait(60) != 0 and eid not in intruder.stdout(), intruder.tail()
    # the same network, told to listen beyond loopback without the site: refused in one line
    told = bus.start("open-router", "router", "--listen", f"tcp/0.0.0.0:{port + 1}", host=lan.ns("intruder"))
    assert told.wait(60) == 2 and len(told.stderr().splitlines()) == 1 and "--insecure" in told.stderr()
