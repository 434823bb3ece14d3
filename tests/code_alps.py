"""The original code's ALPS (susano/metaheuristics ``AlpsGa``, from its published source), written again
independently of ``coordinator.alps``: individuals are objects that carry a "used as a parent" tag, layers are
lists, a pool is sorted by fitness and a tournament takes the highest of its random ranks. Same ask/tell
interface as :class:`coordinator.alps.ALPS`, so the two can be compared statistically on the same model."""
from __future__ import annotations

import numpy as np

# The original code's ALPS settings as our ALPSSpec options: layer 25, tournament 4 over the whole layer and the
# one below (no top-40% pool, no random parents), elitism 4, age gap 10, 10 layers.
CODE_SETTINGS = {"layer_size": 25, "tournament": 4, "parent_pool_fraction": 1.0, "random_parent_probability": 0.0,
                 "elitism": 4, "age_gap": 10, "max_layers": 10}


class _Individual:
    __slots__ = ("genome", "fitness", "age", "used")

    def __init__(self, genome: np.ndarray, age: int = 0) -> None:
        self.genome, self.fitness, self.age, self.used = genome, None, age, False


class CodeALPS:
    def __init__(self, model, rng: np.random.Generator, layer_size: int = 25, max_layers: int = 10,
                 tournament: int = 4, age_gap: int = 10, elitism: int = 4) -> None:
        self.model, self.rng = model, rng
        self.size, self.max_layers, self.tournament, self.age_gap, self.elitism = (
            layer_size, max_layers, tournament, age_gap, elitism)
        self.layers: list[list[_Individual]] = []
        self.generation = 0
        self._asked: list[_Individual] = []
        self._retired: list[_Individual] | None = None

    def age_limit(self, n: int) -> int:
        """Polynomial scheme: 1, 2, 4, 9, 16, ... times the age gap."""
        return (n + 1 if n < 2 else n * n) * self.age_gap

    def _random(self) -> list[_Individual]:
        return [_Individual(g) for g in self.model.random(self.rng, self.size)]

    def _by_fitness(self, individuals: list[_Individual]) -> list[_Individual]:
        """Ascending fitness; ties in a random order (the original's sort is not stable)."""
        keys = self.rng.random(len(individuals))
        order = sorted(range(len(individuals)), key=lambda k: (individuals[k].fitness, keys[k]))
        return [individuals[k] for k in order]

    def _breed(self, n: int) -> list[_Individual]:
        current = self.layers[n]
        pool = self._by_fitness(current if n == 0 else self.layers[n - 1] + current)
        new = list(reversed(self._by_fitness(current)))[: min(self.elitism, len(current))]
        first, second = [], []
        for _ in range(self.size - len(new)):
            i = int(self.rng.integers(len(pool), size=self.tournament).max())
            others = [int(v) for v in self.rng.integers(len(pool), size=self.tournament) if v != i]
            j = max(others) if others else i
            while j == i:
                j = int(self.rng.integers(len(pool)))
            pool[i].used = pool[j].used = True
            first.append(pool[i])
            second.append(pool[j])
        if first:
            k = len(first)
            kids = self.model.offspring(self.rng, np.array([p.genome for p in first + second]), np.arange(k),
                                        np.arange(k, 2 * k))
            new += [_Individual(k, max(a.age, b.age) + 1) for k, a, b in zip(kids, first, second)]
        return new

    def _move(self, individuals: list[_Individual], n: int) -> None:
        if n >= len(self.layers):
            self.layers.append([])
        merged = sorted(self.layers[n] + individuals, key=lambda i: (i.fitness, i.age), reverse=True)
        self.layers[n] = merged[: self.size]

    def ask(self) -> tuple[np.ndarray, np.ndarray]:
        if self.generation == 0:
            self.layers = [self._random()]
            asked = self.layers[0]
        else:
            asked = []
            for n in range(len(self.layers) - 1, 0, -1):
                self.layers[n] = self._breed(n)
                asked += self.layers[n]
            self._retired = self.layers[0] if self.generation % self.age_gap == 0 else None
            self.layers[0] = self._random() if self._retired is not None else self._breed(0)
            asked += self.layers[0]
        self._asked = asked
        return np.array([i.genome for i in asked]), np.full(len(asked), np.nan)

    def tell(self, fitness: np.ndarray) -> None:
        for individual, f in zip(self._asked, fitness):
            individual.fitness = float(f)
        if self._retired is not None:
            self._move(self._retired, 1)
            self._retired = None
        for layer in self.layers:
            for individual in layer:
                if individual.used:
                    individual.used, individual.age = False, individual.age + 1
        top = len(self.layers) - (2 if len(self.layers) == self.max_layers else 1)
        for n in range(top, -1, -1):
            old = [i for i in self.layers[n] if i.age >= self.age_limit(n)]
            if old:
                self.layers[n] = [i for i in self.layers[n] if i.age < self.age_limit(n)]
                self._move(old, n + 1)
        self.generation += 1

    def summary(self) -> list[dict]:
        return [{"layer": n, "size": len(l), "best": max(i.fitness for i in l) if l else None,
                 "mean_age": float(np.mean([i.age for i in l])) if l else None} for n, l in enumerate(self.layers)]
