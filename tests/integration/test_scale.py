"""Many workers against one coordinator: 32 simulated workers (workers.simulated: the real protocol over Zenoh,
the evaluation a modelled compute time) in two processes serve one experiment; its runs are the in-process runs
with the same modelled evaluation, and every simulated worker got work. The measured version, with queue length,
idle time per worker and the coordinator's CPU share, is benchmarks/scaling.py."""
from __future__ import annotations

import json
import signal
import sys

import pytest

from coordinator.experiment import run_one
from coordinator.service import Coordinator
from grn.client import Client
from protocol.bus import BusOptions
from protocol.spec import parse_spec
from tests.integration.conftest import Proc, endpoint, free_ports, wait_for
from workers.simulated import modelled_evaluate

pytestmark = pytest.mark.integration

WORKERS_PER_PROCESS = 16
SPEC = parse_spec({"title": "scale", "plant": {"name": "pattern", "pattern": 1}, "model": {"name": "imro"},
                   "runs": 16, "seed": 3, "budget": {"evaluations": 400, "stop_at_success": False}})


def test_32_simulated_workers_all_get_work_and_the_runs_are_the_in_process_runs(bus):
    ep = endpoint(free_ports(1)[0])
    coordinator = Coordinator(BusOptions(listen=(ep,), namespace=bus.namespace), str(bus.dir / "c.sqlite"),
                              resume_unfinished=False).start()
    try:
        sims = [Proc(f"sim-{k}", [sys.executable, "-m", "workers.simulated", "--connect", ep, "--namespace",
                                  bus.namespace, "--workers", str(WORKERS_PER_PROCESS), "--row-cost-s", "0.002",
                                  "--prefix", f"sim{k}"], bus.dir, bus.env) for k in range(2)]
        bus.procs.extend(sims)
        wait_for(lambda: len(coordinator.workers) == 2 * WORKERS_PER_PROCESS, 60, "32 simulated workers to announce",
                 diagnostics=bus.diagnostics)
        client = Client(BusOptions(mode="client", connect=(ep,), namespace=bus.namespace))
        bus.clients.append(client)
        eid = client.submit(SPEC, retries=20)
        summary = wait_for(lambda: client.summary(eid), 120, "the experiment's summary", diagnostics=bus.diagnostics)
    finally:
        for p in bus.procs:
            p.send(signal.SIGTERM)
        coordinator.stop()
    reference = [run_one(SPEC, run, modelled_evaluate).summary() for run in range(SPEC.runs)]
    assert summary["runs"] == reference
    stats = []
    for p in sims:
        p.wait(30)
        stats += json.loads(p.stdout().strip().splitlines()[-1])
    assert len(stats) == 2 * WORKERS_PER_PROCESS
    assert all(s["batches"] >= 1 for s in stats), [s["batches"] for s in stats]
    assert sum(s["rows"] for s in stats) == coordinator.experiments[eid].simulated
