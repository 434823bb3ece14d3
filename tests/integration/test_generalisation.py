"""Generalisation grids over the bus: the Table 7.5 (single pole, Whitley's 625 states) and Table 7.7 (mountain
car, 10 x 10 states) specs, shrunk to seconds, give the same stored runs, grid records field for field (per-state
solved and steps included), in-process and over 1 or 2 workers, and with workers lost while they hold grid rows.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys

import pytest

from coordinator.experiment import run_one
from coordinator.store import Store
from protocol import codec
from protocol.keys import Keys
from protocol.messages import Ack, Batch
from protocol.spec import load_spec
from tests.integration.conftest import REPO, free_ports, wait_for
from workers.evaluate import evaluate, generalisation
from workers.service import _Setups, evaluate_batch, pull_request

pytestmark = pytest.mark.integration

THESIS = REPO / "examples" / "thesis"


def stored_runs(db, eid: str) -> list:
    store = Store(db, create=False)
    try:
        return store.runs(eid)
    finally:
        store.close()


def run_cli(tmp_path, spec, workers: int, *flags: str) -> tuple[str, list]:
    """``grn run SPEC --workers N --json`` on its own database; (experiment id, its stored runs)."""
    db = tmp_path / f"run-{workers}-{spec.stem}.sqlite"
    env = {k: v for k, v in os.environ.items() if not k.startswith("GRN_")}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))
    res = subprocess.run([sys.executable, "-m", "grn.cli", "run", str(spec), "--workers", str(workers), "--json",
                          "--db", str(db), *flags], capture_output=True, text=True, env=env, cwd=tmp_path,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    eid = json.loads(res.stdout.splitlines()[-1])["experiment"]
    return eid, stored_runs(db, eid)


@pytest.mark.slow
@pytest.mark.parametrize("slug, flags", [
    ("t7.5-imro-spb-bb", ("--runs", "3", "--set", "budget.evaluations=300")),
    ("t7.7-imro-mountain-car", ("--runs", "3", "--set", "budget.evaluations=200")),
])
def test_grid_records_are_the_same_in_process_and_over_one_or_two_workers(tmp_path, slug, flags):
    spec = THESIS / f"{slug}.toml"
    eid, local = run_cli(tmp_path, spec, 0, "--jobs", "1", *flags)
    assert len(local) == 3 and all(r.generalisation and len(r.generalisation["steps"]) ==
                                   r.generalisation["states"] for r in local)
    for workers in (1, 2):
        other, runs = run_cli(tmp_path, spec, workers, *flags)
        assert other == eid and runs == local, f"{workers} workers"


def pull_until_grid(session, keys: Keys, worker: str) -> Batch:
    """Serve as worker ``worker`` (evolution batches answered for real) until a grid batch is handed out; that
    one is kept, unanswered."""
    setups = _Setups()

    def next_grid():
        replies = list(session.get(keys.work, payload=codec.encode(pull_request(worker, 256)),
                                   timeout=10))
        msg = codec.decode(replies[0].ok.payload.to_bytes()) if replies and replies[0].ok is not None else None
        if not isinstance(msg, Batch):
            return None
        if msg.kind == "grid":
            return msg
        list(session.get(keys.result, payload=codec.encode(evaluate_batch(msg, setups, worker)), timeout=10))
        return None
    return wait_for(next_grid, 120, "a grid batch", interval=0.01)


@pytest.mark.slow
def test_workers_lost_with_grid_rows_in_hand_change_no_result(bus, tmp_path):
    """A worker whose liveliness token goes while it holds a grid batch has it re-queued; a real worker killed
    (SIGKILL) while the grids are being evaluated loses nothing; the runs are the in-process ones."""
    (port,) = free_ports(1)
    db = bus.dir / "coordinator.sqlite"
    coordinator = bus.coordinator(listen=port, db=db, lease=5)
    bus.wait_coordinator(port)
    # mountain car with long episodes and no stop at success: every run evolves to the same evaluation, then
    # all the grids (100 states x up to 20,000 steps each) are out at once
    spec_path = tmp_path / "grids.toml"
    spec_path.write_text((THESIS / "t7.7-imro-mountain-car.toml").read_text()
                         .replace("runs = 100", "runs = 6").replace("evaluations = 5000", "evaluations = 60")
                         .replace('name = "mountain-car"', 'name = "mountain-car"\nmax_steps = 20000'))
    spec = load_spec(spec_path)
    assert (spec.runs, spec.budget.evaluations, spec.plant.max_steps) == (6, 60, 20000)

    eid = bus.submit(port, spec_path)
    client = bus.client(port)

    # 1. a worker (this test's session) that vanishes holding a grid batch: its token goes, the batch is re-queued
    keys = Keys(bus.namespace)
    s = bus.session(connect=port)
    token = s.liveliness().declare_token(keys.worker_token("vanishing"))
    held = pull_until_grid(s, keys, "vanishing")
    assert held.experiment == eid and held.max_steps == 20000 and held.seeds.tolist() == held.indices.tolist()
    token.undeclare()
    wait_for(lambda: re.search(r"worker vanishing left; 1 batches re-queued", coordinator.stderr()), 30,
             "the coordinator to re-queue the vanished worker's grid batch", diagnostics=bus.diagnostics)
    assert bus.status(client, eid).runs_done == 0

    # 2. a real worker killed while it evaluates grids: after it stored one run's grid, before the last
    victim = bus.worker(port, name="victim")

    def serving_grids():
        st = bus.status(client, eid)
        return st is not None and 1 <= st.runs_done <= st.runs - 2
    wait_for(serving_grids, 120, "the victim to evaluate grids", interval=0.005, diagnostics=bus.diagnostics)
    victim.send(signal.SIGKILL)
    victim.wait(10)
    wait_for(lambda: re.search(r"worker (?!vanishing)\S+ left", coordinator.stderr()), 30,
             "the coordinator to see the victim go", diagnostics=bus.diagnostics)
    assert bus.status(client, eid).runs_done < spec.runs
    bus.worker(port, name="survivor")
    summary = bus.watch(port, eid)
    assert summary["run_count"] == spec.runs

    want = [run_one(spec, r, evaluate, generalisation) for r in range(spec.runs)]
    assert stored_runs(db, eid) == want
    # the vanished worker's answer, long after its rows were done by another, changes nothing
    late = codec.decode(list(s.get(keys.result, payload=codec.encode(evaluate_batch(held, _Setups(), "vanishing")),
                                   timeout=10))[0].ok.payload.to_bytes())
    assert isinstance(late, Ack) and not late.accepted
    assert coordinator.alive and "Traceback" not in coordinator.stderr()
