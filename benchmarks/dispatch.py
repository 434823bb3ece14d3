"""Dispatch benchmarks over Zenoh on loopback (coordinator in this process, worker processes).

(a) capacity: evaluations/s through the coordinator with trivial evaluations (activation pattern 1, 5 steps);
(b) scaling: a real thesis experiment with 1 and 2 workers, efficiency = t1 / (2 t2) (ideal 1.0 on 2 cores);
(c) bus overhead: the same experiment on 1 worker over the bus vs in-process on one core.
All measured in the same run. ``--json`` prints one JSON object.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coordinator.local import run_experiment  # noqa: E402
from coordinator.store import Store  # noqa: E402
from grn.local_bus import LocalBus  # noqa: E402
from protocol.spec import parse_spec  # noqa: E402


def timed_bus(spec, workers: int, db: str) -> tuple[float, dict]:
    """Seconds from submit to summary, with the workers already up and warm (start-up is not dispatch)."""
    with LocalBus(workers, db) as bus:
        bus.wait_for_workers()
        t0 = time.perf_counter()
        summary = bus.run(spec)
        return time.perf_counter() - t0, summary


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--runs", type=int, default=8, help="runs of the scaling experiment")
    args = ap.parse_args()
    tmp = tempfile.mkdtemp()
    out: dict = {}

    trivial = parse_spec({"title": "dispatch capacity", "plant": {"name": "pattern", "pattern": 1},
                          "model": {"name": "imro"}, "runs": 40, "seed": 1,
                          "budget": {"evaluations": 2500, "stop_at_success": False}})
    t, s = timed_bus(trivial, 2, f"{tmp}/a.sqlite")
    n = sum(r["evaluations"] for r in s["runs"])
    out["capacity"] = {"evaluations": n, "seconds": round(t, 2), "evaluations_per_s": round(n / t)}

    real = parse_spec({"title": "scaling: IMRO acrobot (Table 6.3)", "plant": {"name": "acrobot"},
                       "model": {"name": "imro"}, "runs": args.runs, "seed": 1,
                       "budget": {"evaluations": 1000, "stop_at_success": False}})
    t0 = time.perf_counter()
    _, local = run_experiment(real, Store(f"{tmp}/local.sqlite"), jobs=1)
    t_local = time.perf_counter() - t0
    t1, s1 = timed_bus(real, 1, f"{tmp}/b1.sqlite")
    t2, s2 = timed_bus(real, 2, f"{tmp}/b2.sqlite")
    same = s1["runs"] == s2["runs"] == [r.summary() for r in local]
    out["scaling"] = {"experiment": real.title, "in_process_1_core_s": round(t_local, 2), "bus_1_worker_s": round(t1, 2),
                      "bus_2_workers_s": round(t2, 2), "efficiency_2_workers": round(t1 / (2 * t2), 3),
                      "identical_results": same}
    out["bus_overhead"] = {"fraction_of_rollout_time": round((t1 - t_local) / t_local, 3)}
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
