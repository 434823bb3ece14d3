"""R independent runs of one spec: budgets, success, evaluations to success, best-so-far curves.

A run is a pure function of (spec, run index): its search RNG is ``SeedSequence([seed, run])`` and every
evaluation's start state derives from ``(seed, run, evaluation index)``. "Evaluations to success" is the
1-based index, in generation order, of the first successful evaluation (Table 6.2 counts the evaluations
up to and including it). The evaluation itself is injected (``Evaluator``), so the same loop runs in-process
or over the bus.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Callable, Protocol

import numpy as np

from coordinator.alps import ALPS
from models.registry import Model, build_model
from plants.registry import Task, build_task
from protocol.spec import ExperimentSpec


class Evaluator(Protocol):
    def __call__(self, task: Task, model: Model, genomes: np.ndarray, starts: np.ndarray): ...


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
        d = asdict(self)
        d.pop("curve")
        d.pop("final_genome")
        if d["generalisation"]:
            d["generalisation"] = {k: v for k, v in d["generalisation"].items() if k not in ("solved", "steps")}
        return d


def setup(spec: ExperimentSpec) -> tuple[Task, Model]:
    task = build_task(spec.plant)
    model = build_model(spec.model, task.n_inputs, task.n_outputs, task.real_outputs)
    return task, model


def make_search(spec: ExperimentSpec, task: Task, model: Model, run: int) -> ALPS:
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, run]))
    # elitism is off when the same controller can score differently (§7.3 random starts)
    return ALPS(spec.search, model, rng, elitism=task.deterministic, deterministic=task.deterministic)


def run_one(spec: ExperimentSpec, run: int, evaluate: Evaluator,
            generalise: Callable | None = None, on_generation: Callable | None = None) -> RunResult:
    """Run one evolutionary run to its end (success (+ after_success), or budget)."""
    task, model = setup(spec)
    search = make_search(spec, task, model, run)
    budget = spec.budget
    used = 0
    best = -np.inf
    best_steps = 0
    best_genome: np.ndarray | None = None
    final: np.ndarray | None = None
    solved_at: int | None = None
    void = 0
    curve: list[tuple[int, float]] = []
    limit = budget.evaluations
    while used < limit:
        genomes, known = search.ask()
        fitness = known.copy()
        done = 0           # evaluations of this generation accounted for
        stopped = False
        # evaluate in layer-sized chunks, in generation order, so a run that stops at its first success
        # does not simulate the rest of the generation
        chunk = spec.search.layer_size
        while done < len(genomes) and not stopped:
            n = min(chunk, len(genomes) - done, limit - used)
            if n <= 0:
                break
            part = np.arange(done, done + n)
            todo = part[np.isnan(known[part])]
            if todo.size:
                ev = evaluate(task, model, genomes[todo], task.starts(spec.seed, run, used + todo - done))
                fitness[todo] = ev.fitness
                void += int(np.isneginf(ev.fitness).sum())
            # a deterministic elite keeps its known fitness: re-running it would give the same outcome
            success = task.solved(fitness[part])
            steps = task.steps_of(fitness[part])
            for k in range(n):
                index = used + k + 1  # 1-based evaluation index
                if fitness[done + k] > best:
                    best, best_steps, best_genome = float(fitness[done + k]), int(steps[k]), genomes[done + k]
                    curve.append((index, best))
                if success[k]:
                    final = genomes[done + k]
                    if solved_at is None:
                        solved_at = index
                        if budget.stop_at_success:
                            limit = min(limit, solved_at + budget.after_success)
                if index >= limit:
                    n = k + 1
                    stopped = True
                    break
            used += n
            done += n
        if done < len(genomes) or used >= limit:
            break
        search.tell(fitness)
        if on_generation is not None:
            on_generation(run, used, best, search)
    final_is_success = final is not None
    if final is None:
        final = best_genome
    result = RunResult(run=run, solved=solved_at is not None, evaluations_to_success=solved_at, evaluations=used,
                       best_fitness=best, best_steps=best_steps, curve=curve,
                       final_genome=[float(v) for v in final], final_is_success=final_is_success,
                       void_evaluations=void)
    if task.grid is not None and generalise is not None:
        result.generalisation = generalise(task, model, np.asarray(final))
    return result
