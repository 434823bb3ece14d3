"""CMA-ES (Hansen and Ostermeier 2001) as a third search beside ALPS and the FGA, with IPOP restarts (Auger and
Hansen 2005), through the ``cma`` package's ask/tell. Not in the thesis.

CMA-ES samples real vectors; a fixed-layout genome (IMRO, IMRO(Landscape), the RNN) is decoded from one, gene by
gene, around the centre of its initialisation range (``models.genome.GenomeLayout``):

- real genes: ``centre + half_range * y``, clipped to the gene's clip bounds (infinite for these models);
- integer genes (IMRO's levels): the same, rounded to the nearest integer;
- boolean genes (promoter mask bits, init range [0, 1]): 1 when ``y > 0``, else 0 (the sign of the coordinate);
  a mask that starts clear (IMRO's receptor, init range [0, 0]) is searched around 0 with half range 0.5: a bit
  is set when ``y > 1``, so a random mean leaves most of it clear;
- genes whose initialisation range is a single value (the IMRO input levels) are constants, not searched.

So a sample with every ``y`` uniform in [-1, 1] is distributed like a random genome. Generation 0's mean is such
a random point (from the run's generator) and ``sigma0`` is the initial step size in these units. When the
``cma`` package's own stopping rules fire (a flat fitness landscape, a collapsed step size), the search restarts
from a new random mean with twice the population (IPOP), up to 32 times the first. The FGRN's variable-length
genome is refused.

Determinism: every normal draw comes from the run's ``np.random.Generator`` (cma's ``randn`` option; its global
``numpy.random`` seeding is switched off), so a run depends only on (seed, run), as for ALPS and the FGA. Every
sample is new: no fitness is re-used. cma minimises: it is told ``-fitness``, a void evaluation (-inf) as the
worst finite value of its generation plus one. A checkpoint holds the generator's initial state and every
generation's fitness; restoring replays them through a new search (the same samples, the same updates).
"""
from __future__ import annotations

import math
import warnings

import numpy as np

from protocol.spec import CMAESSpec

__all__ = ["CMAES"]

MAX_DOUBLINGS = 5   # IPOP doubles lambda per restart up to 32 x the first (Auger and Hansen 2005 stop at 9)


class CMAES:
    """CMA-ES over a fixed-layout :class:`models.registry.Model`, with an explicit ``np.random.Generator``."""

    def __init__(self, spec: CMAESSpec, model, rng: np.random.Generator) -> None:
        layout = model.layout
        self.spec = spec
        self.model = model
        self.rng = rng
        self._rng0 = rng.bit_generator.state
        self.centre = (layout.init_low + layout.init_high) / 2.0
        self.half = np.where(layout.is_mask & (layout.init_high == layout.init_low), 0.5,
                             (layout.init_high - layout.init_low) / 2.0)
        self.free = np.nonzero(self.half > 0)[0]
        self.generation = 0
        self.restarts = 0
        self.history: list[np.ndarray] = []
        self.best_genome: np.ndarray | None = None
        self.best_fitness = -math.inf
        self._pending: tuple[np.ndarray, np.ndarray] | None = None   # (samples y, genomes)
        self._start()

    # ---- ask / tell ---------------------------------------------------------------------------------------
    def ask(self) -> tuple[np.ndarray, np.ndarray]:
        """The generation's genomes float64[lambda, G] and their known fitness (always NaN: every sample is new).

        Raises:
            RuntimeError: ask() called twice without tell().
        """
        if self._pending is not None:
            raise RuntimeError("ask() called twice without tell()")
        y = np.asarray(self.es.ask(), dtype=np.float64)
        genomes = self.decode(y)
        self._pending = (y, genomes)
        return genomes, np.full(len(genomes), np.nan)

    def tell(self, fitness: np.ndarray) -> None:
        """Fitness float64[lambda] of the last ``ask``'s genomes, in order (higher is better; -inf = void).

        Raises:
            RuntimeError: tell() without ask().
            ValueError: wrong shape, or a NaN fitness.
        """
        if self._pending is None:
            raise RuntimeError("tell() without ask()")
        y, genomes = self._pending
        fitness = np.asarray(fitness, dtype=np.float64)
        if fitness.shape != (len(genomes),):
            raise ValueError(f"expected {len(genomes)} fitness values, got shape {fitness.shape}")
        if np.isnan(fitness).any():
            raise ValueError("fitness must not be NaN (a void evaluation is -inf)")
        self._pending = None
        self._tell(y, fitness)
        self.history.append(fitness.copy())
        k = int(np.argmax(fitness))
        if fitness[k] > self.best_fitness:
            self.best_fitness, self.best_genome = float(fitness[k]), genomes[k].copy()

    def decode(self, y: np.ndarray) -> np.ndarray:
        """Genomes float64[B, G] of search points float64[B, n_free] (see the module docstring)."""
        layout = self.model.layout
        g = np.repeat(self.centre[None, :], y.shape[0], axis=0)
        g[:, self.free] += self.half[self.free] * y
        g = np.where(layout.integer, np.round(g), g)
        g = np.where(layout.is_mask, (g > 0.5).astype(np.float64), g)
        return np.clip(g, layout.clip_low, layout.clip_high)

    # ---- internals ----------------------------------------------------------------------------------------
    def _start(self) -> None:
        """A new search from a random mean, with the IPOP population for the restart count."""
        n = len(self.free)
        if n < 2:
            raise ValueError("CMA-ES needs at least two searched genes")
        base = self.spec.population or 4 + int(3 * math.log(n))
        self.popsize = base * 2 ** min(self.restarts, MAX_DOUBLINGS)
        mean = self.rng.uniform(-1.0, 1.0, n)
        opts = {"popsize": self.popsize, "seed": math.nan, "randn": self._randn, "verbose": -9, "verb_log": 0,
                "verb_disp": 0, "CMA_diagonal": self.spec.diagonal, "tolflatfitness": 10}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")   # cma warns about its options' interplay on small dimensions
            import cma  # here, on first use: it imports scipy.stats and matplotlib.pyplot (1.3 s of every start-up)
            self.es = cma.CMAEvolutionStrategy(mean, self.spec.sigma0, opts)

    def _randn(self, *shape: int) -> np.ndarray:
        return self.rng.standard_normal(shape)

    def _tell(self, y: np.ndarray, fitness: np.ndarray) -> None:
        finite = fitness[np.isfinite(fitness)]
        worst = -(finite.min() if finite.size else 0.0) + 1.0
        cost = np.where(np.isfinite(fitness), -fitness, worst)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.es.tell(list(y), cost.tolist())
        self.generation += 1
        if self.es.stop():
            self.restarts += 1
            self._start()

    def __len__(self) -> int:
        return self.popsize

    # ---- checkpoints --------------------------------------------------------------------------------------
    def state(self) -> dict:
        """The generator's initial state and every generation's fitness (between generations only).

        Raises:
            RuntimeError: called between ask() and tell().
        """
        if self._pending is not None:
            raise RuntimeError("CMA-ES is checkpointed between generations only")
        return {"generation": self.generation, "rng0": self._rng0,
                "history": [h.tolist() for h in self.history]}

    def restore(self, state: dict) -> None:
        """Replay the checkpoint's generations through a new search: the same samples, the same updates."""
        self.rng.bit_generator.state = state["rng0"]
        self._rng0 = state["rng0"]
        self.generation, self.restarts, self.history = 0, 0, []
        self.best_genome, self.best_fitness, self._pending = None, -math.inf, None
        self._start()
        for fitness in state["history"]:
            self.ask()
            self.tell(np.asarray(fitness, dtype=np.float64))
        if self.generation != int(state["generation"]):
            raise ValueError(f"CMA-ES checkpoint: replayed {self.generation} generations, expected "
                             f"{state['generation']}")

    # ---- inspection ---------------------------------------------------------------------------------------
    def best(self) -> tuple[np.ndarray, float]:
        """Best genome float64[G] seen so far and its fitness.

        Raises:
            RuntimeError: before the first tell().
        """
        if self.best_genome is None:
            raise RuntimeError("no generation has been told yet")
        return self.best_genome, self.best_fitness

    def summary(self) -> list[dict]:
        """One entry (the current population as layer 0): size, best fitness so far, step size, restarts."""
        return [{"layer": 0, "size": self.popsize, "best": None if self.best_genome is None else self.best_fitness,
                 "mean_age": None, "sigma": float(self.es.sigma), "restarts": self.restarts}]
