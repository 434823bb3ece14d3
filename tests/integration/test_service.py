"""The distributed service end to end: router, coordinator, workers and client commands as separate processes.

Every experiment test runs the reference spec over the bus and checks the ``runs`` of ``grn watch --json``'s
summary are those of the in-process run, field for field, whatever happens on the way: more workers, killed
or hung workers, a killed and restarted coordinator, a worker joining late, the compose file's commands on a
site (mutual TLS, each role's rights enforced by the router).
"""
from __future__ import annotations

import json
import re
import signal
import time

import pytest

from tests.integration.conftest import (
    compose_argv,
    endpoint,
    free_ports,
    make_site,
    query_store,
    store_evaluations,
    store_status,
    wait_for,
)

pytestmark = pytest.mark.integration


def check_store(db, ref, eid) -> None:
    """The coordinator's store holds the experiment as done, with every run's evaluations those of the
    reference (nothing lost, nothing counted twice) and no checkpoint left."""
    assert store_status(db, eid) == "done"
    assert store_evaluations(db, eid) == ref.evaluations
    assert query_store(db, "SELECT count(*) FROM checkpoints WHERE experiment = ?", eid) == [(0,)]


@pytest.mark.slow
@pytest.mark.parametrize("workers", [1, 3])
def test_results_do_not_depend_on_the_number_of_workers(bus, reference, workers):
    (port,) = free_ports(1)
    db = bus.dir / "coordinator.sqlite"
    bus.coordinator(listen=port, db=db)
    bus.wait_coordinator(port)
    for i in range(workers):
        bus.worker(port, name=f"worker{i}")
    eid = bus.submit(port, reference.spec)
    assert eid == reference.eid
    summary = bus.watch(port, eid)
    assert summary["experiment"] == eid
    assert summary["runs"] == reference.runs
    check_store(db, reference, eid)
    client = bus.client(port)
    st = bus.status(client, eid)
    assert (st.state, st.runs_done, st.rows_simulated) == ("done", 4, reference.simulated)


def running(bus, client, eid, **at_least):
    """A condition: the coordinator reports ``eid`` running with every given counter >= its value."""
    def check():
        st = bus.status(client, eid)
        if st is None or st.state != "running":
            return None
        return st if all(getattr(st, k) >= v for k, v in at_least.items()) else None
    return check


# a worker's --verbose log: a line when it receives a batch, another when it has evaluated it (then it delivers)
RECEIVED = re.compile(r"batch (\S+): \d+ rows of run \d+ of (\S+)")


def worker_id(bus, proc) -> str:
    """The id a worker announced itself with (its log's warm-up line)."""
    found = wait_for(lambda: re.search(r"worker (\S+) warmed up", proc.stderr()), 60, f"{proc.name} to warm up",
                     diagnostics=bus.diagnostics)
    return found.group(1)


def stop_holding_a_batch(bus, proc, timeout: float = 60) -> str:
    """SIGSTOP ``proc`` while it holds a batch whose result it has not sent: just after its log says it received
    one. If the stopped worker's log says that batch is evaluated already (its result may be on the way), it is
    let go on (SIGCONT) until the next. Returns the id of the batch it holds."""
    deadline = time.monotonic() + timeout
    while True:
        seen = len(RECEIVED.findall(proc.stderr()))
        wait_for(lambda: len(RECEIVED.findall(proc.stderr())) > seen, max(deadline - time.monotonic(), 0.1),
                 f"{proc.name} to receive a batch", interval=0.005, diagnostics=bus.diagnostics)
        proc.sigstop()
        log = proc.stderr()
        batch = RECEIVED.findall(log)[-1][0]
        if f"batch {batch} evaluated" not in log:
            return batch
        proc.sigcont()


@pytest.mark.slow
def test_killed_and_hung_workers_lose_and_double_count_nothing(bus, reference):
    (port,) = free_ports(1)
    db = bus.dir / "coordinator.sqlite"
    # the default 30 s lease: a live worker's batch never expires, however loaded the machine; the victims'
    # batches come back through their liveliness tokens (SIGKILL: at once; SIGSTOP: after the 2 s link lease)
    coordinator = bus.coordinator(listen=port, db=db)
    bus.wait_coordinator(port)
    killed, hung = bus.worker(port, name="killed"), bus.worker(port, name="hung")
    survivor = bus.worker(port, name="survivor")
    client = bus.client(port)
    eid = bus.submit(port, reference.spec)
    killed_id, hung_id = worker_id(bus, killed), worker_id(bus, hung)

    # the three workers are known and progress has been made, with most of the experiment still to do
    st = wait_for(running(bus, client, eid, workers=3, evaluations=1), 60, "progress with three workers",
                  diagnostics=bus.diagnostics)
    assert st.runs_done < 4
    # each victim is struck holding a batch it has not answered
    stop_holding_a_batch(bus, killed)
    killed.send(signal.SIGKILL)         # stopped, it never sends that result; its liveliness token goes at once
    killed.wait(10)
    stop_holding_a_batch(bus, hung)     # its token goes when its link lease (2 s) runs out
    for wid in (killed_id, hung_id):
        wait_for(lambda: f"worker {wid} left; 1 batches re-queued" in coordinator.stderr(), 30,
                 f"the coordinator to re-queue the batch of {wid}", diagnostics=bus.diagnostics)
    wait_for(lambda: bus.status(client, eid).state == "done", 120, "the experiment to end without the hung worker",
             diagnostics=bus.diagnostics)
    summary = bus.watch(port, eid)
    assert summary["runs"] == reference.runs
    check_store(db, reference, eid)
    st = bus.status(client, eid)
    # every generation's rows were delivered to the runs exactly once
    assert (st.state, st.runs_done, st.rows_simulated) == ("done", 4, reference.simulated)

    # the hung worker wakes up with a stale lease: its late result is refused ("result ... not accepted" in its
    # log), or the reply to the pull it was stopped in is lost; either way nothing changes. Then it goes back to
    # work: with the survivor gone, it alone runs a second experiment (so its stale exchange is over by then:
    # a worker does one thing at a time)
    hung.sigcont()
    survivor.kill()
    second = bus.dir / "second.toml"
    second.write_text('title = "after the wake-up"\nruns = 1\nseed = 9\n[plant]\nname = "single-pole"\n'
                      '[model]\nname = "imro"\n[budget]\nevaluations = 100\n')
    assert bus.watch(port, bus.submit(port, second))["run_count"] == 1
    check_store(db, reference, eid)
    assert bus.status(client, eid).rows_simulated == reference.simulated
    assert coordinator.alive and hung.alive and "Traceback" not in hung.stderr()


@pytest.mark.slow
def test_a_client_closes_cleanly_while_a_peer_hangs(bus):
    """A session that starts while a peer hangs tries to link to it; closing it then times out inside zenoh
    (~10 s): Client.close must still return quietly (`grn watch` prints its summary after closing)."""
    (port,) = free_ports(1)
    bus.coordinator(listen=port)
    bus.wait_coordinator(port)
    worker = bus.worker(port, extra=("--mode", "peer"))  # a peer: other peers link to it directly
    # the warm-up loads the compiled kernels (a few minutes to compile them on a cold cache and a loaded machine)
    wait_for(lambda: "warmed up" in worker.stderr(), 300, "the worker to start", diagnostics=bus.diagnostics)
    wait_for(lambda: len(list(bus.clients[0].session.info.peers_zid())) >= 2, 30, "the worker to be on the bus",
             diagnostics=bus.diagnostics)
    worker.sigstop()
    # a client that starts now learns of the hung worker (it is not expired for 2 s) and tries to link to it
    client = bus.client(port)
    assert client.status().experiments == []
    bus.clients.remove(client)
    t0 = time.monotonic()
    client.close()
    # zenoh gives up the link to the hung peer after about 10 s; 60 s tells a bounded close from a hang on a
    # loaded machine (a hung close would otherwise end only at the suite's 600 s timeout)
    assert time.monotonic() - t0 < 60


@pytest.mark.slow
def test_coordinator_killed_and_restarted_resumes_from_its_store(bus, reference):
    (port,) = free_ports(1)
    db = bus.dir / "coordinator.sqlite"
    first = bus.coordinator(listen=port, db=db, name="coordinator")
    bus.wait_coordinator(port)
    bus.worker(port, name="worker0")
    bus.worker(port, name="worker1")
    eid = bus.submit(port, reference.spec)

    def checkpoints() -> dict[int, int]:
        rows = query_store(db, "SELECT run, state FROM checkpoints WHERE experiment = ?", eid)
        return {run: json.loads(state)["generations"] for run, state in rows}

    # some generations are checkpointed, the experiment is far from over
    wait_for(lambda: len(checkpoints()) >= 2, 60, "two runs to checkpoint a generation",
             diagnostics=bus.diagnostics)
    # a watcher started before the crash follows the experiment through the restart to its summary
    watcher = bus.start("watch-across-restart", "watch", eid, "--json", "--connect", endpoint(port))
    wait_for(lambda: '"type": "progress"' in watcher.stdout() or '"type":"progress"' in watcher.stdout(), 60,
             "the watcher to see progress", diagnostics=bus.diagnostics)
    first.send(9)
    first.wait(10)
    assert store_status(db, eid) == "running"
    done = query_store(db, "SELECT count(*) FROM runs WHERE experiment = ?", eid)[0][0]
    assert done < 4
    saved = checkpoints()
    assert saved and max(saved.values()) >= 1

    second = bus.coordinator(listen=port, db=db, name="coordinator-restarted")
    wait_for(lambda: f"experiment {eid} resumed: {done} runs stored, {4 - done} to go" in second.stderr(), 30,
             "the restarted coordinator to resume the experiment", diagnostics=bus.diagnostics)
    summary = bus.watch(port, eid)
    assert summary["runs"] == reference.runs
    assert watcher.wait(60) == 0, watcher.tail()
    assert json.loads(watcher.stdout().splitlines()[-1])["runs"] == reference.runs
    check_store(db, reference, eid)
    # it went on from the checkpoints: fewer rows simulated since the restart than in a whole experiment
    st = bus.status(bus.client(port), eid)
    assert st.state == "done" and 0 < st.rows_simulated < reference.simulated
    # while the counters of the runs survive the restart: they end at the true totals
    assert st.evaluations == sum(reference.evaluations.values())
    assert st.solved == sum(r["solved"] for r in reference.runs)


@pytest.mark.slow
def test_a_worker_joining_mid_experiment_is_given_work(bus, reference):
    (port,) = free_ports(1)
    db = bus.dir / "coordinator.sqlite"
    bus.coordinator(listen=port, db=db)
    bus.wait_coordinator(port)
    bus.worker(port, name="first")
    client = bus.client(port)
    eid = bus.submit(port, reference.spec)
    wait_for(running(bus, client, eid, evaluations=1), 60, "progress with one worker", diagnostics=bus.diagnostics)

    late = bus.worker(port, name="late")
    # announced (so warmed up: the token is declared after the warm-up) while the experiment still runs
    joined = wait_for(lambda: (s := bus.status(client, eid)) and (s.workers == 2 or s.state == "done") and s, 60,
                      "the late worker to join", diagnostics=bus.diagnostics)
    assert joined.state == "running", "the experiment ended before the late worker joined: make the spec longer"
    summary = bus.watch(port, eid)
    assert summary["runs"] == reference.runs
    check_store(db, reference, eid)
    # the late worker's log names the batches of this experiment it received and evaluated
    batches = [b for b, e in RECEIVED.findall(late.stderr()) if e == eid]
    assert batches, f"the late worker was given no batch of {eid}:\n{late.tail()}"
    assert all(f"batch {b} evaluated" in late.stderr() for b in batches)


@pytest.mark.slow
def test_the_compose_files_commands_on_a_site_give_the_in_process_result(bus, reference):
    """router, coordinator and workers run the compose file's own commands on a site from `grn site init`
    (mounted at /site there; the router on 127.0.0.1); clients use the site's client certificate, as
    compose/README.md says. Mutual TLS and the router's access control change no result."""
    (router_port,) = free_ports(1)
    site = make_site(bus.dir / "site", router_port)
    db = bus.dir / "coordinator.sqlite"
    bus.wait_listening(bus.start("router", *compose_argv("router", router_port, site)))
    coordinator = bus.start("coordinator", *compose_argv("coordinator", router_port, site, db))
    assert "--listen" not in coordinator.argv and "--site" in coordinator.argv
    bus.start("worker", *compose_argv("worker", router_port, site))
    bus.start("worker", *compose_argv("worker", router_port, site))
    target, client = f"tls/localhost:{router_port}", ("--site", str(site))
    assert bus.wait_status(target, *client).startswith("no experiments")   # a fresh coordinator says so
    eid = bus.submit(target, reference.spec, *client)
    summary = bus.watch(target, eid, *client)
    assert summary["runs"] == reference.runs
    check_store(db, reference, eid)
    res = bus.grn("status", eid, "--connect", target, *client)
    assert res.returncode == 0, res.stderr
    fields = res.stdout.strip().split("\t")
    assert fields[:3] == [eid, "done", "runs 4/4"]
    assert f"evaluations {sum(reference.evaluations.values())}" in fields
    # plain TCP to the TLS port, and TLS without a certificate, reach no coordinator
    for flags in (("--connect", endpoint(router_port)), ("--connect", target, "--mode", "client")):
        res = bus.grn("status", eid, *flags, "--timeout", "3", timeout=30)
        assert res.returncode != 0 and eid not in res.stdout, (flags, res)


def test_a_coordinator_behind_a_router_is_reached_without_direct_links(bus):
    """The README's layout: a coordinator that only --connects to the router (peer mode, its default) and
    client commands in their default mode meet through the router even where no direct link between them is
    possible (other hosts, NAT, container networks: here no listener and no gossip on either)."""
    (port,) = free_ports(1)
    isolated = bus.dir / "isolated.json5"
    isolated.write_text("{ listen: { endpoints: [] }, scouting: { gossip: { enabled: false } } }")
    bus.wait_listening(bus.router(port))
    bus.coordinator(connect=port, extra=("--zenoh-config", str(isolated)))
    bus.wait_status(port, "--zenoh-config", str(isolated), timeout=30)
    spec = bus.dir / "routed.toml"
    spec.write_text('title = "routed"\nruns = 2\n[plant]\nname = "single-pole"\n[model]\nname = "imro"\n')
    eid = bus.submit(port, spec, "--zenoh-config", str(isolated))
    # the coordinator's own answer, field by field (no worker: nothing evaluated); "queued" until its loop admits it
    line = f"{eid}\trunning\truns 0/2\tsolved 0\tevaluations 0\tworkers 0\trouted"
    wait_for(lambda: bus.grn("status", eid, "--connect", endpoint(port), "--zenoh-config", str(isolated)).stdout
             == line + "\n", 30, f"`grn status` to print {line!r}", interval=0.2, diagnostics=bus.diagnostics)


def test_a_worker_started_before_its_coordinator_waits_for_it(bus):
    from protocol.spec import parse_spec
    (port,) = free_ports(1)
    worker = bus.worker(port)  # nothing listens on the port yet
    wait_for(lambda: "warmed up" in worker.stderr() or not worker.alive, 300, "the worker to warm up",
             diagnostics=bus.diagnostics)
    bus.coordinator(listen=port)
    bus.wait_coordinator(port)
    client = bus.client(port)
    eid = client.submit(parse_spec({"title": "early worker", "plant": {"name": "single-pole"},
                                    "model": {"name": "imro"}, "runs": 1, "seed": 5,
                                    "budget": {"evaluations": 50}}))
    wait_for(lambda: not worker.alive or ((st := bus.status(client, eid)) and st.state == "done"), 60,
             "the early worker to evaluate the experiment (or to die)", diagnostics=bus.diagnostics)
    assert worker.alive, worker.tail()


def test_a_client_that_cannot_reach_its_router_exits_2_with_a_message(bus):
    (port,) = free_ports(1)  # nothing listens there
    res = bus.grn("status", "--mode", "client", "--connect", endpoint(port), "--timeout", "3", timeout=30)
    assert res.returncode == 2 and "Traceback" not in res.stderr, res
    assert endpoint(port) in res.stderr and "within 3 s" in res.stderr and ".rs:" not in res.stderr, res


def test_submit_refuses_a_misspelt_spec_and_prints_only_the_id_of_a_valid_one(bus, reference):
    (port,) = free_ports(1)
    bus.coordinator(listen=port)
    bus.wait_coordinator(port)
    text = reference.spec.read_text()
    for wrong, right in (("evalutions = 3000", "evaluations = 3000"), ("velocites = true", "velocities = true")):
        bad = bus.dir / f"bad-{wrong.split()[0]}.toml"
        bad.write_text(text.replace(right, wrong))
        res = bus.grn("submit", str(bad), "--connect", endpoint(port))
        assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
        assert res.stdout == ""
        assert wrong.split()[0] in res.stderr
    res = bus.grn("submit", str(reference.spec), "--connect", endpoint(port))
    assert res.returncode == 0, res.stderr
    assert res.stdout == reference.eid + "\n"
    # the coordinator knows the valid experiment and nothing else
    status = bus.client(port).status()
    assert [e.experiment for e in status.experiments] == [reference.eid]


def test_watch_of_an_unknown_experiment_fails(bus):
    (port,) = free_ports(1)
    bus.coordinator(listen=port)
    bus.wait_coordinator(port)
    # it ends when the coordinator says it knows no such experiment; 60 s (a loaded machine's start-up included)
    # is half the 120 s a watch waits without any answer, so ending within it is the coordinator's answer
    res = bus.grn("watch", "no-such-experiment", "--json", "--connect", endpoint(port), timeout=60)
    assert res.returncode == 2 and not res.stdout
    assert res.stderr.strip().splitlines() == ["no experiment 'no-such-experiment'"], res.stderr


FGRN_SPEC = """title = "integration: stochastic FGRN under Bentley's GA"
runs = 3
seed = 5

[plant]
name = "single-pole"
success_steps = 5000

[model]
name = "fgrn"
input_range = "symmetric"
behavioural_ct_check = true

[search]
name = "fga"

[budget]
evaluations = 700
"""


@pytest.mark.slow
def test_a_stochastic_model_gives_the_same_runs_in_process_and_over_the_bus(tmp_path):
    """FGRN gene activation draws from per-evaluation streams (seed, run, evaluation index): two workers over
    Zenoh reproduce the in-process runs exactly, carried-over genomes re-evaluated with their own streams."""
    import os
    import subprocess
    import sys

    from tests.integration.conftest import REPO
    spec = tmp_path / "fgrn.toml"
    spec.write_text(FGRN_SPEC)
    env = {k: v for k, v in os.environ.items() if not k.startswith("GRN_")}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))
    out = {}
    for workers in (0, 2):
        run = subprocess.run([sys.executable, "-m", "grn.cli", "run", str(spec), "--workers", str(workers), "--json",
                              "--db", str(tmp_path / f"w{workers}.sqlite")],
                             capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
        assert run.returncode == 0, run.stderr
        out[workers] = json.loads(run.stdout.splitlines()[-1])
    assert out[0]["runs"] == out[2]["runs"]
    assert len({r["best_fitness"] for r in out[0]["runs"]}) > 1 or any(r["solved"] for r in out[0]["runs"])


def test_reproduce_submits_a_table_to_a_running_coordinator(bus, tmp_path):
    """`grn reproduce --connect`: every row of a table on a coordinator's workers gives the numbers of the local
    pool; with --resume a second call takes the finished rows from the coordinator's store, running nothing."""
    (port,) = free_ports(1)
    db = tmp_path / "coordinator.sqlite"
    bus.coordinator(listen=port, db=db)
    bus.wait_coordinator(port)
    bus.worker(port)
    bus.worker(port)
    table = ("reproduce", "7.1", "--only", "imrol", "--runs", "2")
    rows = lambda text: sorted(re.sub(r"\(`([^`]*)`[^)]*\)", r"\1", l) for l in text.splitlines()  # noqa: E731
                               if l.startswith("| 7.1 "))
    remote = bus.grn(*table, "--connect", endpoint(port), timeout=120)
    assert remote.returncode == 0, remote.stderr + bus.diagnostics()
    local = bus.grn(*table, "--db", str(tmp_path / "local.sqlite"), "--jobs", "1", timeout=120)
    assert local.returncode == 0, local.stderr
    assert len(rows(remote.stdout)) == 3 and rows(remote.stdout) == rows(local.stdout)
    again = bus.grn(*table, "--resume", "--connect", endpoint(port), timeout=60)
    assert again.returncode == 0, again.stderr
    assert again.stdout.count(", stored)") == 3 and rows(again.stdout) == rows(remote.stdout)
    assert query_store(db, "SELECT status, COUNT(*) FROM experiments GROUP BY status") == [("done", 3)]


@pytest.mark.slow
def test_reproduce_waits_through_a_coordinator_restart(bus, tmp_path):
    """A coordinator killed while `grn reproduce --connect` waits on its rows: restarted on the same store, it
    resumes them, and the waiting reproduce ends with the numbers of a local run."""
    (port,) = free_ports(1)
    db = tmp_path / "coordinator.sqlite"
    first = bus.coordinator(listen=port, db=db)
    bus.wait_coordinator(port)
    bus.worker(port)
    bus.worker(port)
    table = ("6.2", "--only", "imro-dpb", "--runs", "4")
    waiting = bus.start("reproduce", "reproduce", *table, "--connect", endpoint(port))
    wait_for(lambda: query_store(db, "SELECT count(*) FROM checkpoints")[0][0] >= 2 if db.exists() else False,
             60, "two runs to checkpoint a generation", diagnostics=bus.diagnostics)
    first.send(signal.SIGKILL)
    first.wait(10)
    assert query_store(db, "SELECT status FROM experiments") == [("running",)]
    bus.coordinator(listen=port, db=db, name="coordinator-restarted")
    assert waiting.wait(150) == 0, waiting.tail() + bus.diagnostics()
    local = bus.grn("reproduce", *table, "--db", str(tmp_path / "local.sqlite"), "--jobs", "2", timeout=150)
    rows = lambda text: [re.sub(r"\(`([^`]*)`[^)]*\)", r"\1", l) for l in text.splitlines()  # noqa: E731
                         if l.startswith("| 6.2 ")]
    assert len(rows(waiting.stdout())) == 1 and rows(waiting.stdout()) == rows(local.stdout)
