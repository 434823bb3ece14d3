"""IMRO(Landscape), thesis §7.1: the IMRO model of §6 whose regulatory protein levels are a landscape protein.

A regulatory gene's level array L[N] is replaced by a landscape protein definition (§5.3, Table 5.2) of length
W = 224 = 8 x 28; the merge of §6.2 runs unchanged over the W positions (per position the proteins with the
highest level > 0 give the mean of their values; none -> 0), and the merged W-array is cut into N = 8 portions
of 28 whose means form the cell state S presented to the promoters. Everything else (promoters, activation,
protein values and lifespans, outputs, the option codes) is :mod:`models.imro`'s.

Genome, genes in the order inputs, regulatory, outputs:

    input gene       levels L[N] (0 except L[i] = L_max), beta                         -> N + 1 values
    regulatory gene  mask M[N], weights W[N], alpha, theta, landscape (p1, p2, h1, h2, pb, wb), beta, tau
                                                                                       -> 2N + 10 values
    output gene      mask M[N], weights W[N], alpha, theta, gamma                      -> 2N + 3 values

An input gene's level L_j covers portion j of the W positions (28 each): §7.1 changes only the regulatory
protein output, so the input proteins keep their N levels, spread over the portions they stand for.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from models import proteins
from models.genome import GenomeLayout, LayoutBuilder
from models.imro import (
    AGEING_PPSN2012,
    BOOLEAN_ACTIVE,
    OUTPUT_BOOLEAN,
    IMROConfig,
    _Components,
    activation,
    scalar_output,
    top_input_level,
)

WIDTH = 224      # §7.1: 225 - 1, a multiple of N = 8
LANDSCAPE_PARAMS = 6
HEADER = 2       # T (store depth), offset of S
# With at most this many regulatory genes the merge reads a per-genome winner table (one row per set of
# present genes, built on first use) instead of comparing levels at all 224 positions every step.
TABLE_MAX_REGULATORY = 3


@dataclass(frozen=True)
class IMROLandscapeConfig(IMROConfig):
    """§6.4 constants, landscape proteins of Table 5.2 on a 224-long array (§7.1)."""

    width: int = WIDTH

    def dims(self) -> np.ndarray:
        return np.concatenate([self.base_dims(), np.array([self.width], dtype=np.int64)])

    def layout(self) -> GenomeLayout:
        n = self.state_size
        if self.n_inputs > n:
            raise ValueError(f"IMRO with N = {n} cannot take {self.n_inputs} inputs (one level each)")
        if self.width % n:
            raise ValueError(f"the landscape width {self.width} must be a multiple of N = {n}")
        rules = proteins.rules(proteins.ENC_LANDSCAPE, 1, self.width)
        names = proteins.param_names(proteins.ENC_LANDSCAPE)
        b = LayoutBuilder()
        part = _Components(b, self.component_crossover)
        self._input_genes(b, part)
        for g in range(self.n_regulatory):
            self._promoter(b, part, f"reg{g}")
            with part:
                for k in range(LANDSCAPE_PARAMS):
                    b.scalar(f"reg{g}.{names[k]}", rules.init_low[k], rules.init_high[k], rules.delta[k],
                             integer=True, clip=(rules.clip_low[k], rules.clip_high[k]))
                b.scalar(f"reg{g}.beta", -self.beta_max, self.beta_max, self.beta_max / 2)
                b.scalar(f"reg{g}.tau", 0, self.lifespan_max, max(self.lifespan_max // 4, 1), integer=True,
                         clip=(0.0, np.inf))
        for k in range(self.n_outputs):
            self._promoter(b, part, f"out{k}")
            with part:
                b.scalar(f"out{k}.gamma", -1.0, 1.0, self.gamma_delta)
        return b.build()


# ---- the compiled controller --------------------------------------------------------------------------------
# Block in ``work[w0:]``: header[2] (T, offset of S); ttl[n_reg * T], value[n_reg * T], sum[n_reg], count[n_reg]
# (the protein store, as models.imro); levels[n_reg * W] (the landscape proteins, built at reset); S[N].
@njit(cache=True, error_model="numpy", _nrt=False)
def _age(work: np.ndarray, start: int, n: int) -> None:
    for k in range(start, start + n):
        if work[k] > 0.0:
            work[k] -= 1.0


@njit(cache=True, error_model="numpy", _nrt=False)
def _recount(work: np.ndarray, g: int, ttl_at: int, val_at: int, t_cap: int, sum0: int, cnt0: int) -> None:
    """Sum and count of gene g's live proteins (they share the gene's landscape)."""
    total = 0.0
    count = 0.0
    for k in range(t_cap):
        if work[ttl_at + k] > 0.0:
            total += work[val_at + k]
            count += 1.0
    work[sum0 + g] = total
    work[cnt0 + g] = count


@njit(cache=True, error_model="numpy", _nrt=False)
def _max_lifespan(genome: np.ndarray, g0: int, dims: np.ndarray) -> int:
    n_in, n_reg, n = dims[0], dims[1], dims[3]
    in_sz, reg_sz = n + 1, 2 * n + 10
    t = 1
    for g in range(n_reg):
        tau = int(genome[g0 + n_in * in_sz + g * reg_sz + 2 * n + 9])
        if tau > t:
            t = tau
    return t


@njit(cache=True, error_model="numpy", _nrt=False)
def _table_size(n_reg: int, width: int) -> int:
    """Winner table (2^R rows of W codes, R = regulatory genes), its row flags, and the 3 x 2^(R+1) scratch
    of per-code totals, counts and means; 0 when R is above TABLE_MAX_REGULATORY (levels compared instead)."""
    if n_reg > TABLE_MAX_REGULATORY:
        return 0
    return (1 << n_reg) * (width + 1) + 3 * (2 << n_reg)


@njit(cache=True, error_model="numpy", _nrt=False)
def _bound(genome: np.ndarray, g0: int, dims: np.ndarray) -> int:
    n_reg, n, width = dims[1], dims[3], dims[7]
    t_cap = _max_lifespan(genome, g0, dims)
    return HEADER + 2 * n_reg * t_cap + 2 * n_reg + n_reg * width + _table_size(n_reg, width) + n


@njit(cache=True, error_model="numpy", _nrt=False)
def _winners(genome: np.ndarray, g0: int, dims: np.ndarray, work: np.ndarray, lv0: int, row: int,
             present: int) -> None:
    """Row ``present`` of the winner table: per position, the set of sources holding the highest level > 0
    (§6.2), bit 0 for the input genes of the position's portion (tied inputs together), bit 1 + g for
    regulatory gene g if it is in ``present``; 0 = no level above 0 (state 0)."""
    n_in, n_reg, n, width = dims[0], dims[1], dims[3], dims[7]
    portion = width // n
    for j in range(n):
        top = top_input_level(genome, g0, n_in, n, j)
        for q in range(j * portion, (j + 1) * portion):
            best = top
            code = 1 if top > 0.0 else 0
            for g in range(n_reg):
                if (present >> g) & 1 == 0:
                    continue
                lvl = work[lv0 + g * width + q]
                if lvl > best:
                    best = lvl
                    code = 1 << (g + 1)
                elif lvl == best and lvl > 0.0:
                    code |= 1 << (g + 1)
            work[row + q] = code


@njit(cache=True, error_model="numpy", _nrt=False)
def _reset(genome: np.ndarray, g0: int, dims: np.ndarray, work: np.ndarray, w0: int) -> None:
    """Empty protein store and cell state; every regulatory landscape protein built once."""
    n_in, n_reg, n, width = dims[0], dims[1], dims[3], dims[7]
    in_sz, reg_sz = n + 1, 2 * n + 10
    t_cap = _max_lifespan(genome, g0, dims)
    size = _bound(genome, g0, dims)
    for k in range(w0, w0 + size):
        work[k] = 0.0
    work[w0] = t_cap
    work[w0 + 1] = size - n
    lv0 = w0 + HEADER + 2 * n_reg * t_cap + 2 * n_reg
    for g in range(n_reg):
        proteins.build(proteins.ENC_LANDSCAPE, genome, g0 + n_in * in_sz + g * reg_sz + 2 * n + 2, 1, width, work,
                       lv0 + g * width)


@njit(cache=True, error_model="numpy", _nrt=False)
def _inputs_of_portion(genome: np.ndarray, g0: int, n_in: int, n: int, j: int, obs: np.ndarray, o0: int):
    """(best level, total value, count) of the input proteins at portion j: the highest level > 0 wins,
    equal levels join (§6.2), in input order."""
    in_sz = n + 1
    best = 0.0
    total = 0.0
    count = 0.0
    for i in range(n_in):
        lvl = genome[g0 + i * in_sz + j]
        if lvl > best:
            best = lvl
            total = genome[g0 + i * in_sz + n] * obs[o0 + i]
            count = 1.0
        elif lvl == best and lvl > 0.0:
            total += genome[g0 + i * in_sz + n] * obs[o0 + i]
            count += 1.0
    return best, total, count


@njit(cache=True, error_model="numpy", _nrt=False)
def _merge_by_levels(genome: np.ndarray, g0: int, dims: np.ndarray, work: np.ndarray, obs: np.ndarray, o0: int,
                     sum0: int, cnt0: int, lv0: int, cell: int) -> None:
    """The §6.2 merge at every position by comparing levels, then the N portion means (§7.1)."""
    n_in, n_reg, n, width = dims[0], dims[1], dims[3], dims[7]
    portion = width // n
    for j in range(n):
        acc = 0.0
        x_best, x_total, x_count = _inputs_of_portion(genome, g0, n_in, n, j, obs, o0)
        for q in range(j * portion, (j + 1) * portion):
            best, total, count = x_best, x_total, x_count
            for g in range(n_reg):
                c = work[cnt0 + g]
                if c == 0.0:
                    continue
                lvl = work[lv0 + g * width + q]
                if lvl > best:
                    best = lvl
                    total = work[sum0 + g]
                    count = c
                elif lvl == best and lvl > 0.0:
                    total += work[sum0 + g]
                    count += c
            acc += total / count if count > 0.0 else 0.0
        work[cell + j] = acc / portion


@njit(cache=True, error_model="numpy", _nrt=False)
def _merge_by_table(genome: np.ndarray, g0: int, dims: np.ndarray, work: np.ndarray, obs: np.ndarray, o0: int,
                    sum0: int, cnt0: int, lv0: int, cell: int) -> None:
    """The same merge read from the winner table of the present regulatory genes: per portion, the total,
    count and mean of every source set once, then the positions' means added in position order (the sums
    run in the same order as _merge_by_levels, so the cell state is bit-identical)."""
    n_in, n_reg, n, width = dims[0], dims[1], dims[3], dims[7]
    portion = width // n
    rows = 1 << n_reg
    codes = 2 << n_reg
    tab0 = lv0 + n_reg * width
    flag0 = tab0 + rows * width
    tot0 = flag0 + rows
    num0 = tot0 + codes
    mean0 = num0 + codes
    present = 0
    for g in range(n_reg):
        if work[cnt0 + g] != 0.0:
            present |= 1 << g
    row = tab0 + present * width
    if work[flag0 + present] == 0.0:
        _winners(genome, g0, dims, work, lv0, row, present)
        work[flag0 + present] = 1.0
    work[mean0] = 0.0
    for j in range(n):
        _, x_total, x_count = _inputs_of_portion(genome, g0, n_in, n, j, obs, o0)
        for code in range(1, codes):
            high = 0
            while (code >> (high + 1)) != 0:
                high += 1
            if high == 0:
                t, c = x_total, x_count
            else:
                t, c = work[sum0 + high - 1], work[cnt0 + high - 1]
            rest = code ^ (1 << high)
            if rest != 0:
                t = work[tot0 + rest] + t
                c = work[num0 + rest] + c
            work[tot0 + code] = t
            work[num0 + code] = c
            work[mean0 + code] = t / c if c > 0.0 else 0.0
        acc = 0.0
        for q in range(j * portion, (j + 1) * portion):
            acc += work[mean0 + int(work[row + q])]
        work[cell + j] = acc / portion


@njit(cache=True, error_model="numpy", _nrt=False)
def _step(genome: np.ndarray, g0: int, dims: np.ndarray, work: np.ndarray, w0: int, obs: np.ndarray, o0: int,
          outputs: np.ndarray, u0: int) -> None:
    """One IMRO(Landscape) control iteration (Alg. 6.1 with the §7.1 merge); writes ``outputs[u0:]``."""
    n_in, n_reg, n_out, n, mode = dims[0], dims[1], dims[2], dims[3], dims[4]
    boolean_active = dims[5] == BOOLEAN_ACTIVE
    age_first = dims[6] == AGEING_PPSN2012
    in_sz, reg_sz, out_sz = n + 1, 2 * n + 10, 2 * n + 3
    reg = g0 + n_in * in_sz
    out = reg + n_reg * reg_sz
    t_cap = int(work[w0])
    cell = w0 + int(work[w0 + 1])
    ttl0 = w0 + HEADER
    val0 = ttl0 + n_reg * t_cap
    sum0 = val0 + n_reg * t_cap
    cnt0 = sum0 + n_reg
    lv0 = cnt0 + n_reg
    if age_first:
        _age(work, ttl0, n_reg * t_cap)
        for g in range(n_reg):
            _recount(work, g, ttl0 + g * t_cap, val0 + g * t_cap, t_cap, sum0, cnt0)
    # merge over the W positions (§6.2), then the mean of each portion of 28 (§7.1)
    if n_reg <= TABLE_MAX_REGULATORY:
        _merge_by_table(genome, g0, dims, work, obs, o0, sum0, cnt0, lv0, cell)
    else:
        _merge_by_levels(genome, g0, dims, work, obs, o0, sum0, cnt0, lv0, cell)
    if not age_first:
        _age(work, ttl0, n_reg * t_cap)
    # regulatory genes: activation, then emission of a protein merged from the next step on (§6.3.3)
    for g in range(n_reg):
        gene = reg + g * reg_sz
        tau = np.floor(genome[gene + 2 * n + 9])
        if not tau >= 1.0:
            continue
        m = 0.0
        for j in range(n):
            if genome[gene + j] > 0.5:
                m += genome[gene + n + j] * work[cell + j]
        a = activation(m, genome[gene + 2 * n], genome[gene + 2 * n + 1])
        slots = ttl0 + g * t_cap
        vals = val0 + g * t_cap
        if a > 1e-9:
            for s in range(t_cap):
                if work[slots + s] <= 0.0:
                    work[slots + s] = tau
                    work[vals + s] = genome[gene + 2 * n + 8] * a
                    break
        _recount(work, g, slots, vals, t_cap, sum0, cnt0)
    for k in range(n_out):
        gene = out + k * out_sz
        m = 0.0
        for j in range(n):
            if genome[gene + j] > 0.5:
                m += genome[gene + n + j] * work[cell + j]
        a = activation(m, genome[gene + 2 * n], genome[gene + 2 * n + 1])
        if a <= 0.0:
            outputs[u0 + k] = 0.0
        elif mode == OUTPUT_BOOLEAN and boolean_active:
            outputs[u0 + k] = 1.0
        else:
            outputs[u0 + k] = scalar_output(a, genome[gene + 2 * n + 2], mode)
