"""Hostile peers on the bus: a Zenoh session in the test sends garbage to every key a running coordinator serves,
and plays a fake coordinator handing a real worker bad batches. Every query must get an answer that refuses it
(an ErrorReply, or an Ack with accepted=False), and the services must go on serving as if nothing happened.
"""
from __future__ import annotations

import json
import queue
import re
import subprocess
import sys
import time

import msgpack
import numpy as np
import pytest
import zenoh

from plants.kinds import STATUS_REFUSED
from protocol import codec
from protocol.keys import Keys
from protocol.messages import (
    Ack,
    Batch,
    ErrorReply,
    NoWork,
    PullRequest,
    Result,
    StatusReply,
    StatusRequest,
    SubmitRequest,
)
from protocol.results_version import RESULTS_VERSION
from protocol.spec import load_spec, parse_spec
from tests.integration.conftest import SPEC_TOML, endpoint, free_ports, store_evaluations, store_status, wait_for
from workers.service import pull_request

pytestmark = pytest.mark.integration

SMALL_SPEC = parse_spec({"title": "hostile", "plant": {"name": "single-pole"}, "model": {"name": "imro"},
                         "runs": 1, "seed": 5, "budget": {"evaluations": 50}})


def pack(obj) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def array(dtype: str, shape: list[int], data: bytes) -> msgpack.ExtType:
    """A numpy array as the wire format writes it (ExtType 1 of [dtype, shape, raw bytes]), right or wrong."""
    return msgpack.ExtType(codec.ARRAY_EXT_CODE, pack([dtype, shape, data]))


def f64(values) -> msgpack.ExtType:
    a = np.asarray(values, dtype="<f8")
    return array("float64", list(a.shape), a.tobytes())


def i64(values) -> msgpack.ExtType:
    a = np.asarray(values, dtype="<i8")
    return array("int64", list(a.shape), a.tobytes())


def result_fields(**over) -> dict:
    d = {"schema_version": 1, "type": "result", "batch": "0123abcd", "worker": "intruder",
         "results_version": RESULTS_VERSION, "fitness": f64([1.0, 2.0, 3.0]), "steps": i64([1, 2, 3]),
         "status": i64([0, 0, 0]), "reasons": [None, None, None]}
    d.update(over)
    return d


def batch_fields(**over) -> dict:
    d = {"schema_version": 1, "type": "batch", "batch": "0123abcd", "experiment": "exp-1", "run": 0,
         "generation": 0, "plant": SMALL_SPEC.plant.model_dump(mode="json"),
         "model": SMALL_SPEC.model.model_dump(mode="json"), "genomes": f64(np.full((2, 3), np.nan)),
         "starts": f64(np.zeros((2, 4))), "indices": i64([0, 1]), "lease_s": 5.0}
    d.update(over)
    return d


def hostile_payloads() -> list[tuple[str, bytes]]:
    """(name, bytes) of messages no coordinator key may accept."""
    rng = np.random.default_rng(20240607)
    pull = codec.encode(pull_request("intruder", 8))
    submit = codec.encode(SubmitRequest(spec=SMALL_SPEC))
    result = pack(result_fields())
    pull_fields = msgpack.unpackb(pull)
    deep: list = []
    for _ in range(40):
        deep = [deep]
    out = [
        ("empty payload", b""),
        ("never-used msgpack byte", b"\xc1"),
        *[(f"{n} random bytes", rng.bytes(n)) for n in (1, 7, 64, 4096)],
        ("truncated pull request", pull[:-1]),
        ("half a submit request", submit[: len(submit) // 2]),
        ("truncated result (inside an array)", result[:-20]),
        ("trailing bytes", pull + b"\x00"),
        ("wrong schema version", pack({**pull_fields, "schema_version": 2})),
        ("schema version as a string", pack({**pull_fields, "schema_version": "1"})),
        ("missing schema version", pack({k: v for k, v in pull_fields.items() if k != "schema_version"})),
        ("unknown message type", pack({"schema_version": 1, "type": "launch_missiles", "target": "moon"})),
        ("missing message type", pack({"schema_version": 1, "worker": "intruder"})),
        ("not a map", pack([1, 2, 3])),
        ("nil", pack(None)),
        ("huge declared array", pack(result_fields(fitness=array("float64", [2**40], b"")))),
        ("huge declared 2-d array", pack(batch_fields(genomes=array("float64", [2**31, 2**31], b"\x00" * 8)))),
        ("array of too many dimensions", pack(batch_fields(genomes=array("float64", [1] * 9, b"\x00" * 8)))),
        ("negative dimension", pack(result_fields(fitness=array("float64", [-1], b"")))),
        ("msgpack array header of 2^32-1 items", b"\xdd\xff\xff\xff\xff"),
        ("msgpack map header of 2^32-1 pairs", b"\xdf\xff\xff\xff\xff"),
        ("msgpack bin header of 4 GiB", b"\xc6\xff\xff\xff\xff\x00"),
        ("nested 100,000 deep", b"\x91" * 100_000 + b"\xc0"),
        ("nested 40 deep inside a message", pack({**pull_fields, "extra": deep})),
        ("array bytes do not match its shape", pack(result_fields(fitness=array("float64", [3], b"\x00" * 16)))),
        ("array of a disallowed dtype", pack(result_fields(fitness=array("object", [3], b"\x00" * 24)))),
        ("array dtype float32", pack(result_fields(fitness=array("float32", [3], b"\x00" * 12)))),
        ("malformed array header", pack(result_fields(fitness=msgpack.ExtType(codec.ARRAY_EXT_CODE, b"\xc1")))),
        ("unknown ext type", pack(result_fields(fitness=msgpack.ExtType(42, b"boom")))),
        ("timestamp ext", pack(result_fields(fitness=msgpack.Timestamp(0, 0)))),
        ("result rows disagree", pack(result_fields(steps=i64([1, 2])))),
        ("NaN fitness in a result", pack(result_fields(fitness=f64([1.0, np.nan, 3.0])))),
        ("+inf fitness in a result", pack(result_fields(fitness=f64([np.inf, 1.0, 1.0])))),
        ("negative steps", pack(result_fields(steps=i64([-1, 0, 0])))),
        ("result arrays as lists", pack(result_fields(fitness=[1.0, 2.0, 3.0]))),
        ("NaN genomes in a batch (a message of the wrong direction)", pack(batch_fields())),
        ("batch with mis-shaped starts", pack(batch_fields(starts=f64(np.zeros((3, 4)))))),
        ("worker id with a key separator", pack({**pull_fields, "worker": "../../workers/x"})),
        ("worker id with a wildcard", pack({**pull_fields, "worker": "**"})),
        ("worker id of 10,000 characters", pack({**pull_fields, "worker": "w" * 10_000})),
        ("capacity 0", pack({**pull_fields, "capacity": 0})),
        ("capacity 2^64-1", pack({**pull_fields, "capacity": 2**64 - 1})),
        ("capacity as a float", pack({**pull_fields, "capacity": 8.0})),
        ("extra field", pack({**pull_fields, "admin": True})),
        ("invalid UTF-8 string", pack({**pull_fields, "worker": b"\xff\xfe"}).replace(b"\xc4\x02\xff\xfe",
                                                                                   b"\xa2\xff\xfe")),
        ("a valid message no coordinator key takes", codec.encode(NoWork(retry_after_s=0.1))),
        ("an ErrorReply sent as a request", codec.encode(ErrorReply(code="x", message="y"))),
    ]
    return out


def decode_reply(reply):
    """('ok', message or undecodable bytes) or ('err', bytes) of one Zenoh reply."""
    if reply.ok is None:
        return "err", reply.err.payload.to_bytes()
    raw = reply.ok.payload.to_bytes()
    try:
        return "ok", codec.decode(raw)
    except codec.CodecError:
        return "ok", raw


def ask(session, key: str, payload: bytes | None, timeout: float = 10.0):
    """One query, as workers and clients send them (default consolidation): every reply, decoded, once the query
    is final (every queryable done) or timed out."""
    return [decode_reply(r) for r in session.get(key, payload=payload, timeout=timeout)]


def first_reply(session, key: str, payload: bytes | None, timeout: float = 10.0):
    """One query without consolidation: its first reply as it arrives (None if there is none), not waiting for
    the query to be final (see test_a_refused_message_is_answered_at_once)."""
    for r in session.get(key, payload=payload, timeout=timeout, consolidation=zenoh.ConsolidationMode.NONE):
        return decode_reply(r)
    return "none", None


def refusal(reply) -> str | None:
    """None if ``reply`` (a first_reply) is a refusing answer, else what is wrong with it."""
    kind, msg = reply
    if kind == "none":
        return "no reply"
    if kind != "ok":
        return f"a Zenoh error reply {msg[:200]!r}, not an ErrorReply"
    if isinstance(msg, ErrorReply):
        return None if msg.code != "internal" else f"an internal error (a handler raised): {msg.message}"
    if isinstance(msg, Ack) and not msg.accepted:
        return None
    return f"accepted: {msg!r}"[:300]


@pytest.mark.slow
def test_hostile_payloads_get_refusals_and_the_coordinator_keeps_serving(bus, reference):
    (port,) = free_ports(1)
    db = bus.dir / "coordinator.sqlite"
    # the intruder's batch comes back only when its lease runs out; a real worker's batches are sized to take
    # 0.05 s, so a 5 s lease expires one of them only at a 100-fold slowdown (and one evaluated twice counts once)
    coordinator = bus.coordinator(listen=port, db=db, lease=5)
    bus.wait_coordinator(port)
    s = bus.session(connect=port)
    keys = Keys(bus.namespace)
    wait_for(lambda: ask(s, keys.status, codec.encode(StatusRequest())), 30, "the raw session to reach the coordinator")
    targets = {"submit": keys.submit, "status": keys.status, "work": keys.work, "result": keys.result,
               "summary": keys.summary("no-such-experiment")}

    failures = []
    for name, payload in hostile_payloads():
        for target, key in targets.items():
            if target == "status" and payload == b"":
                continue  # an empty status query is a plain "status of everything" (checked below)
            why = refusal(first_reply(s, key, payload))
            if why:
                failures.append(f"{name} -> {target}: {why}")
    # one message over the 64 MiB limit, on the two keys that take arrays
    for target in ("work", "result"):
        why = refusal(first_reply(s, targets[target], b"\x00" * (codec.MAX_MESSAGE_BYTES + 1), timeout=30))
        if why:
            failures.append(f"65 MiB message -> {target}: {why}")

    # well-formed messages the coordinator must still refuse
    spec = SMALL_SPEC.model_dump(mode="json")
    spec["budget"] = {"evalutions": 10}
    misspelt = pack({"schema_version": 1, "type": "submit_request", "spec": spec})
    kind, reply = first_reply(s, keys.submit, misspelt)
    if not (isinstance(reply, ErrorReply) and reply.code == "invalid_spec" and "evalutions" in (reply.field or "")):
        failures.append(f"misspelt spec field -> submit: {reply!r}")
    for eid in ("no-such-experiment", "UPPER", "x" * 500):
        request = pack({"schema_version": 1, "type": "status_request", "experiment": eid})
        kind, reply = first_reply(s, keys.status, request)
        if refusal((kind, reply)):
            failures.append(f"status of unknown experiment {eid[:20]!r}: {reply!r}")
    for eid in ("UPPER", "a.b", "%00", "x" * 500):
        if why := refusal(first_reply(s, f"{keys.prefix}/exp/{eid}/summary", None)):
            failures.append(f"summary of unknown experiment {eid[:20]!r}: {why}")
    kind, reply = first_reply(s, keys.result, codec.encode(Result(
        batch="feedfacefeedface", worker="intruder", results_version=RESULTS_VERSION, fitness=np.array([1.0]),
        steps=np.array([1]), status=np.array([0]), reasons=[None])))
    if not (isinstance(reply, Ack) and not reply.accepted and "unknown batch" in (reply.reason or "")):
        failures.append(f"result for an unknown batch id: {reply!r}")
    kind, reply = first_reply(s, keys.status, None)
    if not isinstance(reply, StatusReply):
        failures.append(f"empty status query: {reply!r}")

    # a real batch, leased to the intruder, answered wrongly in every way: refused, and then abandoned
    eid = bus.client(port).submit(load_spec(reference.spec))
    pull = codec.encode(pull_request("intruder", 3))
    lease = wait_for(lambda: isinstance(r := first_reply(s, keys.work, pull)[1], Batch) and r, 30,
                     "a batch for the intruder")
    n = lease.size
    good = dict(batch=lease.batch, worker="intruder", results_version=RESULTS_VERSION, fitness=np.zeros(n),
                steps=np.zeros(n, np.int64), status=np.zeros(n, np.int64), reasons=[None] * n)
    other_code = {"results_version": RESULTS_VERSION + 1}
    kind, reply = first_reply(s, keys.work, codec.encode(PullRequest(worker="newer", capacity=3, **other_code)))
    if not (isinstance(reply, ErrorReply) and reply.code == "results_version"
            and f"results version {RESULTS_VERSION + 1}" in reply.message):
        failures.append(f"a pull from code of another results version: {reply!r}")
    wrong = {
        "from code of another results version": {**good, **other_code},
        "one row too many": {**good, "fitness": np.zeros(n + 1), "steps": np.zeros(n + 1, np.int64),
                             "status": np.zeros(n + 1, np.int64), "reasons": [None] * (n + 1)},
        "from another worker": {**good, "worker": "someone-else"},
    }
    for name, fields in wrong.items():
        kind, reply = first_reply(s, keys.result, codec.encode(Result(**fields)))
        if not (isinstance(reply, Ack) and not reply.accepted):
            failures.append(f"{name} -> result for a live batch: {reply!r}")
    raw = {**result_fields(batch=lease.batch, fitness=f64([np.nan] * n), steps=i64([0] * n),
                           status=i64([0] * n), reasons=[None] * n)}
    for name, fields in {"NaN fitness": raw, "wrong reasons": {**raw, "fitness": f64([0.0] * n),
                                                               "reasons": [1] * n}}.items():
        if why := refusal(first_reply(s, keys.result, pack(fields))):
            failures.append(f"{name} -> result for a live batch: {why}")

    assert not failures, "\n".join(failures)
    assert coordinator.alive
    assert "Traceback" not in coordinator.stderr() and "crashed" not in coordinator.stderr()

    # the intruder's lease runs out; a real worker does all the work, and the result is the reference's
    bus.worker(port)
    summary = bus.watch(port, eid)
    assert summary["runs"] == reference.runs
    assert store_status(db, eid) == "done" and store_evaluations(db, eid) == reference.evaluations
    assert "Traceback" not in coordinator.stderr() and "crashed" not in coordinator.stderr()


def test_a_worker_answers_bad_batches_with_minus_inf_and_keeps_serving(bus):
    """A fake coordinator (queryables in the test) hands a real ``grn worker`` bad batches and garbage."""
    from coordinator.experiment import setup
    from workers.evaluate import evaluate

    (port,) = free_ports(1)
    s = bus.session(listen=port)
    keys = Keys(bus.namespace)
    task, model = setup(SMALL_SPEC)
    g = model.random(np.random.default_rng(3), 4)
    indices = np.arange(4, dtype=np.int64)
    starts = task.starts(SMALL_SPEC.seed, 0, indices)
    nan_g = g.copy()
    nan_g[1, 0] = np.nan
    plant, imro = SMALL_SPEC.plant.model_dump(mode="json"), SMALL_SPEC.model.model_dump(mode="json")

    def batch(bid: str, **over) -> bytes:
        d = dict(batch=bid, experiment="fake", run=0, generation=0, plant=plant, model=imro, genomes=g,
                 starts=starts, indices=indices, lease_s=30.0)
        d.update(over)
        return codec.encode(Batch(**d))

    handouts = queue.Queue()
    for item in [
        batch("bogus-plant", plant={"name": "warp-drive", "warp": 9}),
        b"\xc1 not msgpack at all",
        codec.encode(ErrorReply(code="internal", message="the fake coordinator is having a bad day")),
        batch("bogus-model", model={"name": "imro", "state_size": "eight"}),
        batch("nan-genome", genomes=nan_g),
        batch("wrong-width", genomes=np.zeros((4, 3))),
        batch("wrong-starts", starts=np.zeros((4, 1))),
        pack(batch_fields(batch="undecodable-batch", genomes=array("float64", [4, 3], b"\x00"))),
        batch("good"),
    ]:
        handouts.put(item)
    results: queue.Queue = queue.Queue()

    def on_work(query) -> None:
        try:
            payload = handouts.get_nowait()
        except queue.Empty:
            payload = codec.encode(NoWork(retry_after_s=0.1))
        query.reply(query.key_expr, payload)

    def on_result(query) -> None:
        try:
            msg = codec.decode(query.payload.to_bytes(), Result)
        except codec.CodecError as exc:
            results.put(exc)
            query.reply(query.key_expr, codec.encode(ErrorReply(code="bad_message", message=str(exc))))
            return
        results.put(msg)
        query.reply(query.key_expr, codec.encode(Ack(batch=msg.batch, accepted=True)))

    # a worker pulls only while it sees the coordinator's liveliness token
    decls = [s.declare_queryable(keys.work, on_work), s.declare_queryable(keys.result, on_result),
             s.liveliness().declare_token(keys.coordinator_token)]
    worker = bus.worker(port)
    got: dict[str, Result] = {}
    expected = {"bogus-plant", "bogus-model", "nan-genome", "wrong-width", "wrong-starts", "good"}

    def collect() -> bool:
        while True:
            try:
                item = results.get_nowait()
            except queue.Empty:
                return expected <= set(got)
            assert isinstance(item, Result), f"the worker sent an invalid Result: {item}"
            got[item.batch] = item
    try:
        wait_for(collect, 60, "the worker's results for every batch", diagnostics=bus.diagnostics)
    finally:
        for d in decls:
            d.undeclare()

    for bid in ("bogus-plant", "bogus-model", "wrong-width", "wrong-starts"):
        r = got[bid]
        assert r.worker and np.isneginf(r.fitness).all() and len(r.fitness) == 4, (bid, r)
        assert all(reason and reason.startswith("batch refused") for reason in r.reasons), (bid, r.reasons)
        assert (r.status == STATUS_REFUSED).all(), (bid, r.status)   # not the plant's non-finite-state code
    assert "plant" in got["bogus-plant"].reasons[0] and "state_size" in got["bogus-model"].reasons[0]
    want = evaluate(task, model, g, starts)
    nan = got["nan-genome"]
    assert np.isneginf(nan.fitness[1]) and nan.reasons[1]
    np.testing.assert_array_equal(np.delete(nan.fitness, 1), np.delete(want.fitness, 1))
    np.testing.assert_array_equal(got["good"].fitness, want.fitness)
    np.testing.assert_array_equal(got["good"].steps, want.steps)
    assert got["good"].reasons == [None] * 4
    assert "undecodable-batch" not in got, "a batch that does not decode has no id to answer"
    assert worker.alive
    err = worker.stderr()
    assert re.search(r"undecodable reply|error reply", err), err[-2000:]
    assert "Traceback" not in err


@pytest.mark.slow
def test_a_spec_that_cannot_be_built_is_refused_and_the_coordinator_keeps_serving(bus, reference):
    """A spec can validate yet not build (IMRO with fewer state positions than the plant has inputs): a
    submit of it is refused, and one left 'running' in the store (by an older coordinator) is marked failed
    on resume instead of stopping the coordinator's loop."""
    from coordinator.store import Store, experiment_id
    (port,) = free_ports(1)
    db = bus.dir / "coordinator.sqlite"
    bad = bus.dir / "unbuildable.toml"
    bad.write_text(SPEC_TOML.replace('name = "double-pole"\nvelocities = true', 'name = "mountain-car"')
                   .replace('name = "imro"', 'name = "imro"\nstate_size = 1'))
    store = Store(db)
    store.begin(load_spec(bad))  # left running, as by a coordinator that accepted it and died
    store.close()
    poisoned = experiment_id(load_spec(bad))
    coordinator = bus.coordinator(listen=port, db=db)
    bus.wait_coordinator(port)
    wait_for(lambda: store_status(db, poisoned) == "failed", 30, "the unbuildable stored experiment to fail",
             diagnostics=bus.diagnostics)
    res = bus.grn("submit", str(bad), "--connect", endpoint(port))
    assert res.returncode == 2 and ("state_size" in res.stderr or "inputs" in res.stderr), res
    bus.worker(port)
    summary = bus.watch(port, bus.submit(port, reference.spec))
    assert summary["runs"] == reference.runs
    assert "crashed" not in coordinator.stderr()


def test_a_puller_without_a_token_is_not_counted_as_a_worker_forever(bus, reference):
    (port,) = free_ports(1)
    bus.coordinator(listen=port)
    bus.wait_coordinator(port)
    client = bus.client(port)
    eid = client.submit(load_spec(reference.spec))
    s = bus.session(connect=port)
    keys = Keys(bus.namespace)
    for i in range(5):
        ask(s, keys.work, codec.encode(pull_request(f"ghost-{i}", 1)))
    s.close()
    bus.sessions.remove(s)
    # the ghosts hold leases that expire (default lease 30 s): not waited for; they never had a token
    st = wait_for(lambda: bus.status(client, eid), 10, "a status reply")
    assert st.workers == 0, f"{st.workers} workers counted, none alive"


def test_a_refused_message_is_answered_at_once(bus):
    (port,) = free_ports(1)
    bus.coordinator(listen=port)
    bus.wait_coordinator(port)
    s = bus.session(connect=port)
    keys = Keys(bus.namespace)
    wait_for(lambda: ask(s, keys.status, codec.encode(StatusRequest())), 30, "the raw session to reach the coordinator")
    # a query the coordinator does not finish waits out its whole timeout (60 s); ending in under half of it,
    # however loaded the machine, is the coordinator's reply making the query final
    t0 = time.monotonic()
    replies = ask(s, keys.result, pack(result_fields(fitness=f64([1.0, np.nan, 3.0]))), timeout=60)
    took = time.monotonic() - t0
    assert [k for k, _ in replies] == ["ok"] and isinstance(replies[0][1], ErrorReply)
    assert took < 30, f"the refusal took {took:.1f} s to be final"


def watch_garbage(eid: str) -> list[tuple[str, bytes]]:
    """(key, payload) of messages any session may publish where `grn watch` listens: none may end, stop or
    change what the watch shows. "progress" and "events" name the experiment's two keys."""
    from protocol.messages import Event
    forged = {"experiment": eid, "runs": [{"run": 0, "solved": True, "best_fitness": 1e9}], "forged": True}
    progress = {"schema_version": 1, "type": "progress", "experiment": eid, "run": 0, "generation": 1,
                "evaluations": 25, "best_fitness": 5.0, "solved": False, "layers": []}
    out = [(key, payload) for key in ("progress", "events") for _, payload in hostile_payloads()[:12]]
    return out + [
        ("events", codec.encode(Event(experiment=eid, kind="experiment_done", run=None, data=forged))),
        ("events", codec.encode(Event(experiment=eid, kind="experiment_failed", run=None, data=forged))),
        ("events", pack({"schema_version": 1, "type": "event", "experiment": eid, "kind": "self_destruct"})),
        ("events", codec.encode(Event(experiment="someone-else", kind="run_done", run=0, data=forged))),
        ("events", codec.encode(StatusRequest())),
        ("progress", pack({**progress, "best_fitness": float("nan")})),
        ("progress", pack({**progress, "generation": -1})),
        ("progress", pack({**progress, "experiment": "someone-else"})),
        ("progress", codec.encode(Ack(batch="x", accepted=True))),
    ]


@pytest.mark.slow
def test_watch_ignores_forged_and_garbage_messages_and_shows_the_real_progress(bus):
    """Garbage and forged messages (an experiment_done or experiment_failed from another session) on the keys
    `grn watch` follows: the watch goes on, prints none of them, and ends with the coordinator's real summary."""
    from coordinator.experiment import run_one
    from protocol.messages import Event, Progress
    from workers.evaluate import evaluate
    (port,) = free_ports(1)
    bus.coordinator(listen=port)
    bus.wait_coordinator(port)
    eid = bus.client(port).submit(SMALL_SPEC)           # no worker yet: it stays running
    watcher = bus.start("watch", "watch", eid, "--json", "--connect", endpoint(port))
    s = bus.session(connect=port)
    keys = Keys(bus.namespace)
    pubs = {"progress": s.declare_publisher(keys.progress(eid)), "events": s.declare_publisher(keys.events(eid))}
    for name, pub in pubs.items():
        wait_for(lambda: pub.matching_status.matching, 30, f"the watcher to subscribe to {name}",
                 diagnostics=bus.diagnostics)
    for key, payload in watch_garbage(eid):
        pubs[key].put(payload)
    # one well-formed message last on each key (a publisher's puts arrive in order): once the watch prints both,
    # it has read every message before them
    pubs["progress"].put(codec.encode(Progress(experiment=eid, run=0, generation=424242, evaluations=0,
                                               best_fitness=-np.inf, solved=False)))
    pubs["events"].put(codec.encode(Event(experiment=eid, kind="run_solved", run=0, data={"marker": 424242})))
    wait_for(lambda: watcher.stdout().count("424242") == 2 or not watcher.alive, 30,
             "the watch to print the two marker messages", diagnostics=bus.diagnostics)
    assert watcher.alive, f"grn watch ended on a hostile message:\n{watcher.tail()}"
    for pub in pubs.values():
        pub.undeclare()
    printed = [json.loads(line) for line in watcher.stdout().splitlines()]
    assert len(printed) == 2 and "forged" not in watcher.stdout(), printed

    worker = bus.worker(port)
    # the warm-up loads the compiled kernels (a few minutes to compile them on a cold cache and a loaded machine)
    wait_for(lambda: "warmed up" in worker.stderr() or not worker.alive, 300, "the worker to warm up",
             diagnostics=bus.diagnostics)
    assert watcher.wait(120) == 0, watcher.tail()
    printed = [json.loads(line) for line in watcher.stdout().splitlines()]
    real = [m for m in printed[2:-1] if m.get("type") == "progress"]
    assert real and all(m["experiment"] == eid and m["generation"] < 10 for m in real), printed
    want = run_one(SMALL_SPEC, 0, evaluate).summary()
    assert printed[-1]["experiment"] == eid and printed[-1]["runs"] == [json.loads(json.dumps(want))]
    assert "Traceback" not in watcher.stderr(), watcher.stderr()


@pytest.mark.slow
def test_an_environment_a_worker_cannot_make_fails_the_experiment_with_its_reason(bus, reference):
    """The client and the coordinator's host allow a module the worker's operator does not: the worker refuses
    the batch (its reason in one line) and keeps serving; the experiment ends `failed` with that reason, shown by
    `grn watch`, `grn list` and `grn report`, and is never re-queued; the next experiment runs as usual."""
    (port,) = free_ports(1)
    db = bus.dir / "coordinator.sqlite"
    spec = bus.dir / "cartpole.toml"
    spec.write_text('title = "not here"\nruns = 2\nseed = 1\n[plant]\nname = "gymnasium"\n'
                    'id = "gymnasium.envs.classic_control:CartPoleEnv"\nobs_scale = [0, 3, 0, 3]\n'
                    'max_episode_steps = 50\n[model]\nname = "imro"\n[budget]\nevaluations = 200\n')
    allow = ("--allow-import", "gymnasium.envs.classic_control")
    bus.coordinator(listen=port, db=db, extra=allow)
    bus.wait_coordinator(port)
    worker = bus.worker(port)
    eid = bus.submit(port, spec, *allow)
    res = bus.grn("watch", eid, "--connect", endpoint(port), timeout=120)
    reason = ("importing module 'gymnasium.envs.classic_control' is not allowed on this host (its operator allows "
              "it with --allow-import gymnasium.envs.classic_control")
    last = res.stderr.strip().splitlines()[-1]   # after the plain progress lines: the reason, in one line
    assert res.returncode == 1 and last.startswith(f"experiment {eid} failed: batch refused: ") and reason in last, res
    assert store_status(db, eid) == "failed"
    def grn(*args: str) -> str:   # the commands that read the store (no bus, no namespace)
        return subprocess.run([sys.executable, "-m", "grn.cli", *args, "--db", str(db)], capture_output=True,
                              text=True, timeout=120, env=bus.env).stdout
    assert f"{eid}\tfailed\t" in grn("list") and reason in grn("list")
    report = grn("report", eid)
    assert f"experiment {eid} failed: " in report and reason in report
    summary = bus.watch(port, bus.submit(port, reference.spec))   # the worker kept serving
    assert summary["runs"] == reference.runs and worker.alive
