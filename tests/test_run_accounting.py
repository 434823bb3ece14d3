"""RunDriver's accounting of a generation's rows (first success, the budget it lowers, the best-so-far curve),
vectorised, gives what processing the rows one by one gives: checked against that loop, written out here as the
reference, over random fitness with successes, ties, -inf and NaN, any chunking and both success rules."""
from __future__ import annotations

import numpy as np
import pytest

from coordinator.experiment import RunDriver
from protocol.spec import parse_spec


class ReferenceDriver(RunDriver):
    """RunDriver whose rows are accounted for one at a time."""

    def _account(self, n: int) -> None:
        genomes, fitness = self._gen
        part = slice(self._done, self._done + n)
        success = self.task.solved(fitness[part])
        steps = self.task.steps_of(fitness[part])
        budget = self.spec.budget
        stopped = n == 0
        for k in range(n):
            index = self.used + k + 1
            row = self._done + k
            if fitness[row] > self.best:
                self.best, self.best_steps, self.best_genome = float(fitness[row]), int(steps[k]), genomes[row]
                self.curve.append((index, self.best))
            if success[k]:
                self.final = genomes[row]
                if self.solved_at is None:
                    self.solved_at = index
                    if budget.stop_at_success:
                        self.limit = min(self.limit, self.solved_at + budget.after_success)
            if index >= self.limit:
                n = k + 1
                stopped = True
                break
        self.used += n
        self._done += n
        if stopped or self.used >= self.limit:
            self.finished = True
        elif self._done == len(genomes):
            self.search.tell(fitness)
            self.generations += 1
            self._gen = None


def fitness_for(rng: np.random.Generator, n: int, success_rate: float) -> np.ndarray:
    """Single-pole fitness: steps balanced (1 .. 39), the success value (100,000 steps) now and then, ties, -inf,
    NaN."""
    f = rng.integers(1, 40, size=n).astype(np.float64)
    f[rng.random(n) < 0.1] = -np.inf
    f[rng.random(n) < 0.03] = np.nan
    f[rng.random(n) < success_rate] = 100_000.0
    return f


def spec_for(stop: bool, after: int, budget: int):
    return parse_spec({"plant": {"name": "single-pole"}, "model": {"name": "imro"}, "runs": 1,
                       "seed": 5, "budget": {"evaluations": budget, "stop_at_success": stop,
                                             "after_success": after}})


def state(d: RunDriver) -> tuple:
    return (d.used, d.best, d.best_steps, d.solved_at, d.limit, d.finished, d.generations, d.void, list(d.curve),
            None if d.final is None else d.final.tobytes(), None if d.best_genome is None else d.best_genome.tobytes())


@pytest.mark.parametrize("stop,after", [(True, 0), (True, 37), (False, 0)])
@pytest.mark.parametrize("chunk", [None, 1, 7, 25])
@pytest.mark.parametrize("success_rate", [0.0, 0.002, 0.05])
def test_vectorised_accounting_matches_the_row_by_row_loop(stop, after, chunk, success_rate):
    spec = spec_for(stop, after, 400)
    fast, ref = RunDriver(spec, 0, chunk), ReferenceDriver(spec, 0, chunk)
    noise = np.random.default_rng(int(success_rate * 1000) + (chunk or 0) + after)
    while True:
        a, b = fast.request(), ref.request()
        assert (a is None) == (b is None)
        if a is None:
            break
        assert np.array_equal(a.genomes, b.genomes) and np.array_equal(a.indices, b.indices)
        f = fitness_for(noise, len(a.genomes), success_rate)
        fast.deliver(f)
        ref.deliver(f.copy())
        assert state(fast) == state(ref)
    assert fast.result() == ref.result()
    if success_rate >= 0.05:            # the cases that matter were met: a success, and the budget it lowers
        assert fast.solved_at is not None and (fast.limit < 400) == stop
