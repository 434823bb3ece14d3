"""Bentley's GA, the FGA (thesis §3.1.2, Alg. 3.1, Table 3.2, Appendix A Algs. A.1-A.3), as ask/tell.

Generation 0 is ``population`` random genomes of age 0 (Alg. A.1). Every later generation follows the loop of
Alg. 3.1 on the population sorted by decreasing fitness:

1. ``children`` children, each from two parents picked independently by Alg. A.2: with probability
   ``random_parent_probability`` uniformly from the whole population, else uniformly from its top
   ``ceil(parent_fraction * population)`` (``population`` is Table 3.2's constant PopulationSize; both
   ranges are capped at the current number of members); crossover then mutation (``model.offspring``).
2. ageing (Alg. A.3): every member of the population gets one year older, and members of age
   ``>= maximum_age`` are removed; the children are not in the population yet, so they are not aged.
3. the new population: the fittest ``population - children`` survivors (the carried-over genomes, in rank
   order) followed by the children, sorted by decreasing fitness (stable: ties keep the earlier member).

One ``ask`` returns the carried-over genomes and then the children. The original code evaluated the
carried-over genomes again every generation (each counts as one evaluation, so a generation is
``population`` evaluations); when the task and model are deterministic their known fitness is returned in
``known`` so they need not be simulated. After expiry the population may hold fewer than ``population``
members (e.g. with ``maximum_age = 1``); it is refilled to ``population`` only by later carried-over genomes.
"""
from __future__ import annotations

import math

import numpy as np

from protocol.spec import FGASpec

__all__ = ["FGA"]


class FGA:
    """The FGA over a :class:`models.registry.Model`, with an explicit ``np.random.Generator``.

    ``deterministic``: the same genome always scores the same, so the carried-over genomes' fitness is known.
    """

    def __init__(self, spec: FGASpec, model, rng: np.random.Generator, *, deterministic: bool = True) -> None:
        self.spec = spec
        self.model = model
        self.rng = rng
        self.deterministic = deterministic
        self.generation = 0
        size = model.layout.size
        # the population, sorted by decreasing fitness: genomes float64[n, G], fitness float64[n], age int64[n]
        self.genomes = np.zeros((0, size))
        self.fitness = np.zeros(0)
        self.age = np.zeros(0, dtype=np.int64)
        self._pending: tuple[np.ndarray, np.ndarray, int] | None = None  # (genomes, ages, carried count)

    # ---- ask / tell -------------------------------------------------------------------------------------
    def ask(self) -> tuple[np.ndarray, np.ndarray]:
        """Next generation's genomes float64[B, G] in evaluation order, and their known fitness float64[B]
        (NaN = evaluate). Generation 0: ``population`` random genomes; afterwards the carried-over genomes
        (best first) then ``children`` children.

        Raises:
            RuntimeError: ask() called twice without tell().
        """
        if self._pending is not None:
            raise RuntimeError("ask() called twice without tell()")
        spec = self.spec
        if len(self) == 0:  # Alg. A.1
            genomes = self.model.random(self.rng, spec.population)
            self._pending = (genomes, np.zeros(spec.population, dtype=np.int64), 0)
            return genomes, np.full(spec.population, np.nan)
        self.generation += 1
        children = self._children()
        # Alg. 3.1 ages the population (Alg. A.3) after making the children and before adding them, so the
        # children are not aged in the generation they are born; expired members go before the top are kept
        age = self.age + 1
        alive = np.nonzero(age < spec.maximum_age)[0][: spec.population - spec.children]
        carried = self.genomes[alive]
        known = self.fitness[alive] if self.deterministic else np.full(len(alive), np.nan)
        genomes = np.concatenate([carried, children])
        self._pending = (genomes, np.concatenate([age[alive], np.zeros(len(children), dtype=np.int64)]),
                         len(alive))
        return genomes, np.concatenate([known, np.full(len(children), np.nan)])

    def tell(self, fitness: np.ndarray) -> None:
        """Fitness float64[B] of every genome returned by the last ``ask``, in the same order.

        Raises:
            RuntimeError: tell() without ask().
            ValueError: wrong shape, or a NaN fitness (a void evaluation is -inf).
        """
        if self._pending is None:
            raise RuntimeError("tell() without ask()")
        genomes, age, _ = self._pending
        fitness = np.asarray(fitness, dtype=np.float64)
        if fitness.shape != (len(genomes),):
            raise ValueError(f"expected {len(genomes)} fitness values, got shape {fitness.shape}")
        if np.isnan(fitness).any():
            raise ValueError("fitness must not be NaN (a void evaluation is -inf)")
        order = np.argsort(-fitness, kind="stable")  # carried-over first, so ties keep the older
        self.genomes, self.fitness, self.age = genomes[order], fitness[order].copy(), age[order]
        self._pending = None

    # ---- internals -------------------------------------------------------------------------------------
    def _children(self) -> np.ndarray:
        """``children`` offspring of parent pairs picked by Alg. A.2 from the sorted population."""
        spec, rng, n = self.spec, self.rng, len(self)
        top = min(n, max(1, math.ceil(round(spec.parent_fraction * spec.population, 9))))
        shape = (spec.children, 2)
        anyone = rng.random(shape) < spec.random_parent_probability
        idx = np.where(anyone, rng.integers(n, size=shape), rng.integers(top, size=shape))
        return self.model.offspring(rng, self.genomes, idx[:, 0], idx[:, 1])

    def __len__(self) -> int:
        return self.fitness.shape[0]

    # ---- checkpoints ------------------------------------------------------------------------------------
    def state(self) -> dict:
        """Generation, population and RNG state (between generations only).

        Raises:
            RuntimeError: called between ask() and tell().
        """
        if self._pending is not None:
            raise RuntimeError("FGA is checkpointed between generations only")
        return {"generation": self.generation, "rng": self.rng.bit_generator.state,
                "population": {"genomes": self.genomes, "fitness": self.fitness, "age": self.age}}

    def restore(self, state: dict) -> None:
        pop = state["population"]
        self.generation = int(state["generation"])
        self.rng.bit_generator.state = state["rng"]
        self.genomes = np.asarray(pop["genomes"], dtype=np.float64).reshape(-1, self.model.layout.size)
        self.fitness = np.asarray(pop["fitness"], dtype=np.float64)
        self.age = np.asarray(pop["age"], dtype=np.int64)
        self._pending = None

    # ---- inspection -------------------------------------------------------------------------------------
    def best(self) -> tuple[np.ndarray, float]:
        """Best genome float64[G] of the current population and its fitness.

        Raises:
            RuntimeError: before the first tell().
        """
        if len(self) == 0:
            raise RuntimeError("the population is empty before the first tell()")
        return self.genomes[0], float(self.fitness[0])

    def summary(self) -> list[dict]:
        """One entry (the single population as layer 0): size, best fitness, mean age."""
        n = len(self)
        return [{"layer": 0, "size": n, "best": float(self.fitness[0]) if n else None,
                 "mean_age": float(self.age.mean()) if n else None}]
