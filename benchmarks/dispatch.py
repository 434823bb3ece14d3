"""Dispatch benchmarks over Zenoh on loopback (coordinator in this process, worker processes).

(a) capacity: evaluations/s through the coordinator with trivial evaluations (activation pattern 1, 5 steps), and
    the CPU share of the coordinator's loop thread meanwhile;
(b) scaling: a real thesis experiment with 1 and 2 workers, efficiency = t1 / (2 t2) (ideal 1.0 on 2 cores);
(c) bus overhead: the same experiment on 1 worker over the bus vs in-process on one core;
(d) search: the coordinator's own work per evaluation of (a) without the bus (every run's RunDriver, request and
    deliver, in one thread: the ALPS generations and the runs' accounting);
(e) transport: (a) through a router over plain tcp, and through a router on a site (``grn site init``: mutual TLS,
    the router enforcing the roles' access control), beside (a)'s direct links, alternated in the same run.
In (a), the loop thread's wall time in its passes (feeding runs, delivering results) is split into CPU and the
rest, the time it waits for the interpreter lock held by the other threads (the callbacks serving the workers).
All measured in the same run; ``--repeat N`` runs every section N times (alternately) and reports the medians
with every value. ``--json`` prints one JSON object.
"""
from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coordinator.experiment import RunDriver  # noqa: E402
from coordinator.local import run_experiment  # noqa: E402
from coordinator.service import Coordinator, warm_up_search  # noqa: E402
from coordinator.store import Store  # noqa: E402
from grn import site  # noqa: E402
from grn.client import Client  # noqa: E402
from grn.local_bus import LocalBus, free_port  # noqa: E402
from protocol.bus import BusOptions  # noqa: E402
from protocol.spec import parse_spec  # noqa: E402

TRIVIAL = {"title": "dispatch capacity", "plant": {"name": "pattern", "pattern": 1}, "model": {"name": "imro"},
           "runs": 40, "seed": 1, "budget": {"evaluations": 2500, "stop_at_success": False}}


def timed(method, busy: list[float]):
    """``method`` adding its wall and thread CPU seconds to ``busy`` [wall, cpu]."""
    def wrapped(*args, **kwargs):
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            return method(*args, **kwargs)
        finally:
            busy[0] += time.perf_counter() - t0
            busy[1] += time.thread_time() - c0
    return wrapped


def timed_bus(spec, workers: int, db: str) -> tuple[float, dict, float, list[float]]:
    """Seconds from submit to summary, with the workers already up and warm (start-up is not dispatch), the
    summary, the coordinator loop thread's CPU seconds meanwhile, and its passes' [wall, CPU] seconds."""
    with LocalBus(workers, db) as bus:
        bus.wait_for_workers()
        coordinator, busy = bus.coordinator, [0.0, 0.0]
        for name in ("_feed", "_deliver_finished"):   # the loop thread's passes (looked up on every pass)
            setattr(coordinator, name, timed(getattr(coordinator, name), busy))
        clock = time.pthread_getcpuclockid(coordinator._thread.ident)
        c0, t0 = time.clock_gettime(clock), time.perf_counter()
        summary = bus.run(spec)
        return time.perf_counter() - t0, summary, time.clock_gettime(clock) - c0, busy


def _grn(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "grn.cli", *args], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _wait_port(port: int, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), 0.5).close()
            return
        except OSError:
            time.sleep(0.05)
    raise TimeoutError(f"nothing listens on 127.0.0.1:{port}")


def timed_router_bus(spec, workers: int, db: str, site_dir: Path | None) -> tuple[float, dict]:
    """Seconds from submit to summary through a router (plain tcp, or the site ``site_dir``'s mutual TLS and
    access control), the coordinator in this process and every session a Zenoh client of the router."""
    port, namespace = free_port(), f"bench-{os.getpid()}-{time.monotonic_ns() % 10**8}"
    if site_dir is None:
        endpoint, flags = f"tcp/127.0.0.1:{port}", ["--connect", f"tcp/127.0.0.1:{port}"]
        router = _grn("router", "--listen", endpoint)
        opts = {"coordinator": BusOptions(mode="client", connect=(endpoint,), namespace=namespace),
                "client": BusOptions(mode="client", connect=(endpoint,), namespace=namespace)}
    else:
        endpoint, flags = f"tls/localhost:{port}", ["--site", str(site_dir), "--connect", f"tls/localhost:{port}"]
        router = _grn("router", "--site", str(site_dir), "--listen", f"tls/127.0.0.1:{port}")
        opts = {role: BusOptions(mode="client", connect=(endpoint,), namespace=namespace,
                                 config_file=str(site.role_config(site_dir, role)),
                                 extra=site.tls_paths(site_dir, role)) for role in ("coordinator", "client")}
    procs = [router]
    try:
        _wait_port(port)
        coordinator = Coordinator(opts["coordinator"], db, resume_unfinished=False).start()
        procs += [_grn("worker", *flags, "--namespace", namespace, "--jobs", "1", "--quiet") for _ in range(workers)]
        try:
            deadline = time.monotonic() + 120
            while len(coordinator.workers) < workers and time.monotonic() < deadline:
                time.sleep(0.05)
            with Client(opts["client"]) as client:
                t0 = time.perf_counter()
                eid = client.submit(spec, retries=20)
                while (summary := client.summary(eid)) is None:
                    time.sleep(0.05)
                return time.perf_counter() - t0, summary
        finally:
            coordinator.stop()
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()


def transport(tmp: str, k: int) -> dict:
    """Section (e): (a)'s evaluations/s with direct links, through a tcp router and through a site's router."""
    spec = parse_spec(TRIVIAL)
    site_dir = Path(tmp) / f"site{k}"
    if not site_dir.exists():
        site.init_site(site_dir, ["localhost"])
    out = {}
    for name, run in (("direct_tcp", lambda: timed_bus(spec, 2, f"{tmp}/e-direct{k}.sqlite")[:2]),
                      ("router_tcp", lambda: timed_router_bus(spec, 2, f"{tmp}/e-tcp{k}.sqlite", None)),
                      ("router_site_mtls", lambda: timed_router_bus(spec, 2, f"{tmp}/e-tls{k}.sqlite", site_dir))):
        t, summary = run()
        out[f"{name}_evaluations_per_s"] = round(sum(r["evaluations"] for r in summary["runs"]) / t)
        out.setdefault("runs", summary["runs"])
        out[f"{name}_identical"] = summary["runs"] == out["runs"]
    out.pop("runs")
    out["site_over_router_tcp"] = round(out["router_site_mtls_evaluations_per_s"]
                                        / out["router_tcp_evaluations_per_s"], 3)
    return out


def once(runs: int, tmp: str, k: int, sections: set[str]) -> dict:
    out: dict = {}
    if "capacity" in sections:
        out["capacity"] = capacity(tmp, k)
    if "transport" in sections:
        out["transport"] = transport(tmp, k)
    if "search" in sections:
        out["search"] = search()
    if sections & {"scaling", "bus_overhead"}:
        out.update(scaling(runs, tmp, k))
    return out


def capacity(tmp: str, k: int) -> dict:
    """Section (a): 100,000 trivial evaluations through the coordinator and two workers."""
    t, s, loop_cpu, (wall, cpu) = timed_bus(parse_spec(TRIVIAL), 2, f"{tmp}/a{k}.sqlite")
    n = sum(r["evaluations"] for r in s["runs"])
    return {"evaluations": n, "seconds": round(t, 2), "evaluations_per_s": round(n / t),
            "loop_thread_cpu_share": round(loop_cpu / t, 3), "loop_busy_share": round(wall / t, 3),
            "loop_lock_wait_share": round((wall - cpu) / t, 3)}


def search() -> dict:
    """Section (d): CPU microseconds per evaluation of (a)'s runs' searches and accounting, in this thread."""
    spec, fitness, cpu, n = parse_spec(TRIVIAL), np.random.default_rng(0), 0.0, 0
    warm_up_search()   # kernels loaded
    for run in range(spec.runs):
        driver = RunDriver(spec, run)
        c0 = time.thread_time()
        while (req := driver.request()) is not None:
            driver.deliver(fitness.random(len(req.indices)))
            n += len(req.indices)
        cpu += time.thread_time() - c0
    return {"evaluations": n, "us_per_evaluation": round(cpu / n * 1e6, 2)}


def scaling(runs: int, tmp: str, k: int) -> dict:
    """Sections (b) and (c): a thesis experiment on 1 and 2 workers, and in-process on one core."""
    out: dict = {}
    real = parse_spec({"title": "scaling: IMRO acrobot (Table 6.3)", "plant": {"name": "acrobot"},
                       "model": {"name": "imro"}, "runs": runs, "seed": 1,
                       "budget": {"evaluations": 1000, "stop_at_success": False}})
    t0 = time.perf_counter()
    _, local = run_experiment(real, Store(f"{tmp}/local{k}.sqlite"), jobs=1)
    t_local = time.perf_counter() - t0
    t1, s1, *_ = timed_bus(real, 1, f"{tmp}/b1-{k}.sqlite")
    t2, s2, *_ = timed_bus(real, 2, f"{tmp}/b2-{k}.sqlite")
    same = s1["runs"] == s2["runs"] == [r.summary() for r in local]
    out["scaling"] = {"experiment": real.title, "in_process_1_core_s": round(t_local, 2),
                      "bus_1_worker_s": round(t1, 2), "bus_2_workers_s": round(t2, 2),
                      "efficiency_2_workers": round(t1 / (2 * t2), 3), "identical_results": same}
    out["bus_overhead"] = {"fraction_of_rollout_time": round((t1 - t_local) / t_local, 3)}
    return out


MEDIANS = {"capacity": ("evaluations_per_s", "loop_thread_cpu_share", "loop_busy_share", "loop_lock_wait_share"),
           "scaling": ("efficiency_2_workers",), "bus_overhead": ("fraction_of_rollout_time",),
           "search": ("us_per_evaluation",),
           "transport": ("direct_tcp_evaluations_per_s", "router_tcp_evaluations_per_s",
                         "router_site_mtls_evaluations_per_s", "site_over_router_tcp")}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--runs", type=int, default=8, help="runs of the scaling experiment")
    ap.add_argument("--repeat", type=int, default=1, help="measure every section this many times (medians)")
    ap.add_argument("--only", default="capacity,scaling,search",
                    help="sections: capacity (a), scaling ((b) and (c)), search (d), transport (e)")
    args = ap.parse_args()
    sections = set(args.only.split(","))
    if args.runs < 1 or args.repeat < 1 or not sections <= {"capacity", "scaling", "search", "transport"}:
        print("dispatch.py: --runs and --repeat must be >= 1; --only takes capacity, scaling, search and transport",
              file=sys.stderr)
        return 2
    if "scaling" in sections:
        sections.add("bus_overhead")
    tmp = tempfile.mkdtemp()
    results = [once(args.runs, tmp, k, sections) for k in range(args.repeat)]
    out = results[0] if args.repeat == 1 else {}
    if args.repeat > 1:
        for section, keys in MEDIANS.items():
            if section not in sections:
                continue
            out[section] = {f"median_{key}": statistics.median(r[section][key] for r in results) for key in keys}
            out[section]["all"] = [r[section] for r in results]
        if "scaling" in sections:
            out["scaling"]["identical_results"] = all(r["scaling"]["identical_results"] for r in results)
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
