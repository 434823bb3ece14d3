"""Simulated workers: the real worker protocol over Zenoh with a modelled evaluation, for scale tests and
capacity planning (``python -m workers.simulated --connect EP --namespace NS --workers 32 --row-cost-s 0.001``).

Each simulated worker is a thread with its own Zenoh session and liveliness token, and pulls, answers and
retries exactly as :class:`workers.service.Worker` does (it is one). Only the evaluation is modelled: a batch
takes ``rows x row_cost_s`` seconds, slept rather than computed (so dozens of workers fit on a few cores), and
its fitness is :func:`modelled_fitness`, a pure function of the genome, so that an in-process run evaluating
with :func:`modelled_evaluate` reaches the same results. A generalisation-grid batch is refused (its rows get
STATUS_REFUSED): simulate tasks without grids. The process runs until SIGTERM or SIGINT, then prints one JSON
line of per-worker statistics: batches, rows, seconds spent evaluating (modelled) and idle (the rest).
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from dataclasses import asdict, dataclass

import numpy as np

from plants.kinds import STATUS_TIMEOUT
from protocol.bus import BusOptions
from protocol.messages import Batch, Result
from protocol.results_version import RESULTS_VERSION
from workers.evaluation import Evaluation
from workers.service import Worker, refused_result

__all__ = ["modelled_fitness", "modelled_evaluate", "SimulatedWorker", "WorkerStats", "main"]


def modelled_fitness(genomes: np.ndarray) -> np.ndarray:
    """float64[B]: the fitness of a modelled evaluation, minus the mean absolute gene value (never a success of
    a thesis task, so a run uses its whole budget)."""
    return -np.abs(np.asarray(genomes, dtype=np.float64)).mean(axis=1)


def modelled_evaluate(task, model, genomes: np.ndarray, starts: np.ndarray, seeds: np.ndarray | None = None):
    """An evaluator for :func:`coordinator.experiment.run_one` giving what simulated workers answer."""
    n = len(genomes)
    zeros = np.zeros(n, dtype=np.int64)
    return Evaluation(fitness=modelled_fitness(genomes), steps=zeros, status=zeros, success=np.zeros(n, bool))


@dataclass
class WorkerStats:
    worker: str
    batches: int = 0
    rows: int = 0
    busy_s: float = 0.0    # modelled evaluation
    wall_s: float = 0.0    # from the first pull to the stop

    @property
    def idle_s(self) -> float:
        return max(0.0, self.wall_s - self.busy_s)


class SimulatedWorker(Worker):
    """A :class:`Worker` whose evaluation is modelled (see the module docstring); no rollout kernels."""

    def __init__(self, opts: BusOptions, worker_id: str, row_cost_s: float) -> None:
        super().__init__(opts, worker_id, poll_s=0.1)
        self.row_cost_s = row_cost_s
        self.stats = WorkerStats(self.id)
        self._start: float | None = None

    def answer(self, batch: Batch) -> Result:
        """The modelled evaluation of ``batch`` (its compute time slept, as reported in ``compute_s``)."""
        n = batch.size
        if batch.kind == "grid":
            reason = "batch refused: a simulated worker evaluates no generalisation grid"
            return refused_result(batch, self.id, reason)
        seconds = n * self.row_cost_s
        self.stopping.wait(seconds)
        self.stats.busy_s += seconds
        self.stats.batches += 1
        self.stats.rows += n
        return Result(batch=batch.batch, worker=self.id, results_version=RESULTS_VERSION,
                      fitness=modelled_fitness(batch.genomes), steps=np.zeros(n, np.int64),
                      status=np.full(n, STATUS_TIMEOUT, np.int64), reasons=[None] * n, compute_s=seconds)

    def run(self) -> None:
        self._run_session()   # no warm-up: there are no rollout kernels to load

    def _serve(self, session) -> None:
        try:
            super()._serve(session)
        finally:
            self.stats.wall_s = time.perf_counter() - self._start if self._start is not None else 0.0

    def _pull(self, session) -> Batch | None:
        self._start = time.perf_counter() if self._start is None else self._start   # the coordinator is seen
        return super()._pull(session)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m workers.simulated", description=__doc__.split("\n\n")[0])
    ap.add_argument("--connect", required=True, help="a Zenoh endpoint of the coordinator or its router")
    ap.add_argument("--namespace", default="default")
    ap.add_argument("--workers", type=int, default=32, help="simulated workers in this process")
    ap.add_argument("--row-cost-s", type=float, default=0.001, help="modelled seconds per evaluation")
    ap.add_argument("--prefix", default="sim", help="worker ids are <prefix>-<i>")
    args = ap.parse_args(argv)
    if args.workers < 1 or args.row_cost_s < 0:
        print("workers.simulated: --workers must be >= 1 and --row-cost-s >= 0", file=sys.stderr)
        return 2
    opts = BusOptions(mode="client", connect=(args.connect,), namespace=args.namespace)
    workers = [SimulatedWorker(opts, f"{args.prefix}-{i}", args.row_cost_s) for i in range(args.workers)]
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    threads = [threading.Thread(target=w.run, name=w.id, daemon=True) for w in workers]
    for t in threads:
        t.start()
    while not stop.wait(0.2):
        pass
    for w in workers:
        w.stopping.set()
    for t in threads:
        t.join(timeout=10)
    print(json.dumps([{**asdict(w.stats), "idle_s": round(w.stats.idle_s, 4)} for w in workers]), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
