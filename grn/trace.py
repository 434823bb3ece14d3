"""`grn trace SPEC --run R`: one run, generation by generation, as the search's layers see it.

For ALPS (§4.3.1) each line shows every layer's size, best fitness and mean age, so the age cohorts moving up
and a stagnating top layer can be read off directly; FGA shows its one population. The run is the same run
`grn run` performs (same spec, seed and run index give the same numbers).
"""
from __future__ import annotations

import json
import sys
from collections.abc import Callable

from coordinator.experiment import RunDriver, RunResult, run_one
from protocol.spec import ExperimentSpec
from workers.evaluate import evaluate


def trace_run(spec: ExperimentSpec, run: int, on_row: Callable[[dict], None]) -> RunResult:
    """Run ``run`` as `grn run` does, calling ``on_row({generation, evaluations, best, solved_at, layers})`` after
    every completed generation and once more at the end (with ``finished``)."""

    last: list[RunDriver] = []

    def on_generation(driver: RunDriver) -> None:
        last[:] = [driver]
        on_row({"generation": driver.generations, "evaluations": driver.used, "best": driver.best,
                "solved_at": driver.solved_at, "layers": driver.search.summary()})

    res = run_one(spec, run, evaluate, on_generation=on_generation, chunk=None)
    on_row({"generation": last[0].generations if last else 0, "evaluations": res.evaluations,
            "best": res.best_fitness, "solved_at": res.evaluations_to_success,
            "layers": last[0].search.summary() if last else [], "finished": True})
    return res


HEADER = "generation  evaluations  best fitness  | per layer: size, best fitness, mean age"


def _line(row: dict) -> str:
    cells = " | ".join("-" if l["size"] == 0 else f"{l['size']:>2} {l['best']:>9.6g} age {l['mean_age']:5.1f}"
                       for l in row["layers"])
    if row.get("finished"):   # the run's end: its evaluations and best may be within the last generation
        solved = f", solved at {row['solved_at']}" if row["solved_at"] else ", not solved"
        return f"end        {row['evaluations']:>11}  {row['best']:>12.6g}  | {cells}{solved}"
    return f"{row['generation']:>10}  {row['evaluations']:>11}  {row['best']:>12.6g}  | {cells}"


def main(spec: ExperimentSpec, run: int, every: int, as_json: bool) -> int:
    """Print run ``run`` of ``spec`` every ``every`` generations and at its end; 2 for a run the spec has not."""
    if run >= spec.runs:
        print(f"--run {run}: the spec has runs 0-{spec.runs - 1} (runs = {spec.runs})", file=sys.stderr)
        return 2

    def show(row: dict) -> None:
        if row.get("finished") or row["generation"] % every == 0:
            print(json.dumps(row) if as_json else _line(row), flush=True)

    if not as_json:
        print(HEADER, flush=True)
    trace_run(spec, run, show)
    return 0
