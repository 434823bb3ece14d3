"""A measured scale model of one coordinator (docs/scaling.md).

    python benchmarks/scaling.py                       # every section, a readable report
    python benchmarks/scaling.py --json                # one JSON object
    python benchmarks/scaling.py --before /tmp/before  # capacity of another source tree too, runs alternated
    python benchmarks/scaling.py --only cost,simulated # some sections

Sections, all in one run:

- ``cost``: per task (the thesis' IMRO rows for single pole, double pole, acrobot, mountain car and pattern 3,
  and examples/gymnasium/cartpole.toml), the mean worker CPU seconds of one evaluation on one core: runs
  ``0 .. --runs - 1`` in this process with their own budgets, the evaluations (and a task's generalisation grid,
  which is worker work too) timed by this thread's CPU clock, divided by the evaluations counted;
- ``capacity``: evaluations/s through one coordinator with two worker processes on trivial evaluations (as
  benchmarks/dispatch.py (a): pattern 1, 40 runs x 2,500), the median of ``--repeat`` runs; with ``--before``
  the other tree is measured by the same script, alternately, so that both see the machine alike;
- ``simulated``: one coordinator (in this process) and ``--workers`` simulated workers (workers.simulated, in
  ``--processes`` processes: the real protocol, the evaluation a modelled compute time per row) on the same
  experiment, for each modelled ``--row-cost-ms``: evaluations/s, the work queue's length (sampled every 10 ms),
  each worker's idle share of its time, the CPU share of the coordinator's process and of its loop thread, the
  CPU of its other threads (Zenoh's, the queryables' callbacks) per batch, and whether the runs equal the
  in-process runs with the same modelled evaluation.

Cores one coordinator keeps busy on a task = capacity x seconds per evaluation.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from coordinator.experiment import run_one  # noqa: E402
from coordinator.service import Coordinator  # noqa: E402
from grn.client import Client  # noqa: E402
from grn.thesis_tables import ROWS  # noqa: E402
from protocol.bus import BusOptions  # noqa: E402
from protocol.spec import load_spec, parse_spec  # noqa: E402
from workers.evaluate import evaluate, generalisation  # noqa: E402
from workers.setup import setup  # noqa: E402
from workers.simulated import modelled_evaluate  # noqa: E402

TASKS = {"single pole (Table 6.2)": "t6.2-imro-spb", "double pole (Table 6.2)": "t6.2-imro-dpb",
         "acrobot (Table 6.3)": "t6.3-imro-acrobot", "mountain car (Table 7.7)": "t7.7-imro-mountain-car",
         "pattern 3 (Table 6.1)": "t6.1-imro-pattern-3",
         "Gymnasium CartPole-v1 (examples/gymnasium/cartpole.toml)": ROOT / "examples/gymnasium/cartpole.toml"}
TRIVIAL = {"title": "dispatch capacity", "plant": {"name": "pattern", "pattern": 1}, "model": {"name": "imro"},
           "runs": 40, "seed": 1, "budget": {"evaluations": 2500, "stop_at_success": False}}

# run in a subprocess whose working directory and PYTHONPATH are the tree measured (its own LocalBus and workers)
CAPACITY_SCRIPT = """
import json, sys, tempfile, time
from grn.local_bus import LocalBus
from protocol.spec import parse_spec
spec = parse_spec(json.loads(sys.argv[1]))
with LocalBus(2, tempfile.mkdtemp() + "/a.sqlite") as bus:
    bus.wait_for_workers()
    t0 = time.perf_counter()
    s = bus.run(spec)
    print(json.dumps(sum(r["evaluations"] for r in s["runs"]) / (time.perf_counter() - t0)))
"""


# ---------------------------------------------------------------------------------------------------- cost
def task_spec(source):
    if isinstance(source, Path):
        return load_spec(source)
    (row,) = [r for r in ROWS if r.slug == source]
    return parse_spec(row.spec)


def cost(runs: int) -> dict:
    """Mean worker CPU seconds per evaluation, per task (after one untimed evaluation: a worker's warm-up)."""
    out = {}
    for name, source in TASKS.items():
        spec = task_spec(source)
        task, model = setup(spec)
        evaluate(task, model, model.random(np.random.default_rng(0), 1), task.starts(0, 0, np.arange(1)))
        spent = [0.0]

        def timed(fn):
            def call(*args, **kwargs):
                t0 = time.thread_time()
                try:
                    return fn(*args, **kwargs)
                finally:
                    spent[0] += time.thread_time() - t0
            return call

        evaluations = 0
        for run in range(runs):
            evaluations += run_one(spec, run, timed(evaluate), timed(generalisation)).evaluations
        out[name] = {"runs": runs, "evaluations": evaluations,
                     "ms_per_evaluation": round(1e3 * spent[0] / evaluations, 4)}
    return out


# ------------------------------------------------------------------------------------------------ capacity
def capacity_of(tree: Path) -> float:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    res = subprocess.run([sys.executable, "-c", CAPACITY_SCRIPT, json.dumps(TRIVIAL)], cwd=tree, env=env,
                         capture_output=True, text=True, timeout=900)
    if res.returncode != 0:
        raise RuntimeError(f"capacity run in {tree} failed: {res.stderr.strip().splitlines()[-1:]}")
    return float(res.stdout.strip().splitlines()[-1])


def capacity(repeat: int, before: Path | None) -> dict:
    trees = {"this tree": ROOT, **({"before": before} if before else {})}
    rates: dict[str, list[float]] = {k: [] for k in trees}
    for _ in range(repeat):
        for k, tree in trees.items():
            rates[k].append(capacity_of(tree))
    return {k: {"median_evaluations_per_s": round(statistics.median(v)), "runs": [round(x) for x in v]}
            for k, v in rates.items()}


# ----------------------------------------------------------------------------------------------- simulated
def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def thread_cpu(thread: threading.Thread) -> float:
    return time.clock_gettime(time.pthread_getcpuclockid(thread.ident))


def simulated(workers: int, processes: int, row_cost_s: float, reference: list[dict]) -> dict:
    """One coordinator, ``workers`` simulated workers, the trivial experiment with a modelled cost per row."""
    ep, namespace = free_endpoint(), f"scale-{uuid.uuid4().hex[:8]}"
    coord = Coordinator(BusOptions(listen=(ep,), namespace=namespace), tempfile.mkdtemp() + "/s.sqlite",
                        resume_unfinished=False).start()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    per = [workers // processes + (k < workers % processes) for k in range(processes)]
    sims = [subprocess.Popen([sys.executable, "-m", "workers.simulated", "--connect", ep, "--namespace", namespace,
                              "--workers", str(n), "--row-cost-s", str(row_cost_s), "--prefix", f"p{k}"],
                             cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True) for k, n in enumerate(per)]
    client = Client(BusOptions(mode="client", connect=(ep,), namespace=namespace))
    try:
        deadline = time.monotonic() + 120
        while len(coord.workers) < workers:
            if time.monotonic() > deadline:
                raise TimeoutError(f"{len(coord.workers)} of {workers} simulated workers announced")
            time.sleep(0.05)
        queue: list[int] = []
        sampling = threading.Event()

        def sample() -> None:
            while not sampling.wait(0.01):
                queue.append(coord.dispatcher.queued_rows)

        sampler = threading.Thread(target=sample, daemon=True)
        cpu0, loop0, t0 = time.process_time(), thread_cpu(coord._thread), time.perf_counter()
        sampler.start()
        eid = client.submit(parse_spec(TRIVIAL), retries=20)
        while (summary := client.summary(eid)) is None:
            time.sleep(0.02)
        wall = time.perf_counter() - t0
        cpu, loop = time.process_time() - cpu0, thread_cpu(coord._thread) - loop0
        sampling.set()
        sampler.join()
    finally:
        client.close()
        for p in sims:
            p.send_signal(signal.SIGTERM)
        coord.stop()
    stats = [s for p in sims for s in json.loads(p.communicate(timeout=60)[0].strip().splitlines()[-1])]
    idle = sorted(s["idle_s"] / s["wall_s"] for s in stats if s["wall_s"] > 0)
    evaluations = sum(r["evaluations"] for r in summary["runs"])
    batches = sum(s["batches"] for s in stats)
    return {"workers": workers, "row_cost_ms": row_cost_s * 1e3,
            "offered_evaluations_per_s": round(workers / row_cost_s) if row_cost_s else None,
            "evaluations_per_s": round(evaluations / wall), "seconds": round(wall, 2),
            "queue_rows_median": statistics.median(queue) if queue else 0, "queue_rows_max": max(queue, default=0),
            "idle_share_median": round(statistics.median(idle), 3), "idle_share_max": round(idle[-1], 3),
            "workers_with_work": sum(s["batches"] > 0 for s in stats), "batches": batches,
            "coordinator_cpu_share": round(cpu / wall, 3), "loop_thread_cpu_share": round(loop / wall, 3),
            "other_threads_cpu_ms_per_batch": round(1e3 * (cpu - loop) / max(1, batches), 3),
            "identical_results": summary["runs"] == reference}


# ---------------------------------------------------------------------------------------------------- main
def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--only", default="cost,capacity,simulated", help="sections, comma-separated")
    ap.add_argument("--runs", type=int, default=10, help="runs per task for the cost section")
    ap.add_argument("--repeat", type=int, default=3, help="capacity runs per tree (median)")
    ap.add_argument("--before", type=Path, help="another source tree whose capacity is measured alternately")
    ap.add_argument("--workers", default="32,64", help="simulated worker counts, comma-separated")
    ap.add_argument("--processes", type=int, default=4, help="processes the simulated workers run in")
    ap.add_argument("--row-cost-ms", default="1.0", help="modelled ms per evaluation, comma-separated")
    args = ap.parse_args()
    sections = set(args.only.split(","))
    unknown = sections - {"cost", "capacity", "simulated"}
    if unknown:
        print(f"scaling.py: unknown section(s) {', '.join(sorted(unknown))} (cost, capacity, simulated)",
              file=sys.stderr)
        return 2
    if args.before is not None and not (args.before / "grn" / "local_bus.py").is_file():
        print(f"scaling.py: --before {args.before} is not a grn-control source tree", file=sys.stderr)
        return 2
    out: dict = {}
    if "cost" in sections:
        out["cost"] = cost(args.runs)
    if "capacity" in sections:
        out["capacity"] = capacity(args.repeat, args.before)
    if "cost" in out and "capacity" in out:
        out["cores_kept_busy"] = {k: {name: round(c["median_evaluations_per_s"] * t["ms_per_evaluation"] / 1e3, 1)
                                      for name, t in out["cost"].items()} for k, c in out["capacity"].items()}
    if "simulated" in sections:
        spec = parse_spec(TRIVIAL)
        reference = [run_one(spec, run, modelled_evaluate).summary() for run in range(spec.runs)]
        out["simulated"] = [simulated(int(w), args.processes, float(c) / 1e3, reference)
                            for c in args.row_cost_ms.split(",") for w in args.workers.split(",")]
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k}:")
            for row in (v if isinstance(v, list) else [{"": name, **(x if isinstance(x, dict) else {"": x})}
                                                        for name, x in v.items()]):
                print("  " + ", ".join(f"{a}={b}" if a else str(b) for a, b in row.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
