"""Flat genomes: every model's genome is one float64 vector described by a :class:`GenomeLayout`.

A layout gives, per position, the initialisation range, whether the value is an integer, the mutation
half-range, clip bounds and the *unit* it belongs to. A unit is what uniform crossover picks from one
parent and what one mutation event touches: a scalar parameter is its own unit; a promoter mask (IMRO §6.3.1)
is one unit of N bits that mutates by flipping one randomly chosen bit. Crossover may use coarser units
(``crossover_unit``): a *component* (a whole promoter, an activation, a protein output, as the original code
crossed IMRO genes). Genomes travel as plain arrays.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from models import bitgen
from models.genome_mutation import breed

__all__ = ["GenomeLayout", "LayoutBuilder"]

@dataclass(frozen=True, eq=False)
class GenomeLayout:
    """Per-position parameter rules of a flat genome (all arrays have shape (size,))."""

    names: tuple[str, ...]
    init_low: np.ndarray
    init_high: np.ndarray
    integer: np.ndarray
    delta: np.ndarray
    clip_low: np.ndarray
    clip_high: np.ndarray
    unit: np.ndarray
    is_mask: np.ndarray
    crossover_unit: np.ndarray

    @property
    def size(self) -> int:
        return int(self.init_low.shape[0])

    @property
    def n_units(self) -> int:
        return int(self.unit.max()) + 1 if self.size else 0

    @functools.cached_property
    def n_crossover_units(self) -> int:
        return int(self.crossover_unit.max()) + 1 if self.size else 0

    def random(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` random genomes, float64[n, size]: uniform reals, uniform integers (bounds inclusive)."""
        u = rng.random((n, self.size))
        real = self.init_low + u * (self.init_high - self.init_low)
        ints = np.floor(self.init_low + u * (self.init_high - self.init_low + 1.0))
        return np.where(self.integer, np.minimum(ints, self.init_high), real)

    def mutate(self, rng: np.random.Generator, genomes: np.ndarray, rate: float, scales: int = 1) -> np.ndarray:
        """Each unit mutates with probability ``rate``: scalars by +U(-delta, delta) (integers: an integer
        in [-delta, delta]), then clipped; masks by flipping one random bit. Returns a new array.

        ``scales`` > 1 (§8.2, third point; Hornby 2009): each scalar step first draws its scale 10^-d, d uniform
        in {0, ..., scales - 1}, then its value in that range (one more matrix of draws, after the two of the
        single-scale rule, so ``scales = 1`` keeps the thesis's random stream)."""
        rows = np.arange(genomes.shape[0], dtype=np.int64)
        return self._breed(rng, genomes, rows, rows, False, True, rate, scales)

    def crossover(self, rng: np.random.Generator, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Uniform crossover: each crossover unit of each child comes from ``a`` or ``b`` with p = 0.5."""
        rows = np.arange(a.shape[0], dtype=np.int64)
        return self._breed(rng, np.concatenate([a, b]), rows, rows + a.shape[0], True, False, 0.0, 1)

    def offspring(self, rng: np.random.Generator, pool: np.ndarray, p1: np.ndarray, p2: np.ndarray, rate: float,
                  scales: int = 1, out: np.ndarray | None = None) -> np.ndarray:
        """Children of the parent rows ``p1[i]`` and ``p2[i]`` of ``pool`` (written into ``out`` when given):
        :meth:`crossover`, then :meth:`mutate`, in one compiled call (the same children and random stream as the
        two calls)."""
        return self._breed(rng, pool, p1, p2, True, True, rate, scales, out)

    def _breed(self, rng: np.random.Generator, pool: np.ndarray, p1: np.ndarray, p2: np.ndarray, cross: bool,
               mutate: bool, rate: float, scales: int, out: np.ndarray | None = None) -> np.ndarray:
        """:func:`models.genome_mutation.breed` on this layout."""
        positions, starts = self._mask_table
        p1, p2 = np.asarray(p1, dtype=np.int64), np.asarray(p2, dtype=np.int64)
        if out is None:
            out = np.empty((p1.shape[0], self.size))
        breed(bitgen.handle(rng), np.ascontiguousarray(pool, dtype=np.float64), p1, p2, self.crossover_unit,
              self.n_crossover_units if cross else 0, mutate, float(rate), int(scales), self.is_mask, self.delta,
              self.integer, self.clip_low, self.clip_high, positions, starts, out)
        return out

    @property
    def _mask_units(self) -> list[np.ndarray]:
        cached = self.__dict__.get("_mask_cache")
        if cached is None:
            units = np.unique(self.unit[self.is_mask])
            cached = [np.nonzero(self.unit == u)[0] for u in units]
            object.__setattr__(self, "_mask_cache", cached)
        return cached

    @property
    def _mask_table(self) -> tuple[np.ndarray, np.ndarray]:
        """The mask units' positions, concatenated (int64), and where each unit starts (int64[units + 1])."""
        cached = self.__dict__.get("_mask_table_cache")
        if cached is None:
            units = self._mask_units
            positions = np.concatenate(units).astype(np.int64) if units else np.zeros(0, dtype=np.int64)
            cached = (positions, np.cumsum([0] + [len(p) for p in units], dtype=np.int64))
            object.__setattr__(self, "_mask_table_cache", cached)
        return cached

    def validate(self, genomes: np.ndarray) -> None:
        """Raise ValueError unless ``genomes`` is float64[n, size] of finite values."""
        if genomes.ndim != 2 or genomes.shape[1] != self.size:
            raise ValueError(f"genomes must have shape (n, {self.size}), got {genomes.shape}")
        if not np.isfinite(genomes).all():
            raise ValueError("genomes contain NaN or infinite values")


class LayoutBuilder:
    """Accumulates parameters and produces a :class:`GenomeLayout`."""

    def __init__(self) -> None:
        self._rows: list[tuple] = []
        self._unit = 0
        self._xunits: list[int] = []
        self._component: int | None = None
        self._next_x = 0

    def begin_component(self) -> None:
        """Positions added until :meth:`end_component` cross over together."""
        self._component = self._next_x
        self._next_x += 1

    def end_component(self) -> None:
        self._component = None

    def _xunit(self, new_unit: bool) -> None:
        if self._component is not None:
            self._xunits.append(self._component)
        elif new_unit or not self._xunits:
            self._xunits.append(self._next_x)
            self._next_x += 1
        else:
            self._xunits.append(self._xunits[-1])

    def scalar(self, name: str, low: float, high: float, delta: float, *, integer: bool = False,
               clip: tuple[float, float] = (-np.inf, np.inf)) -> None:
        self._rows.append((name, low, high, integer, delta, clip[0], clip[1], self._unit, False))
        self._xunit(True)
        self._unit += 1

    def vector(self, name: str, n: int, low: float, high: float, delta: float, *, integer: bool = False) -> None:
        for j in range(n):
            self.scalar(f"{name}[{j}]", low, high, delta, integer=integer)

    def fixed_vector(self, name: str, values: list[float], delta: float, *, integer: bool = False) -> None:
        """Positions initialised to fixed values (low == high) that still mutate."""
        for j, v in enumerate(values):
            self.scalar(f"{name}[{j}]", v, v, delta, integer=integer)

    def mask(self, name: str, n: int, *, clear: bool = False) -> None:
        """n bits, one mutation unit (a mutation flips one of them); random bits, or all 0 with ``clear``."""
        for j in range(n):
            self._rows.append((f"{name}[{j}]", 0.0, 0.0 if clear else 1.0, True, 0.0, 0.0, 1.0, self._unit, True))
            self._xunit(j == 0)
        self._unit += 1

    def build(self) -> GenomeLayout:
        cols = list(zip(*self._rows)) if self._rows else [()] * 9
        f = lambda i: np.array(cols[i], dtype=np.float64)  # noqa: E731
        return GenomeLayout(
            names=tuple(cols[0]), init_low=f(1), init_high=f(2), integer=np.array(cols[3], dtype=bool),
            delta=f(4), clip_low=f(5), clip_high=f(6), unit=np.array(cols[7], dtype=np.int64),
            crossover_unit=np.array(self._xunits, dtype=np.int64),
            is_mask=np.array(cols[8], dtype=bool))
