"""Where activation-pattern runs stall: the cells the best genome gets wrong while a run sits one short.

    python benchmarks/pattern_stalls.py examples/thesis/t5.3-fgrn-mondrian-1-pattern-2.toml --runs 25,37,41
        [--set model.lone_protein=black-zero] [--fitness 9] [--draws 20]

Runs each run as `grn run` does; at every generation whose best-so-far fitness is ``--fitness`` (default: one
activation short of the pattern), the best genome is replayed under ``--draws`` random streams and each
mismatching (behavioural gene, step) cell is counted, once per distinct best genome. This located the Table 5.3
pattern 2 stall (B2 still active at step 5) that the lone-protein copy rule removes (docs/reproduction.md).
"""
from __future__ import annotations

import argparse
import collections

import numpy as np

from coordinator.experiment import RunDriver, run_one
from plants.patterns import target as pattern_target
from protocol.spec import load_spec
from workers.evaluate import evaluate
from workers.rollout import controller_reset, controller_step, output_size, work_size


def activations(driver: RunDriver, genome: np.ndarray, seed: int, steps: int, outputs: int) -> np.ndarray:
    """int[outputs, steps]: the behavioural genes' activations of one replay with random stream ``seed``."""
    kind, dims = driver.model.kind, driver.model.dims
    work = np.zeros(work_size(kind, genome, dims))
    controller_reset(kind, genome, dims, work, seed)
    out, obs = np.zeros(output_size(kind, dims)), np.zeros(0)
    rows = []
    for _ in range(steps):
        controller_step(kind, genome, dims, work, obs, out)
        rows.append(out[:outputs] > 0.5)
    return np.array(rows, dtype=int).T


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("spec")
    p.add_argument("--runs", default="0,1,2", help="run indices, comma-separated")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--fitness", type=float, help="the stalled best-so-far fitness (default: cells - 1)")
    p.add_argument("--draws", type=int, default=20)
    args = p.parse_args()
    spec = load_spec(args.spec, args.set)
    if spec.plant.name != "pattern":
        raise SystemExit("pattern_stalls: the spec's plant must be an activation pattern")
    goal = pattern_target(spec.plant.pattern)
    stalled_at = goal.size - 1.0 if args.fitness is None else args.fitness
    total: collections.Counter = collections.Counter()
    for run in (int(r) for r in args.runs.split(",")):
        cells: collections.Counter = collections.Counter()
        seen: set[bytes] = set()

        def on_generation(driver: RunDriver) -> None:
            genome = driver.best_genome
            if driver.best != stalled_at or genome is None or genome.tobytes() in seen:
                return
            seen.add(genome.tobytes())
            for k in range(args.draws):
                wrong = activations(driver, genome, 1000 + k, goal.shape[1], goal.shape[0]) != goal
                cells.update((int(b) + 1, int(t) + 1) for b, t in zip(*np.nonzero(wrong)))

        res = run_one(spec, run, evaluate, on_generation=on_generation)
        shown = ", ".join(f"B{b} step {t}: {n}" for (b, t), n in cells.most_common(4)) or "-"
        print(f"run {run}: solved at {res.evaluations_to_success}, {len(seen)} stalled best genome(s); "
              f"wrong cells (of {args.draws} draws each): {shown}", flush=True)
        total.update(cells)
    print("all runs:", ", ".join(f"B{b} step {t}: {n}" for (b, t), n in total.most_common(6)) or "-")


if __name__ == "__main__":
    main()
