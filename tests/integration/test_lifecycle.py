"""``grn run`` stops cleanly on SIGINT / SIGTERM and ``--resume`` ends with the uninterrupted result; every process
of the project listens only on loopback unless told otherwise (read from the kernel's socket table)."""
from __future__ import annotations

import ipaddress
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from tests.integration.conftest import endpoint, free_ports, query_store, store_status, wait_for

# 10 IMRO double-pole runs of 3,000 evaluations: ~10 s of evaluation, so an interrupt lands between the first
# stored run and the last
LONG_SPEC = """\
title = "lifecycle dpb"
runs = 10
seed = 3

[plant]
name = "double-pole"

[model]
name = "imro"

[budget]
evaluations = 3000
"""

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def _grn(*args: str, cwd: Path, env: dict, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "grn.cli", *args], cwd=cwd, env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _env(bus) -> dict:
    return dict(bus.env)


def _stored_runs(db: Path) -> int:
    if not db.exists():
        return 0
    try:
        return query_store(db, "SELECT count(*) FROM runs")[0][0]
    except Exception:  # noqa: BLE001 - the table may not exist yet
        return 0


def _progressed(db: Path) -> bool:
    """A run stored or a generation checkpointed in ``db``: its workers are up and evaluating."""
    try:
        return _stored_runs(db) + query_store(db, "SELECT count(*) FROM checkpoints")[0][0] >= 1
    except Exception:  # noqa: BLE001 - not created yet
        return False


def _alive(procs: list[psutil.Process]) -> list[psutil.Process]:
    out = []
    for p in procs:
        try:
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                out.append(p)
        except psutil.NoSuchProcess:
            pass
    return out


@pytest.mark.parametrize("sig, workers", [(signal.SIGTERM, "2"), (signal.SIGINT, "0")])
def test_an_interrupted_run_stops_its_children_and_resumes_to_the_uninterrupted_result(bus, sig, workers):
    spec = bus.dir / "long.toml"
    spec.write_text(LONG_SPEC)
    db = bus.dir / "run.sqlite"
    env = _env(bus)
    # the uninterrupted reference, in this process's way: --workers 0, its own database
    reference = _grn("run", str(spec), "--workers", "0", "--jobs", "1", "--json", "--db", str(bus.dir / "ref.sqlite"),
                     cwd=bus.dir, env=env)
    run = _grn("run", str(spec), "--workers", workers, "--jobs", "2", "--db", str(db), cwd=bus.dir, env=env)
    try:
        wait_for(lambda: _stored_runs(db) >= 1 or run.poll() is not None, 120, "a first stored run")
        assert run.poll() is None, run.communicate()[1]
        descendants = psutil.Process(run.pid).children(recursive=True)
        assert len(descendants) >= 2
        run.send_signal(sig)
        t0 = time.monotonic()
        out, err = run.communicate(timeout=20)
        wait_for(lambda: not _alive(descendants), 5, "every child process to end")
        assert time.monotonic() - t0 < 10
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 128 + sig, err
    stored = _stored_runs(db)
    assert 1 <= stored < 10, "the interrupt should land mid-experiment"
    lines = err.strip().splitlines()
    assert "Traceback" not in err
    assert lines[-1].startswith(f"interrupted: {stored}/10 runs stored; `grn ") and lines[-1].endswith(
        "--resume` continues"), lines[-1]
    eid = query_store(db, "SELECT id FROM experiments")[0][0]
    assert store_status(db, eid) == "interrupted"
    listing = subprocess.run([sys.executable, "-m", "grn.cli", "list", "--db", str(db)], capture_output=True,
                             text=True, env=env, cwd=bus.dir)
    assert f"{eid}\tinterrupted\t{stored}/10 runs" in listing.stdout

    resumed = _grn("run", str(spec), "--workers", workers, "--jobs", "2", "--db", str(db), "--resume", "--json",
                   cwd=bus.dir, env=env)
    out, err = resumed.communicate(timeout=180)
    assert resumed.returncode == 0, err
    ref_out, ref_err = reference.communicate(timeout=180)
    assert reference.returncode == 0, ref_err
    assert json.loads(out.splitlines()[-1]) == json.loads(ref_out.splitlines()[-1])
    assert store_status(db, eid) == "done"


def _listeners(procs: list[psutil.Process]) -> dict[str, list[str]]:
    """Every TCP listening address of these processes (and their descendants), by process."""
    found: dict[str, list[str]] = {}
    for p in procs:
        for q in _alive([p, *p.children(recursive=True)]):
            try:
                conns = q.net_connections(kind="tcp")
            except psutil.NoSuchProcess:
                continue
            addrs = [f"{c.laddr.ip}:{c.laddr.port}" for c in conns if c.status == psutil.CONN_LISTEN]
            if addrs:
                found[f"{q.pid} {' '.join(q.cmdline()[2:5])}"] = addrs
    return found


def _non_loopback(found: dict[str, list[str]]) -> dict[str, list[str]]:
    return {k: [a for a in v if not ipaddress.ip_address(a.rsplit(":", 1)[0]).is_loopback]
            for k, v in found.items() if any(not ipaddress.ip_address(a.rsplit(":", 1)[0]).is_loopback for a in v)}


def test_no_process_listens_beyond_loopback_unless_told(bus):
    router_port, open_port = free_ports(2)
    spec = bus.dir / "long.toml"
    # minutes of work, so that every process is still up when its sockets are read (all are killed at the end)
    spec.write_text(LONG_SPEC.replace("runs = 10", "runs = 50").replace("evaluations = 3000", "evaluations = 10000"))
    # a site's processes with default listening: a router, a coordinator connected to it, a worker, a watcher
    router = bus.start("router", "router", "--listen", endpoint(router_port))
    bus.wait_listening(router)
    coordinator = bus.coordinator(connect=router_port)
    worker = bus.worker(router_port)
    bus.wait_status(router_port)
    eid = bus.submit(router_port, spec)
    watcher = bus.start("watch", "watch", eid, "--json", "--connect", endpoint(router_port))
    # a whole `grn run` with its private coordinator and workers, and a router with no flags at all
    run = _grn("run", str(spec), "--workers", "1", "--db", str(bus.dir / "run.sqlite"), cwd=bus.dir, env=_env(bus))
    plain = bus.start("plain-router", "router")     # no flags at all: the default endpoint
    # the positive control: a router told to listen on every interface, accepting an open network, does so
    told = bus.start("router-told", "router", "--listen", f"tcp/0.0.0.0:{open_port}", "--insecure")
    try:
        procs = [psutil.Process(p.pid) for p in (router, coordinator, worker, watcher, plain, told)]
        procs.append(psutil.Process(run.pid))
        wait_for(lambda: "progress" in watcher.stdout() and _progressed(bus.dir / "run.sqlite")
                 and "127.0.0.1:7447" in str(_listeners(procs)) and f":{open_port}" in str(_listeners(procs)),
                 240, "every process to be up (the run checkpointed a generation)", diagnostics=bus.diagnostics)
        assert run.poll() is None and psutil.Process(run.pid).children(), "the run ended before its sockets were read"
        found = _listeners(procs)
    finally:
        run.kill()
        run.communicate()
    told_key = next(k for k in found if k.startswith(f"{told.pid} "))
    assert f"0.0.0.0:{open_port}" in found.pop(told_key)
    assert not _non_loopback(found), f"listening beyond loopback: {_non_loopback(found)}"
    # the plain router took the default endpoint, the other one its own
    assert any(f"127.0.0.1:{router_port}" in v for v in found.values())
    assert plain.alive and coordinator.alive and worker.alive, bus.diagnostics()


def test_local_pool_processes_die_with_a_killed_parent(bus):
    """``--workers 0 --jobs 2``: a parent killed with SIGKILL (no handler runs) leaves no pool process behind."""
    spec = bus.dir / "long.toml"
    spec.write_text(LONG_SPEC)
    db = bus.dir / "killed.sqlite"
    run = _grn("run", str(spec), "--workers", "0", "--jobs", "2", "--db", str(db), cwd=bus.dir, env=_env(bus))
    try:
        wait_for(lambda: len(psutil.Process(run.pid).children()) >= 2 or run.poll() is not None, 60,
                 "the pool's two processes")
        wait_for(lambda: _progressed(db) or run.poll() is not None, 120, "the pool evaluating")
        assert run.poll() is None, run.communicate()[1]
        children = psutil.Process(run.pid).children(recursive=True)
        run.kill()
        run.wait(timeout=10)
        wait_for(lambda: not _alive(children), 10, "every pool process to end after its parent")
    finally:
        for p in _alive(psutil.Process(run.pid).children(recursive=True) if run.poll() is None else []):
            p.kill()
