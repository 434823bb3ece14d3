"""R independent runs of one spec: budgets, success, evaluations to success, best-so-far curves.

A run is a pure function of (spec, run index): its search RNG is ``SeedSequence([seed, run])`` and every
evaluation's start state derives from ``(seed, run, evaluation index)``. "Evaluations to success" is the
1-based index, in generation order, of the first successful evaluation (Table 6.2 counts the evaluations
up to and including it). The evaluation itself is injected (``Evaluator``), so the same loop runs in-process
or over the bus.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, fields
from functools import cached_property
from typing import Protocol

import numpy as np
from numba import njit

from coordinator.alps import ALPS
from coordinator.cmaes import CMAES
from coordinator.fga import FGA
from models.registry import Model
from plants.registry import Task, evaluation_seeds
from protocol.spec import ExperimentSpec
from workers.setup import setup


class Evaluator(Protocol):
    def __call__(self, task: Task, model: Model, genomes: np.ndarray, starts: np.ndarray,
                 seeds: np.ndarray | None = None): ...


@dataclass
class RunResult:
    """Outcome of one run, as stored and reported."""

    run: int
    solved: bool
    evaluations_to_success: int | None
    evaluations: int
    best_fitness: float
    best_steps: int
    curve: list[tuple[int, float]] = field(default_factory=list)  # (evaluation, best so far) at each change
    final_genome: list[float] = field(default_factory=list)
    final_is_success: bool = False
    generalisation: dict | None = None
    void_evaluations: int = 0

    def summary(self) -> dict:
        """The record without its curve and final genome (and a grid's per-state lists): the fields as they are,
        not deep copies (``asdict`` would copy the curve and the genome only to drop them)."""
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("curve", "final_genome")}
        if d["generalisation"]:
            d["generalisation"] = {k: v for k, v in d["generalisation"].items() if k not in ("solved", "steps")}
        return d


def make_search(spec: ExperimentSpec, task: Task, model: Model, run: int) -> ALPS | FGA | CMAES:
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, run]))
    # a known fitness is reused only if neither the start states nor the model (stochastic gene activation)
    # can make the same genome score differently
    deterministic = task.deterministic and not getattr(model, "stochastic", False)
    if spec.search.name == "fga":
        return FGA(spec.search, model, rng, deterministic=deterministic)
    if spec.search.name == "cma-es":
        return CMAES(spec.search, model, rng)
    # elitism is off when the same controller can score differently (§7.3 random starts)
    return ALPS(spec.search, model, rng, elitism=task.deterministic, deterministic=deterministic)


@dataclass(frozen=True)
class EvalRequest:
    """Rows of the current generation that need simulating: genomes float64[B, G], starts float64[B, S],
    their 1-based-minus-one evaluation indices int64[B] (which seed each start state) and, derived on first use
    (workers derive their own from the indices), the evaluations' random-stream seeds int64[B]
    (:func:`plants.registry.evaluation_seeds` of the experiment's ``seed`` and the ``run``)."""

    genomes: np.ndarray
    starts: np.ndarray
    indices: np.ndarray
    seed: int
    run: int

    @cached_property
    def seeds(self) -> np.ndarray:
        return evaluation_seeds(self.seed, self.run, self.indices)


class RunDriver:
    """One run as a state machine: ``request()`` the next rows to evaluate, ``deliver()`` their fitness.

    Rows are processed strictly in generation order whatever their evaluation order, so the outcome is the
    same for any ``chunk`` (rows per request; None = the whole generation at once, as the distributed
    coordinator does) and any evaluator. Between generations the state is checkpointable (:meth:`state`).
    """

    def __init__(self, spec: ExperimentSpec, run: int, chunk: int | None = None) -> None:
        self.spec = spec
        self.run = run
        self.task, self.model = setup(spec)
        self.search = make_search(spec, self.task, self.model, run)
        self.chunk = chunk
        self.used = 0
        self.best = -np.inf
        self.best_steps = 0
        self.best_genome: np.ndarray | None = None
        self.final: np.ndarray | None = None
        self.solved_at: int | None = None
        self.void = 0
        self.curve: list[tuple[int, float]] = []
        self.limit = spec.budget.evaluations
        self.finished = False
        self.generations = 0
        self._gen: tuple[np.ndarray, np.ndarray] | None = None  # (genomes, fitness so far; NaN = pending)
        self._done = 0          # rows of the generation accounted for
        self._asked: np.ndarray | None = None

    # ---- the state machine -------------------------------------------------------------------------------
    def request(self) -> EvalRequest | None:
        """The next rows to simulate, or None when the run is over. Cached rows are consumed on the way."""
        while not self.finished:
            if self._asked is not None:
                raise RuntimeError("request() before deliver() of the previous request")
            if self._gen is None:
                genomes, known = self.search.ask()
                self._gen = (genomes, known.copy())
                self._done = 0
            genomes, fitness = self._gen
            done = self._done
            n = min(len(genomes) - done, self.limit - self.used)
            if self.chunk is not None:
                n = min(n, self.chunk)
            todo = np.isnan(fitness[done:done + n]).nonzero()[0]   # rows of the part, from its first
            if todo.size == 0:
                self._account(n)
                continue
            indices = self.used + todo
            todo += done
            self._asked = todo
            self._asked_n = n
            seed = self.spec.seed
            return EvalRequest(genomes[todo], self.task.starts(seed, self.run, indices), indices, seed, self.run)
        return None

    def deliver(self, fitness: np.ndarray) -> None:
        """Fitness (float64[B], -inf for a void evaluation) of the rows of the last request, in its order."""
        if self._asked is None or self._gen is None:
            raise RuntimeError("deliver() without a pending request")
        fitness = np.asarray(fitness, dtype=np.float64)
        if fitness.shape != self._asked.shape:
            raise ValueError(f"expected {self._asked.size} fitness values, got {fitness.shape}")
        self._gen[1][self._asked] = fitness
        self.void += int(np.count_nonzero(fitness == -np.inf))
        n = self._asked_n
        self._asked = None
        self._account(n)

    def _account(self, n: int) -> None:
        """Process the next ``n`` rows of the generation in order (first success, budget, curve)."""
        genomes, fitness = self._gen
        start = self._done
        # a deterministic elite keeps its known fitness: re-running it would give the same outcome
        f = fitness[start:start + n]
        budget = self.spec.budget
        hits = self.task.solved(f).nonzero()[0]
        # the row that reaches the budget: the budget in force is lowered by a first success (with
        # stop_at_success) from that success's row on; rows are 1-based evaluations used + 1 + k
        over = self.limit - self.used - 1
        if self.solved_at is None and hits.size and budget.stop_at_success:
            h = int(hits[0])
            over = min(over, max(h, min(self.limit, self.used + 1 + h + budget.after_success) - self.used - 1))
        stopped = n == 0 or over < n
        n = min(n, max(over, 0) + 1)              # rows processed: up to the one that reaches the budget
        first = self.used + 1                     # the 1-based evaluation index of row 0
        f = f[:n]
        # a row improves on the best so far (NaN never does); the curve gets every improvement in row order
        improved = _improvements(self.best, f)
        if improved.size:
            self.curve.extend((first + k, float(f[k])) for k in improved.tolist())
            last = int(improved[-1])
            self.best, self.best_genome = float(f[last]), genomes[start + last]
            self.best_steps = int(self.task.steps_of(f[last:last + 1])[0])
        hits = hits[hits < n]
        if hits.size:
            self.final = genomes[start + int(hits[-1])]
            if self.solved_at is None:
                self.solved_at = first + int(hits[0])
                if budget.stop_at_success:
                    self.limit = min(self.limit, self.solved_at + budget.after_success)
        self.used += n
        self._done += n
        if stopped or self.used >= self.limit:
            self.finished = True
        elif self._done == len(genomes):
            self.search.tell(fitness)
            self.generations += 1
            self._gen = None

    # ---- outcome -----------------------------------------------------------------------------------------
    @property
    def controller(self) -> np.ndarray:
        """The run's final controller: the last successful genome, else the best one."""
        return np.asarray(self.final if self.final is not None else self.best_genome, dtype=np.float64)

    @property
    def has_grid(self) -> bool:
        """The task has a generalisation grid: the finished run's controller is tested on it."""
        return self.task.grid is not None

    def result(self, generalise: Callable | None = None) -> RunResult:
        """The run's record. Its ``generalisation`` is ``generalise(task, model, controller)`` when given and
        the task has a grid (in-process runs); the coordinator fills it in from a worker's grid rows instead."""
        final = self.controller
        res = RunResult(run=self.run, solved=self.solved_at is not None, evaluations_to_success=self.solved_at,
                        evaluations=self.used, best_fitness=self.best, best_steps=self.best_steps,
                        curve=list(self.curve), final_genome=[float(v) for v in final],
                        final_is_success=self.final is not None, void_evaluations=self.void)
        if self.has_grid and generalise is not None:
            res.generalisation = generalise(self.task, self.model, final)
        return res

    # ---- checkpoints (only between generations) ----------------------------------------------------------
    @property
    def at_generation_boundary(self) -> bool:
        return self._gen is None and self._asked is None

    def state(self) -> dict:
        """Everything needed to resume: counters, curve, best/final genomes, the search (with its RNG)."""
        if not self.at_generation_boundary:
            raise RuntimeError("a run is checkpointed between generations only")
        return {"run": self.run, "used": self.used, "best": self.best, "best_steps": self.best_steps,
                "best_genome": self.best_genome, "final": self.final, "solved_at": self.solved_at,
                "void": self.void, "curve": [list(c) for c in self.curve], "limit": self.limit,
                "finished": self.finished, "generations": self.generations, "search": self.search.state()}

    @classmethod
    def restore(cls, spec: ExperimentSpec, state: dict, chunk: int | None = None) -> RunDriver:
        d = cls(spec, int(state["run"]), chunk)
        d.used, d.best, d.best_steps = int(state["used"]), float(state["best"]), int(state["best_steps"])
        d.best_genome, d.final = state["best_genome"], state["final"]
        d.solved_at, d.void = state["solved_at"], int(state["void"])
        d.curve = [(int(a), float(b)) for a, b in state["curve"]]
        d.limit, d.finished, d.generations = int(state["limit"]), bool(state["finished"]), int(state["generations"])
        d.search.restore(state["search"])
        return d


@njit(cache=True, nogil=True)
def _improvements(best: float, fitness: np.ndarray) -> np.ndarray:
    """Indices of the rows of ``fitness`` that beat the best so far (``best``, then the rows before them; a NaN
    never does), in row order."""
    out = np.empty(fitness.shape[0], dtype=np.int64)
    k = 0
    for i in range(fitness.shape[0]):
        if fitness[i] > best:
            best = fitness[i]
            out[k] = i
            k += 1
    return out[:k]


def run_one(spec: ExperimentSpec, run: int, evaluate: Evaluator, generalise: Callable | None = None,
            on_generation: Callable | None = None, chunk: int | None = -1) -> RunResult:
    """Run one evolutionary run to its end (success (+ after_success), or budget) with a local evaluator.
    ``chunk`` -1 = one ALPS layer (FGA: 20 rows) per call (saves simulating past a first success; the FGRN
    takes whole generations), None = whole generations; the result is the same for any chunk.
    ``on_generation(driver)`` is called with the :class:`RunDriver` after every completed generation."""
    if chunk == -1:
        # the FGRN: whole generations, in which children share most protein definitions with their parents, so
        # that rollout_batch builds each distinct bitmap once (the build dominates short rollouts)
        chunk = None if spec.model.name == "fgrn" else (spec.search.layer_size if spec.search.name == "alps"
                                                         else 20)  # FGA and CMA-ES: 20 rows
    driver = RunDriver(spec, run, chunk)
    told = 0
    while (req := driver.request()) is not None:
        driver.deliver(evaluate(driver.task, driver.model, req.genomes, req.starts, req.seeds).fitness)
        if on_generation is not None and driver.generations > told:
            told = driver.generations
            on_generation(driver)
    return driver.result(generalise)
