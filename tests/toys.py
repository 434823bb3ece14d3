"""A toy model for search tests: a real-valued vector genome with the Model interface the searches use."""
from __future__ import annotations

import numpy as np

from models.genome import LayoutBuilder


class ToyModel:
    """Stands in for models.registry.Model (.layout, .random, .offspring = crossover then mutation);
    ``calls`` records every pair of parents passed to ``offspring``."""

    def __init__(self, size: int = 6, rate: float = 0.1) -> None:
        b = LayoutBuilder()
        b.vector("x", size, -1.0, 1.0, 0.5)
        self.layout = b.build()
        self.mutation_rate = rate
        self.calls: list[tuple[np.ndarray, np.ndarray]] = []

    def random(self, rng, n):
        return self.layout.random(rng, n)

    def offspring(self, rng, pool, p1, p2, out=None):
        self.calls.append((pool[p1], pool[p2]))
        return self.layout.offspring(rng, pool, p1, p2, self.mutation_rate, out=out)
