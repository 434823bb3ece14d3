"""Dispatch benchmarks over Zenoh on loopback (coordinator in this process, worker processes).

(a) capacity: evaluations/s through the coordinator with trivial evaluations (activation pattern 1, 5 steps), and
    the CPU share of the coordinator's loop thread meanwhile;
(b) scaling: a real thesis experiment with 1 and 2 workers, efficiency = t1 / (2 t2) (ideal 1.0 on 2 cores);
(c) bus overhead: the same experiment on 1 worker over the bus vs in-process on one core.
All measured in the same run; ``--repeat N`` runs every section N times (alternately) and reports the medians
with every value. ``--json`` prints one JSON object.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coordinator.local import run_experiment  # noqa: E402
from coordinator.store import Store  # noqa: E402
from grn.local_bus import LocalBus  # noqa: E402
from protocol.spec import parse_spec  # noqa: E402


def timed_bus(spec, workers: int, db: str) -> tuple[float, dict, float]:
    """Seconds from submit to summary, with the workers already up and warm (start-up is not dispatch), the
    summary, and the coordinator loop thread's CPU seconds meanwhile."""
    with LocalBus(workers, db) as bus:
        bus.wait_for_workers()
        loop = bus.coordinator._thread
        clock = time.pthread_getcpuclockid(loop.ident)
        c0, t0 = time.clock_gettime(clock), time.perf_counter()
        summary = bus.run(spec)
        return time.perf_counter() - t0, summary, time.clock_gettime(clock) - c0


def once(runs: int, tmp: str, k: int, sections: set[str]) -> dict:
    out: dict = {}
    if "capacity" in sections:
        out["capacity"] = capacity(tmp, k)
    if sections & {"scaling", "bus_overhead"}:
        out.update(scaling(runs, tmp, k))
    return out


def capacity(tmp: str, k: int) -> dict:
    """Section (a): 100,000 trivial evaluations through the coordinator and two workers."""
    trivial = parse_spec({"title": "dispatch capacity", "plant": {"name": "pattern", "pattern": 1},
                          "model": {"name": "imro"}, "runs": 40, "seed": 1,
                          "budget": {"evaluations": 2500, "stop_at_success": False}})
    t, s, loop_cpu = timed_bus(trivial, 2, f"{tmp}/a{k}.sqlite")
    n = sum(r["evaluations"] for r in s["runs"])
    return {"evaluations": n, "seconds": round(t, 2), "evaluations_per_s": round(n / t),
            "loop_thread_cpu_share": round(loop_cpu / t, 3)}


def scaling(runs: int, tmp: str, k: int) -> dict:
    """Sections (b) and (c): a thesis experiment on 1 and 2 workers, and in-process on one core."""
    out: dict = {}
    real = parse_spec({"title": "scaling: IMRO acrobot (Table 6.3)", "plant": {"name": "acrobot"},
                       "model": {"name": "imro"}, "runs": runs, "seed": 1,
                       "budget": {"evaluations": 1000, "stop_at_success": False}})
    t0 = time.perf_counter()
    _, local = run_experiment(real, Store(f"{tmp}/local{k}.sqlite"), jobs=1)
    t_local = time.perf_counter() - t0
    t1, s1, _ = timed_bus(real, 1, f"{tmp}/b1-{k}.sqlite")
    t2, s2, _ = timed_bus(real, 2, f"{tmp}/b2-{k}.sqlite")
    same = s1["runs"] == s2["runs"] == [r.summary() for r in local]
    out["scaling"] = {"experiment": real.title, "in_process_1_core_s": round(t_local, 2),
                      "bus_1_worker_s": round(t1, 2), "bus_2_workers_s": round(t2, 2),
                      "efficiency_2_workers": round(t1 / (2 * t2), 3), "identical_results": same}
    out["bus_overhead"] = {"fraction_of_rollout_time": round((t1 - t_local) / t_local, 3)}
    return out


MEDIANS = {"capacity": ("evaluations_per_s", "loop_thread_cpu_share"), "scaling": ("efficiency_2_workers",),
           "bus_overhead": ("fraction_of_rollout_time",)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--runs", type=int, default=8, help="runs of the scaling experiment")
    ap.add_argument("--repeat", type=int, default=1, help="measure every section this many times (medians)")
    ap.add_argument("--only", default="capacity,scaling", help="sections: capacity (a), scaling ((b) and (c))")
    args = ap.parse_args()
    sections = set(args.only.split(","))
    if args.runs < 1 or args.repeat < 1 or not sections <= {"capacity", "scaling"}:
        print("dispatch.py: --runs and --repeat must be >= 1; --only takes capacity and scaling", file=sys.stderr)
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
