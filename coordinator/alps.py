"""ALPS, the age-layered population structure (Hornby 2006), as ask/tell (thesis §4.3.1, Alg. 4.2, §6.4).

One ``ask`` is one generation: for every layer, from the top down, the elites (the layer's best, unchanged)
followed by offspring whose parents come from the layer and the layer below; every ``age_gap`` generations
the bottom layer moves up into layer 2 and is replaced by random genomes. Every returned genome counts as one
evaluation (the original code re-evaluates elites too); for a deterministic task an elite's known fitness is
returned in ``known`` so it need not be simulated again.

``tell`` stores the fitnesses, ages the parents (an individual ages by one only in a generation in which it
was a parent), then moves individuals that reached their layer's age limit up one layer; a receiving layer
keeps its best ``layer_size`` (ties to the older). The top layer (``max_layers``) has no age limit.

The parents' tournaments are compiled (:func:`_parents`) and draw from the run's Generator exactly the numbers
the per-child numpy calls would (:mod:`models.bitgen`), so a run's stream, and so its results, are numpy's. For a
flat-genome model (:class:`models.registry.Model`) a whole generation is bred by one compiled call
(:func:`_breed_generation`), with the draws and arithmetic of the per-layer calls, in their order.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import accumulate

import numpy as np
from numba import njit

from models import bitgen
from models.genome_mutation import breed, random_into
from models.registry import Model
from protocol.spec import ALPSSpec

__all__ = ["ALPS", "Layer", "age_limits"]

_SCHEMES = {
    "polynomial": [1, 2, 4, 9, 16, 25, 36, 49, 64, 81, 100],
    "linear": list(range(1, 101)),
    "fibonacci": [1, 2, 3, 5, 8, 13, 21, 34, 55, 89, 144],
    "exponential": [2 ** i for i in range(12)],
}


def age_limits(spec: ALPSSpec) -> list[float]:
    """Age limit of each layer: scheme[n] * age_gap; the last layer is unlimited (§4.3.1)."""
    scheme = _SCHEMES[spec.aging]
    limits = [float(scheme[min(i, len(scheme) - 1)] * spec.age_gap) for i in range(spec.max_layers - 1)]
    return limits + [math.inf]


@dataclass
class Layer:
    genomes: np.ndarray   # float64[n, G]
    fitness: np.ndarray   # float64[n]
    age: np.ndarray       # int64[n]

    @staticmethod
    def empty(size: int) -> Layer:
        return Layer(np.zeros((0, size)), np.zeros(0), np.zeros(0, dtype=np.int64))

    def __len__(self) -> int:
        return self.fitness.shape[0]

    def ranked(self) -> np.ndarray:
        """Indices best first; ties to the older individual, then to the earlier one."""
        return np.lexsort((np.arange(len(self)), -self.age, -self.fitness))

    def take(self, idx: np.ndarray) -> Layer:
        return Layer(self.genomes[idx], self.fitness[idx], self.age[idx])

    def concat(self, other: Layer) -> Layer:
        return Layer(np.concatenate([self.genomes, other.genomes]), np.concatenate([self.fitness, other.fitness]),
                     np.concatenate([self.age, other.age]))


class ALPS:
    """ALPS over a :class:`models.registry.Model`, with an explicit ``np.random.Generator``."""

    def __init__(self, spec: ALPSSpec, model, rng: np.random.Generator, *, elitism: bool = True,
                 deterministic: bool = True) -> None:
        # one compiled call per generation for flat genomes (the per-layer path's stream; False: per layer)
        self.compiled_generation = isinstance(model, Model)
        self.spec = spec
        self.model = model
        self.rng = rng
        self.elitism = spec.elitism if elitism else 0
        self.deterministic = deterministic
        self.limits = age_limits(spec)
        self._limits = np.array(self.limits)
        self.layers: list[Layer] = []
        self.generation = 0
        # per layer of the coming generation: (layer index, new layer, elites' old indices,
        # parents used from this layer, parents used from the layer below)
        self._pending: list[tuple[int, Layer, np.ndarray, np.ndarray, np.ndarray]] | None = None
        self._retired: Layer | None = None
        # the compiled generation: its genomes and ages (final at ask), and the retired bottom layer or None
        self._bred: tuple[np.ndarray, np.ndarray, Layer | None] | None = None
        # the layers as told by the compiled generation, concatenated (genomes, fitness, age, layer starts), and the
        # list of views of them it made (the concatenation stands for ``layers`` while that list is ``layers``)
        self._flat: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._flat_layers: list[Layer] | None = None
        self._no_retired = Layer.empty(model.layout.size) if self.compiled_generation else None

    # ---- ask / tell -------------------------------------------------------------------------------------
    def ask(self) -> tuple[np.ndarray, np.ndarray]:
        """Next generation's genomes float64[B, G] in evaluation order, and their known fitness (NaN = evaluate)."""
        if self._pending is not None or self._bred is not None:
            raise RuntimeError("ask() called twice without tell()")
        # every new layer has layer_size rows (elites + children), written straight into the generation's array
        n = self.spec.layer_size
        genomes = np.empty((n * max(1, len(self.layers)), self.model.layout.size))
        if self.layers and self.compiled_generation:
            self.generation += 1
            return self._ask_compiled(genomes, self.generation % self.spec.age_gap == 0)
        none = np.zeros(0, dtype=np.int64)
        pending: list[tuple[int, Layer, np.ndarray, np.ndarray, np.ndarray]] = []
        rows = iter(range(0, genomes.shape[0], n))
        if not self.layers:
            pending.append((0, self._random_layer(genomes[:n]), none, none, none))
        else:
            self.generation += 1
            reset = self.generation % self.spec.age_gap == 0
            for i in range(len(self.layers) - 1, -1, -1):
                out = genomes[(r := next(rows)):r + n]
                if i == 0 and reset:
                    self._retired = self.layers[0]
                    pending.append((0, self._random_layer(out), none, none, none))
                else:
                    pending.append((i, *self._offspring(i, out)))
        self._pending = pending
        return genomes, np.concatenate([p[1].fitness for p in pending])

    def tell(self, fitness: np.ndarray) -> None:
        """Fitness of every genome returned by the last ``ask``, in the same order."""
        fitness = np.asarray(fitness, dtype=np.float64)
        if self._bred is not None:
            self._tell_compiled(fitness)
            return
        if self._pending is None:
            raise RuntimeError("tell() without ask()")
        total = sum(len(p[1]) for p in self._pending)
        if fitness.shape != (total,):
            raise ValueError(f"expected {total} fitness values, got shape {fitness.shape}")
        offset = 0
        new_layers = list(self.layers) if self.layers else [Layer.empty(self.model.layout.size)]
        # an individual ages by one in a generation in which it was a parent (for its own layer or the one
        # above); of an old layer only the elites live on, and the retired bottom layer on reset generations
        bred = [np.zeros(len(layer), dtype=bool) for layer in self.layers]   # per old layer
        for i, _, _, own, below in self._pending:
            if own.size:
                bred[i][own] = True
            if below.size:
                bred[i - 1][below] = True
        for i, layer, elite_src, _, _ in self._pending:
            layer.fitness = fitness[offset:offset + len(layer)].copy()
            offset += len(layer)
            if elite_src.size:
                layer.age[: len(elite_src)] += bred[i][elite_src]
            new_layers[i] = layer
        self.layers = new_layers
        if self._retired is not None:
            retired = self._retired
            retired.age = retired.age + bred[0]
            self._insert(1, retired)
            self._retired = None
        self._promote()
        self._pending = None

    # ---- internals -------------------------------------------------------------------------------------
    def _ask_compiled(self, genomes: np.ndarray, reset: bool) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`ask` after the first generation in one compiled call (:func:`_breed_generation`). The new layers'
        elites get their ages for this generation at once (nothing reads them before ``tell``), so no parent
        indices are kept for ``tell`` (:meth:`_tell_compiled`)."""
        spec, layout, layers = self.spec, self.model.layout, self.layers
        n = spec.layer_size
        if layers is self._flat_layers:   # as the last compiled generation told them
            old_g, old_f, old_a, starts = self._flat
        elif len(layers) == 1:
            old_g, old_f, old_a = layers[0].genomes, layers[0].fitness, layers[0].age
            starts = np.array([0, len(old_f)], dtype=np.int64)
        else:
            old_g = np.concatenate([l.genomes for l in layers])
            old_f = np.concatenate([l.fitness for l in layers])
            old_a = np.concatenate([l.age for l in layers])
            starts = np.array([0, *accumulate(map(len, layers))], dtype=np.int64)
        known = np.empty(genomes.shape[0])
        age = np.empty(genomes.shape[0], dtype=np.int64)
        retired_age = np.empty(len(layers[0]) if reset else 0, dtype=np.int64)
        positions, mask_starts = layout._mask_table
        _breed_generation(bitgen.handle(self.rng), np.ascontiguousarray(old_g, dtype=np.float64), old_f, old_a,
                          starts, reset, n, self.elitism, spec.parent_pool_fraction, spec.tournament,
                          spec.random_parent_probability, spec.parents_from_layer_below, self.deterministic,
                          layout.init_low, layout.init_high, layout.integer, layout.crossover_unit,
                          layout.n_crossover_units, float(self.model.mutation_rate), int(self.model.mutation_scales),
                          layout.is_mask, layout.delta, layout.clip_low, layout.clip_high, positions, mask_starts,
                          genomes, known, age, retired_age)
        retired = Layer(layers[0].genomes, layers[0].fitness, retired_age) if reset else None
        self._bred = (genomes, age, retired)
        return genomes, known

    def _tell_compiled(self, fitness: np.ndarray) -> None:
        """:meth:`tell` after :meth:`_ask_compiled` in one compiled call (:func:`_settle_generation`): the new
        layers, the retired bottom layer moved into layer 2, promotions; the layers are views of its arrays."""
        genomes, age, retired = self._bred
        if fitness.shape != (genomes.shape[0],):
            raise ValueError(f"expected {genomes.shape[0]} fitness values, got shape {fitness.shape}")
        self._bred = None
        if retired is None:
            retired = self._no_retired
        g, f, a, starts = _settle_generation(genomes, fitness, age, np.ascontiguousarray(retired.genomes),
                                             retired.fitness, retired.age, self.spec.layer_size, self._limits)
        bounds = starts.tolist()
        self.layers = [Layer(g[lo:hi], f[lo:hi], a[lo:hi]) for lo, hi in zip(bounds, bounds[1:])]
        self._flat, self._flat_layers = (g, f, a, starts), self.layers

    def _random_layer(self, out: np.ndarray | None = None) -> Layer:
        """A layer of random genomes (written into ``out`` when given)."""
        n = self.spec.layer_size
        genomes = self.model.random(self.rng, n)
        if out is not None:
            out[:] = genomes
            genomes = out
        return Layer(genomes, np.full(n, np.nan), np.zeros(n, dtype=np.int64))

    def _offspring(self, i: int, out: np.ndarray) -> tuple[Layer, np.ndarray, np.ndarray, np.ndarray]:
        """New layer i, written into ``out`` (layer_size rows): elites of layer i, then children of parents from
        layers i and i - 1. Returns the layer, the elites' indices in layer i, and the parents used from layer i
        and from layer i - 1."""
        spec = self.spec
        cur = self.layers[i]
        n_cur = len(cur)
        n_elite = min(self.elitism, n_cur)
        n_children = spec.layer_size - n_elite
        below = self.layers[i - 1] if i > 0 and spec.parents_from_layer_below else None
        if n_cur == 0 and (below is None or len(below) == 0):
            none = np.zeros(0, dtype=np.int64)
            child = self._random_layer().take(np.arange(n_children))
            out[n_elite:] = child.genomes
            child_age, elite_idx, own, under = child.age, none, none, none
        else:
            pool = cur.concat(below) if below is not None else cur
            elite_idx, p1, p2, child_age, own, under = _plan(
                bitgen.handle(self.rng), pool.fitness, pool.age, n_cur, n_elite, self._n_top(n_cur),
                self._n_top(len(pool) - n_cur), n_children, spec.tournament, spec.random_parent_probability)
            self.model.offspring(self.rng, pool.genomes, p1, p2, out[n_elite:])
        out[:n_elite] = cur.genomes[elite_idx]
        known = cur.fitness[elite_idx] if self.deterministic else np.full(n_elite, np.nan)
        new = Layer(out, np.concatenate([known, np.full(n_children, np.nan)]),
                    np.concatenate([cur.age[elite_idx], child_age]))
        return new, elite_idx, own, under

    def _n_top(self, n: int) -> int:
        """How many of a layer of ``n`` are in its parent pool: the best ``parent_pool_fraction`` (at least one)."""
        return max(1, math.ceil(self.spec.parent_pool_fraction * n)) if n else 0

    def _insert(self, i: int, movers: Layer) -> None:
        """Move ``movers`` into layer i (created if needed); it keeps its best ``layer_size``."""
        if len(movers) == 0:
            return
        if i >= self.spec.max_layers:
            return
        while len(self.layers) <= i:
            self.layers.append(Layer.empty(movers.genomes.shape[1]))
        merged = self.layers[i].concat(movers)
        self.layers[i] = merged.take(merged.ranked()[: self.spec.layer_size])

    def _promote(self) -> None:
        """Individuals at or over their layer's age limit move up one layer (top layer excepted)."""
        for i in range(min(len(self.layers), self.spec.max_layers - 1) - 1, -1, -1):
            layer = self.layers[i]
            if not len(layer) or layer.age.max() < self.limits[i]:
                continue
            old = layer.age >= self.limits[i]
            self.layers[i] = layer.take(np.nonzero(~old)[0])
            self._insert(i + 1, layer.take(np.nonzero(old)[0]))

    # ---- checkpoints ------------------------------------------------------------------------------------
    def state(self) -> dict:
        """Layers, generation and RNG state (between generations only)."""
        if self._pending is not None or self._bred is not None:
            raise RuntimeError("ALPS is checkpointed between generations only")
        return {"generation": self.generation, "rng": self.rng.bit_generator.state,
                "layers": [{"genomes": l.genomes, "fitness": l.fitness, "age": l.age} for l in self.layers]}

    def restore(self, state: dict) -> None:
        self.generation = int(state["generation"])
        self.rng.bit_generator.state = state["rng"]
        self.layers = [Layer(np.asarray(l["genomes"], dtype=np.float64), np.asarray(l["fitness"], dtype=np.float64),
                             np.asarray(l["age"], dtype=np.int64)) for l in state["layers"]]

    # ---- inspection -------------------------------------------------------------------------------------
    def best(self) -> tuple[np.ndarray, float]:
        """Best genome and fitness over all layers."""
        cands = [(layer.fitness[j], -i, layer.genomes[j]) for i, layer in enumerate(self.layers)
                 for j in layer.ranked()[:1]]
        f, _, g = max(cands, key=lambda c: (c[0], c[1]))
        return g, float(f)

    def summary(self) -> list[dict]:
        """Per layer: size, best fitness, mean age."""
        return [{"layer": i, "size": len(l), "best": float(l.fitness.max()) if len(l) else None,
                 "mean_age": float(l.age.mean()) if len(l) else None} for i, l in enumerate(self.layers)]


# ---- breeding plan and parent selection (compiled: the draws numpy's calls would make, from the run's Generator) --
@njit(cache=True, nogil=True)
def _plan(h: np.ndarray, fitness: np.ndarray, age: np.ndarray, n_cur: int, n_elite: int, n_top_cur: int,
          n_top_below: int, n: int, tournament: int, p_random: float):
    """Who breeds a new layer from a pool of the layer (rows ``[0, n_cur)``) then the layer below: the layer's
    ``n_elite`` best (:func:`_rank`), the ``n`` children's parents (:func:`_parents`, over the best ``n_top_cur``
    of the layer and ``n_top_below`` of the layer below) and ages (the older parent's + 1), and the parents used
    from the layer and from the layer below (sorted indices within each)."""
    order = _rank(fitness[:n_cur], age[:n_cur])
    below = _rank(fitness[n_cur:], age[n_cur:])
    top = np.concatenate((order[:n_top_cur], below[:n_top_below] + n_cur))
    p1, p2 = _parents(h, fitness, top, n, tournament, p_random)
    child_age = np.maximum(age[p1], age[p2]) + 1
    bred = np.zeros(fitness.shape[0], dtype=np.bool_)
    bred[p1] = True
    bred[p2] = True
    used = np.flatnonzero(bred)
    split = np.searchsorted(used, n_cur)
    return order[:n_elite].copy(), p1, p2, child_age, used[:split].copy(), used[split:] - n_cur


@njit(cache=True, nogil=True)
def _breed_generation(h: np.ndarray, genomes: np.ndarray, fitness: np.ndarray, age: np.ndarray, starts: np.ndarray,
                      reset: bool, n: int, elitism: int, pool_fraction: float, tournament: int, p_random: float,
                      parents_below: bool, deterministic: bool, init_low: np.ndarray, init_high: np.ndarray,
                      integer: np.ndarray, crossover_unit: np.ndarray, n_crossover_units: int, rate: float,
                      scales: int, is_mask: np.ndarray, delta: np.ndarray, clip_low: np.ndarray, clip_high: np.ndarray,
                      mask_positions: np.ndarray, mask_starts: np.ndarray, out: np.ndarray, known: np.ndarray,
                      out_age: np.ndarray, retired_age: np.ndarray) -> None:
    """One ALPS generation after the first (:meth:`ALPS.ask`) for a flat genome, from the old layers (layer i is
    rows ``starts[i]:starts[i + 1]`` of ``genomes``, ``fitness``, ``age``): for each layer from the top down,
    ``n`` rows of ``out`` (elites, then children) with their known fitness and ages, as
    :meth:`ALPS._offspring` (:func:`_plan`, then :func:`models.genome_mutation.breed`) or, for the bottom layer
    on a ``reset`` and for a layer with no parents, a random layer
    (:func:`models.genome_mutation.random_into`), drawing in that order. An elite's age already counts this
    generation (one more if it was a parent, for its layer or the one above); so does ``retired_age``, the
    replaced bottom layer's ages on a reset."""
    n_layers = starts.shape[0] - 1
    bred = np.zeros(genomes.shape[0], dtype=np.bool_)
    for k in range(n_layers):
        i = n_layers - 1 - k
        rows = out[k * n:(k + 1) * n]
        lo, hi = starts[i], starts[i + 1]
        n_cur = hi - lo
        b_lo = starts[i - 1] if i > 0 and parents_below else lo   # the layer below (empty when unused)
        n_below = lo - b_lo
        if (i == 0 and reset) or (n_cur == 0 and n_below == 0):
            random_into(h, init_low, init_high, integer, rows)
            known[k * n:(k + 1) * n] = np.nan
            out_age[k * n:(k + 1) * n] = 0
            continue
        n_elite = min(elitism, n_cur)
        # the pool: the layer, then the layer below (rows b_lo:lo), as ALPS._offspring concatenates them
        pool_f = np.concatenate((fitness[lo:hi], fitness[b_lo:lo]))
        pool_a = np.concatenate((age[lo:hi], age[b_lo:lo]))
        elite, p1, p2, child_age, own, under = _plan(
            h, pool_f, pool_a, n_cur, n_elite, _n_top(pool_fraction, n_cur), _n_top(pool_fraction, n_below),
            n - n_elite, tournament, p_random)
        rows_of = np.concatenate((np.arange(lo, hi), np.arange(b_lo, lo)))   # pool row -> row of ``genomes``
        breed(h, genomes, rows_of[p1], rows_of[p2], crossover_unit, n_crossover_units, True, rate, scales, is_mask,
              delta, integer, clip_low, clip_high, mask_positions, mask_starts, rows[n_elite:])
        bred[lo + own] = True      # the layer's parents: final now (only this layer and the one above use it)
        bred[b_lo + under] = True
        for e in range(n_elite):
            src = lo + elite[e]
            rows[e] = genomes[src]
            known[k * n + e] = fitness[src] if deterministic else np.nan
            out_age[k * n + e] = age[src] + bred[src]
        known[k * n + n_elite:(k + 1) * n] = np.nan
        out_age[k * n + n_elite:(k + 1) * n] = child_age
    for j in range(retired_age.shape[0]):
        retired_age[j] = age[starts[0] + j] + bred[starts[0] + j]


@njit(cache=True, nogil=True)
def _settle_generation(genomes: np.ndarray, fitness: np.ndarray, age: np.ndarray, retired_genomes: np.ndarray,
                       retired_fitness: np.ndarray, retired_age: np.ndarray, n: int, limits: np.ndarray):
    """:meth:`ALPS.tell` of a compiled generation (rows of ``n`` per layer, top layer first, ages final): the new
    layers, then the retired bottom layer (empty: none) moved into layer 2 (:meth:`ALPS._insert`), then the
    promotions from the top layer down (:meth:`ALPS._promote`; ``limits[i]`` is layer i's age limit, one per
    possible layer). Returns the layers bottom first, concatenated: genomes, fitness, age, and where each starts
    (int64[layers + 1])."""
    n_new = fitness.shape[0] // n
    n_rows = fitness.shape[0]
    max_layers = limits.shape[0]
    # each layer as rows of the sources (the generation's rows, then the retired ones), with room for a merge
    src_f = np.concatenate((fitness, retired_fitness))
    src_a = np.concatenate((age, retired_age))
    rows = np.empty((max_layers, 2 * n), dtype=np.int64)
    count = np.zeros(max_layers, dtype=np.int64)
    for i in range(n_new):
        for r in range(n):
            rows[i, r] = (n_new - 1 - i) * n + r
        count[i] = n
    n_layers = _merge_into(rows, count, n_new, 1, np.arange(n_rows, src_f.shape[0]), src_f, src_a, n)
    movers = np.empty(n, dtype=np.int64)
    for i in range(min(n_layers, max_layers - 1) - 1, -1, -1):
        c = count[i]
        if c == 0 or src_a[rows[i, :c]].max() < limits[i]:
            continue
        kept = moved = 0
        for r in range(c):
            s = rows[i, r]
            if src_a[s] >= limits[i]:
                movers[moved] = s
                moved += 1
            else:
                rows[i, kept] = s
                kept += 1
        count[i] = kept
        n_layers = _merge_into(rows, count, n_layers, i + 1, movers[:moved], src_f, src_a, n)
    starts = np.zeros(n_layers + 1, dtype=np.int64)
    for i in range(n_layers):
        starts[i + 1] = starts[i] + count[i]
    out_g = np.empty((starts[n_layers], genomes.shape[1]))
    out_f = np.empty(starts[n_layers])
    out_a = np.empty(starts[n_layers], dtype=np.int64)
    for i in range(n_layers):
        for r in range(count[i]):
            s, j = rows[i, r], starts[i] + r
            out_g[j] = genomes[s] if s < n_rows else retired_genomes[s - n_rows]
            out_f[j] = src_f[s]
            out_a[j] = src_a[s]
    return out_g, out_f, out_a, starts


@njit(cache=True, nogil=True)
def _merge_into(rows: np.ndarray, count: np.ndarray, n_layers: int, i: int, movers: np.ndarray, fitness: np.ndarray,
                age: np.ndarray, n: int) -> int:
    """:meth:`ALPS._insert` on :func:`_settle_generation`'s layers: ``movers`` (source rows) join layer i (created
    when it is the next one; none beyond the last possible layer), which keeps its best ``n`` by :func:`_rank` of
    the layer's rows then the movers. Returns the number of layers."""
    if movers.shape[0] == 0 or i >= rows.shape[0]:
        return n_layers
    while n_layers <= i:
        count[n_layers] = 0
        n_layers += 1
    c = count[i]
    merged = np.concatenate((rows[i, :c], movers))
    order = _rank(fitness[merged], age[merged])
    kept = min(n, merged.shape[0])
    for r in range(kept):
        rows[i, r] = merged[order[r]]
    count[i] = kept
    return n_layers


@njit(cache=True, nogil=True)
def _n_top(fraction: float, n: int) -> int:
    """:meth:`ALPS._n_top`: the best ``fraction`` of a layer of ``n`` (at least one; none of an empty one)."""
    return max(1, math.ceil(fraction * n)) if n else 0


@njit(cache=True, nogil=True)
def _rank(fitness: np.ndarray, age: np.ndarray) -> np.ndarray:
    """:meth:`Layer.ranked` compiled: indices best first (NaN last, as numpy sorts), ties to the older, then to
    the earlier; an insertion sort (layers are a few dozen)."""
    n = fitness.shape[0]
    order = np.arange(n)
    for k in range(1, n):
        x = order[k]
        j = k - 1
        while j >= 0 and _ranks_before(fitness, age, x, order[j]):
            order[j + 1] = order[j]
            j -= 1
        order[j + 1] = x
    return order


@njit(cache=True, nogil=True, inline="always")
def _ranks_before(fitness: np.ndarray, age: np.ndarray, a: int, b: int) -> bool:
    """Whether individual ``a`` ranks strictly before ``b``: higher fitness (a NaN after every number), then
    older, then the smaller index."""
    fa, fb = fitness[a], fitness[b]
    if np.isnan(fa) or np.isnan(fb):
        if np.isnan(fa) != np.isnan(fb):
            return np.isnan(fb)
    elif fa != fb:
        return fa > fb
    if age[a] != age[b]:
        return age[a] > age[b]
    return a < b


@njit(cache=True, nogil=True)
def _parents(h: np.ndarray, fitness: np.ndarray, top: np.ndarray, n: int, tournament: int,
             p_random: float) -> tuple[np.ndarray, np.ndarray]:
    """First parents of ``n`` children, then their second parents, each by :func:`_select` (which see), drawn
    from the bit generator ``h`` (:func:`models.bitgen.handle`)."""
    p1 = np.empty(n, dtype=np.int64)
    p2 = np.empty(n, dtype=np.int64)
    for c in range(n):
        p1[c] = _select(h, fitness, top, -1, tournament, p_random)
    for c in range(n):
        p2[c] = _select(h, fitness, top, p1[c], tournament, p_random)
    return p1, p2


@njit(cache=True, nogil=True)
def _select(h: np.ndarray, fitness: np.ndarray, top: np.ndarray, exclude: int, tournament: int,
            p_random: float) -> int:
    """One parent (§6.4): with probability ``p_random`` a uniform pick from the whole pool (``len(fitness)``),
    else a tournament of ``tournament`` draws with replacement over ``top`` (the best of them, the first on
    ties; a NaN fitness wins as in ``np.argmax``). A second parent (``exclude`` >= 0, the first parent) is never
    the first one when there is any choice. The draws are those of ``rng.random()``, then
    ``rng.integers(size)`` or ``rng.integers(size, size=tournament)``, so the stream is numpy's."""
    n_top = top.shape[0]
    skip = exclude >= 0 and n_top >= 2 and _contains(top, exclude)   # candidates: top without ``exclude``
    n_cand = n_top - 1 if skip else n_top
    if bitgen.random(h) < p_random:
        n_pool = fitness.shape[0]
        if exclude >= 0 and n_pool > 1:
            k = bitgen.integers(h, n_pool - 1)
            return k if k < exclude else k + 1
        return bitgen.integers(h, n_pool)
    best = -1
    for _ in range(tournament):
        k = bitgen.integers(h, n_cand)
        if skip and k >= _position(top, exclude):
            k += 1
        cand = top[k]
        if best < 0:
            best = cand
        elif not np.isnan(fitness[best]) and (np.isnan(fitness[cand]) or fitness[cand] > fitness[best]):
            best = cand
    return best


@njit(cache=True, nogil=True)
def _contains(values: np.ndarray, x: int) -> bool:
    return _position(values, x) >= 0


@njit(cache=True, nogil=True)
def _position(values: np.ndarray, x: int) -> int:
    for i in range(values.shape[0]):
        if values[i] == x:
            return i
    return -1
