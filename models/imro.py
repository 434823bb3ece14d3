"""The IMRO (Input-Merge-Regulate-Output) model (thesis §6.1-6.3, constants of §6.4).

Genome: one float64 vector (:mod:`models.genome`), genes in the order inputs, regulatory, outputs.

    input gene       levels L[N] (0 except L[i] = L_max, §6.3.3), beta            -> N + 1 values
    regulatory gene  mask M[N], weights W[N], alpha, theta, levels L[N], beta, tau -> 3N + 4 values
    output gene      mask M[N], weights W[N], alpha, theta, gamma                  -> 2N + 3 values

§8.2's options, off by default (dims[7:11]): sigma-pi promoters append a pair mask P[Q] and pair weights V[Q]
(Q = N(N-1)/2) to every regulatory and output gene; a receptor mask R[N] follows the output genes; k iterations
of the control step below run per plant step, their last or mean outputs going to the plant, optionally stopping
early once the first output passes an evolved threshold eta (the genome's last value).

Control step (Alg. 6.1): input proteins (value beta * x, lifespan 1) join the stored proteins; merge into the
cell state S; age (tau - 1, expired removed); each regulatory/output gene computes its matching score
m = sum_j M_j W_j S_j (§6.3.1), its activation a (§6.3.2), and regulatory genes with a > 1e-9 emit a protein
(levels L, value beta * a, lifespan tau, §6.3.3) that is merged from the next step on.

Merge (§6.2): for each position j, the proteins with the highest level L_j > 0 set S_j to the mean of their
values; no level above 0 gives S_j = 0. Every protein of a regulatory gene shares that gene's levels, so the
merge works on per-gene value sums and counts.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from models.genome import GenomeLayout, LayoutBuilder

OUTPUT_BOOLEAN = 0
OUTPUT_REAL = 1
BOOLEAN_GAMMA = 0       # §6.3.4: a >= gamma (gamma >= 0) or a <= -gamma (gamma < 0)
BOOLEAN_ACTIVE = 1      # the ppsn2012 code: the gene is active (a > 0)
AGEING_THESIS = 0       # Alg. 6.1: inputs, merge, age, regulate (a protein of lifespan tau is merged tau times)
AGEING_PPSN2012 = 1     # the ppsn2012 code: age, inputs, merge, regulate (merged tau - 1 times)
ITERATIONS_AT = 7       # dims[7]: iterations per control step, dims[8]: 1 = output their mean (§8.2)
SIGMA_PI_AT = 9         # dims[9]: 1 = sigma-pi promoters (§8.2): pair mask P and pair weights V after each gene
RECEPTOR_AT = 10        # dims[10]: 1 = a receptor mask R[N] after the output genes (§8.2)
STOP_AT = 11            # dims[11]: 1 = iterations stop once output 0 exceeds the genome's last value eta (§8.2)


@dataclass(frozen=True)
class IMROConfig:
    """§6.4 constants; mutation ranges are half the initial ranges unless stated."""

    n_inputs: int
    n_outputs: int
    n_regulatory: int = 2
    state_size: int = 8          # N
    level_max: int = 128         # L_max
    lifespan_max: int = 4        # tau_max
    weight_max: float = 8.0      # W_max
    alpha_max: float = 8.0
    beta_max: float = 8.0
    input_beta: float | None = None   # input genes' beta range (default beta_max; the ppsn2012 code: 1)
    gamma_delta: float = 0.1     # §6.3.4: gamma mutates by U(-0.1, 0.1)
    output_mode: int = OUTPUT_BOOLEAN
    boolean_rule: int = BOOLEAN_GAMMA
    ageing: int = AGEING_THESIS
    component_crossover: bool = False  # True: cross whole promoters / activations / protein outputs
    negative_input_levels: bool = False  # input levels start at -L_max, not 0, off their position (ppsn2012)
    iterations: int = 1          # §8.2, sixth point: Alg. 6.1 iterations per control step
    iteration_mean: bool = False  # output the iterations' mean, not the last iteration's
    sigma_pi: bool = False       # §8.2, first point: promoters add masked weighted products of state pairs
    receptor: bool = False       # §8.2, second point: cell positions reserved for regulatory proteins
    iteration_stop: bool = False  # §8.2, sixth point: stop the iterations once output 0 exceeds an evolved eta

    @property
    def input_beta_max(self) -> float:
        return self.beta_max if self.input_beta is None else self.input_beta

    def base_dims(self) -> np.ndarray:
        """dims[0:7]: shape and option codes, shared with IMRO(Landscape)."""
        return np.array([self.n_inputs, self.n_regulatory, self.n_outputs, self.state_size, self.output_mode,
                         self.boolean_rule, self.ageing], dtype=np.int64)

    def dims(self) -> np.ndarray:
        extra = [self.iterations, self.iteration_mean, self.sigma_pi, self.receptor, self.iteration_stop]
        return np.concatenate([self.base_dims(), np.array(extra, dtype=np.int64)])

    def layout(self) -> GenomeLayout:
        n = self.state_size
        if self.n_inputs > n:
            raise ValueError(f"IMRO with N = {n} cannot take {self.n_inputs} inputs (one level each)")
        b = LayoutBuilder()
        part = _Components(b, self.component_crossover)
        half_l = self.level_max // 2
        self._input_genes(b, part)
        for g in range(self.n_regulatory):
            self._promoter(b, part, f"reg{g}")
            with part:
                b.vector(f"reg{g}.L", n, -self.level_max, self.level_max, half_l, integer=True)
                b.scalar(f"reg{g}.beta", -self.beta_max, self.beta_max, self.beta_max / 2)
                # tau in [0, tau_max], mutation +-tau_max/4 (§6.3.3); kept >= 0, a lifespan cannot be negative.
                b.scalar(f"reg{g}.tau", 0, self.lifespan_max, max(self.lifespan_max // 4, 1), integer=True,
                         clip=(0.0, np.inf))
            self._pair_terms(b, part, f"reg{g}")
        for k in range(self.n_outputs):
            self._promoter(b, part, f"out{k}")
            with part:
                b.scalar(f"out{k}.gamma", -1.0, 1.0, self.gamma_delta)
            self._pair_terms(b, part, f"out{k}")
        if self.receptor:
            # §8.2's receptor-like filter (after FGRN's receptor gene, §3.1.4): where R_j = 1 the input proteins
            # take no part in the merge, so position j holds only regulatory proteins. R starts clear (a random
            # genome's inputs reach the cell as in §6.3); a mutation flips one bit, as for a promoter mask.
            with part:
                b.mask("receptor.R", self.state_size, clear=True)
        if self.iteration_stop:
            # §8.2's early stop: a control step's iterations end once output 0 exceeds eta. eta in [0, 1] (the
            # range of every output value: activations, boolean and real outputs), mutation +-0.5 (half its
            # maximum, §6.4's rule), clipped back into [0, 1]; eta = 1 never stops.
            with part:
                b.scalar("stop.eta", 0.0, 1.0, 0.5, clip=(0.0, 1.0))
        return b.build()

    def _pair_terms(self, b: LayoutBuilder, part: _Components, name: str) -> None:
        """Sigma-pi promoter terms (§8.2, first point; Schilstra and Bolouri 2002), after the gene's other
        parameters so that every offset inside a gene stays as in §6.3: a mask P over the N(N-1)/2 position
        pairs j < k (one mutation unit, like M) and their weights V. V starts in [-W_max / beta_max,
        W_max / beta_max] (i.e. [-1, 1]) and mutates by half that: a product of two state values, each up to
        beta_max in size, then weighs about as much as one weighted value W_j S_j."""
        if not self.sigma_pi:
            return
        q = self.state_size * (self.state_size - 1) // 2
        v_max = self.weight_max / self.beta_max
        with part:
            b.mask(f"{name}.P", q)
            b.vector(f"{name}.V", q, -v_max, v_max, v_max / 2)

    def _input_genes(self, b: LayoutBuilder, part: _Components) -> None:
        """Input genes (§6.3.3): levels 0 but L_max at the input's own position (mutation +-L_max/2), beta."""
        for i in range(self.n_inputs):
            # §6.3.3: 0 (absent, one positive mutation from present); the ppsn2012 code: -L_max
            levels = [-float(self.level_max) if self.negative_input_levels else 0.0] * self.state_size
            levels[i] = float(self.level_max)
            with part:
                b.fixed_vector(f"in{i}.L", levels, self.level_max // 2, integer=True)
            with part:
                b.scalar(f"in{i}.beta", -self.input_beta_max, self.input_beta_max, self.input_beta_max / 2)

    def _promoter(self, b: LayoutBuilder, part: _Components, name: str) -> None:
        n = self.state_size
        with part:
            b.mask(f"{name}.M", n)
            b.vector(f"{name}.W", n, -self.weight_max, self.weight_max, self.weight_max / 2)
        with part:
            b.scalar(f"{name}.alpha", -self.alpha_max, self.alpha_max, self.alpha_max / 2)
            # theta in [-1, 1], mutation +-0.5, clipped back into [-1, 1] (§6.3.2).
            b.scalar(f"{name}.theta", -1.0, 1.0, 0.5, clip=(-1.0, 1.0))


class _Components:
    """``with part:`` groups the parameters added inside into one crossover unit when enabled."""

    def __init__(self, builder: LayoutBuilder, enabled: bool) -> None:
        self.builder = builder
        self.enabled = enabled

    def __enter__(self) -> None:
        if self.enabled:
            self.builder.begin_component()

    def __exit__(self, *exc) -> None:
        if self.enabled:
            self.builder.end_component()


@njit(cache=True, error_model="numpy", _nrt=False)
def activation(m: float, alpha: float, theta: float) -> float:
    """§6.3.2: a in [0, 1] from the matching score m, scale alpha and threshold theta in [-1, 1]."""
    v = (math.tanh(alpha * m) + 1.0) / 2.0
    if theta >= 0.0:
        # theta -> 1: the formula's limit, a step at v = theta (the ppsn2012 code returns 1.0 here instead;
        # measured as a DPB variant in docs/reproduction.md: no better)
        if theta >= 0.999999:
            return 1.0 if v >= theta else 0.0
        return (max(v, theta) - theta) / (1.0 - theta)
    if -theta <= 1e-7:
        return 0.0
    return min(v, -theta) / -theta


@njit(cache=True, error_model="numpy", _nrt=False)
def scalar_output(a: float, gamma: float, mode: int) -> float:
    """§6.3.4. Boolean as 1.0/0.0. Real: max(a - g, 0) for g >= 0; for g < 0 the printed formula is garbled,
    we use the original code's -(min(a, -g) + g), which lies in [0, |g|]."""
    if mode == 0:
        if gamma >= 0.0:
            return 1.0 if a >= gamma else 0.0
        return 1.0 if a <= -gamma else 0.0
    if gamma >= 0.0:
        return max(a - gamma, 0.0)
    return -(min(a, -gamma) + gamma)


@njit(cache=True)
def max_lifespan(genome: np.ndarray, dims: np.ndarray) -> int:
    """Largest regulatory lifespan tau in the genome (at least 1): the protein store's depth."""
    return _max_lifespan(genome, 0, dims)


@njit(cache=True)
def work_size(genome: np.ndarray, dims: np.ndarray) -> int:
    """Length of the flat controller state (see :func:`_plan`); the cell state S[N] is its last N values."""
    return _plan(genome, 0, dims, genome, 0, False)


@njit(cache=True)
def reset(genome: np.ndarray, dims: np.ndarray, work: np.ndarray) -> None:
    """Empty protein store and cell state; the genome's merge and matching plan."""
    _reset(genome, 0, dims, work, 0)


@njit(cache=True)
def step(genome: np.ndarray, dims: np.ndarray, work: np.ndarray, obs: np.ndarray, outputs: np.ndarray) -> None:
    """One IMRO control iteration (Alg. 6.1); writes ``outputs`` (float64[n_out])."""
    _step(genome, 0, dims, work, 0, obs, 0, outputs, 0)


# ---- the compiled controller --------------------------------------------------------------------------------
# The genome is constant during a rollout, so reset() compiles it into a plan stored in ``work``:
#   - per cell position j, the input genes with the highest level L_j > 0 (the merge's winners among the input
#     proteins, whose levels never change) and that level, and the regulatory genes that can take part at j at
#     all (L_j > 0 and L_j >= the input winners' level; the others can neither win nor tie);
#   - per regulatory / output gene, the positions of its mask (M_j > 0.5) with their weights W_j.
# step() then performs exactly the floating-point operations of the plain loops (the same sums in the same
# order), skipping only comparisons whose outcome is fixed by the genome: the results are the same bits.
#
# Flat state, at offsets from the controller's block ``work[w0:]``:
#   header[3]: T, offset of S, offset of the gene lists;
#   ttl[n_reg * T], value[n_reg * T], sum[n_reg], count[n_reg]: the protein store (as before);
#   per position j: (w = input winners, c = regulatory candidates, input level), w x (input, beta),
#   c x (gene, level);
#   per regulatory then output gene: (k = mask size), k x (position, weight), and with sigma-pi
#   (p = masked pairs), p x (j, k, V_jk);
#   S[N], the cell state: the block's last N values.
# Integers are stored as float64 (exact). The public functions take whole arrays; the underscored ones take
# offsets, so that the rollouts of a batch share flat buffers (an array view made in reference-counted code
# costs atomic reference-count updates), and are compiled without reference counting (_nrt=False) and with
# error_model="numpy" (no raise path: every division here has a nonzero divisor).
HEADER = 3
_U = np.uint64          # unsigned index arithmetic (see _step)
_1 = np.uint64(1)
_2 = np.uint64(2)
_3 = np.uint64(3)


@njit(cache=True, error_model="numpy", _nrt=False)
def pair_count(dims: np.ndarray) -> int:
    """Sigma-pi position pairs per promoter: N(N-1)/2, or 0 without sigma-pi (the thesis)."""
    if dims.shape[0] > SIGMA_PI_AT and dims[SIGMA_PI_AT] == 1:
        return dims[3] * (dims[3] - 1) // 2
    return 0


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
def gene_sizes(dims: np.ndarray) -> tuple[int, int, int]:
    """Values per input, regulatory and output gene (module docstring); sigma-pi adds 2Q to the last two."""
    n, q = dims[3], pair_count(dims)
    return n + 1, 3 * n + 4 + 2 * q, 2 * n + 3 + 2 * q


@njit(cache=True, error_model="numpy", _nrt=False)
def _max_lifespan(genome: np.ndarray, g0: int, dims: np.ndarray) -> int:
    n_in, n_reg, n = dims[0], dims[1], dims[3]
    in_sz, reg_sz, _ = gene_sizes(dims)
    t = 1
    for g in range(n_reg):
        tau = int(genome[g0 + n_in * in_sz + g * reg_sz + 3 * n + 3])
        if tau > t:
            t = tau
    return t


@njit(cache=True, error_model="numpy", _nrt=False)
def top_input_level(genome: np.ndarray, g0: int, n_in: int, n: int, j: int) -> float:
    """The highest input-protein level at state position j (0 if none is above 0)."""
    best = 0.0
    for i in range(n_in):
        lvl = genome[g0 + i * (n + 1) + j]
        if lvl > best:
            best = lvl
    return best


@njit(cache=True, error_model="numpy", _nrt=False)
def _plan(genome: np.ndarray, g0: int, dims: np.ndarray, work: np.ndarray, w0: int, write: bool) -> int:
    """Size of the controller's block; with ``write``, writes the header and the plan into ``work[w0:]``."""
    n_in, n_reg, n_out, n = dims[0], dims[1], dims[2], dims[3]
    q = pair_count(dims)
    in_sz, reg_sz, out_sz = gene_sizes(dims)
    reg0 = g0 + n_in * in_sz
    out0 = reg0 + n_reg * reg_sz
    t_cap = _max_lifespan(genome, g0, dims)
    receptor = dims.shape[0] > RECEPTOR_AT and dims[RECEPTOR_AT] == 1
    r0 = out0 + n_out * out_sz                  # the receptor mask, after the output genes
    p = w0 + HEADER + 2 * n_reg * t_cap + 2 * n_reg
    for j in range(n):
        reserved = receptor and genome[r0 + j] > 0.5   # §8.2: input proteins do not merge at j
        best = 0.0 if reserved else top_input_level(genome, g0, n_in, n, j)
        rec = p
        p += 3
        wins = 0
        for i in range(n_in):
            lvl = genome[g0 + i * in_sz + j]
            if not reserved and lvl == best and lvl > 0.0:
                if write:
                    work[p] = i
                    work[p + 1] = genome[g0 + i * in_sz + n]
                p += 2
                wins += 1
        cands = 0
        for g in range(n_reg):
            lvl = genome[reg0 + g * reg_sz + 2 * n + 2 + j]
            if lvl > 0.0 and lvl >= best:
                if write:
                    work[p] = g
                    work[p + 1] = lvl
                p += 2
                cands += 1
        if write:
            work[rec] = wins
            work[rec + 1] = cands
            work[rec + 2] = best
    genes = p
    for k in range(n_reg + n_out):
        base = reg0 + k * reg_sz if k < n_reg else out0 + (k - n_reg) * out_sz
        rec = p
        p += 1
        cnt = 0
        for j in range(n):
            if genome[base + j] > 0.5:
                if write:
                    work[p] = j
                    work[p + 1] = genome[base + n + j]
                p += 2
                cnt += 1
        if write:
            work[rec] = cnt
        if q > 0:   # sigma-pi: (pairs, pairs x (j, k, V_jk)), the pair block at the end of the gene
            pairs = base + (reg_sz if k < n_reg else out_sz) - 2 * q
            rec = p
            p += 1
            cnt = 0
            i = 0
            for j in range(n):
                for l in range(j + 1, n):
                    if genome[pairs + i] > 0.5:
                        if write:
                            work[p] = j
                            work[p + 1] = l
                            work[p + 2] = genome[pairs + q + i]
                        p += 3
                        cnt += 1
                    i += 1
            if write:
                work[rec] = cnt
    if write:
        work[w0] = t_cap
        work[w0 + 1] = p - w0
        work[w0 + 2] = genes - w0
    return p + n - w0


@njit(cache=True, error_model="numpy", _nrt=False)
def _reset(genome: np.ndarray, g0: int, dims: np.ndarray, work: np.ndarray, w0: int) -> None:
    """Empty protein store and cell state, and the plan, in ``work[w0:]``."""
    n_reg, n = dims[1], dims[3]
    t_cap = _max_lifespan(genome, g0, dims)
    for k in range(w0 + HEADER, w0 + HEADER + 2 * n_reg * t_cap + 2 * n_reg):
        work[k] = 0.0
    size = _plan(genome, g0, dims, work, w0, True)
    for k in range(w0 + size - n, w0 + size):
        work[k] = 0.0


@njit(cache=True, error_model="numpy", _nrt=False)
def _bound(genome: np.ndarray, g0: int, dims: np.ndarray) -> int:
    """An upper bound of the block size of any genome with this store depth (the plan at its largest)."""
    n_in, n_reg, n_out, n = dims[0], dims[1], dims[2], dims[3]
    t_cap = _max_lifespan(genome, g0, dims)
    q = pair_count(dims)
    pairs = (n_reg + n_out) * (1 + 3 * q) if q > 0 else 0
    return (HEADER + 2 * n_reg * t_cap + 2 * n_reg + n * (3 + 2 * n_in + 2 * n_reg) + (n_reg + n_out) * (1 + 2 * n)
            + pairs + n)


@njit(cache=True, error_model="numpy", _nrt=False)
def _step(genome: np.ndarray, g0: int, dims: np.ndarray, work: np.ndarray, w0: int, obs: np.ndarray, o0: int,
          outputs: np.ndarray, u0: int) -> None:
    """:func:`step` on the genome at ``genome[g0:]``, the state at ``work[w0:]``, the observation at ``obs[o0:]``,
    writing ``outputs[u0:]``: k = dims[7] iterations of Alg. 6.1 on the same observation (§8.2, sixth point; 1 in
    the thesis), the outputs of the last or, with dims[8] = 1, their mean (for boolean outputs: the share of
    iterations that said true, so bang-bang pushes with the majority)."""
    k = dims[ITERATIONS_AT] if dims.shape[0] > ITERATIONS_AT else 1
    if k == 1:                  # the thesis's case, with the accumulation compiled out
        _iterate(genome, g0, dims, work, w0, obs, o0, outputs, u0, False)
        return
    mean = dims[ITERATIONS_AT + 1] == 1
    eta = 2.0                   # above every output value: no early stop
    if dims.shape[0] > STOP_AT and dims[STOP_AT] == 1:
        eta = genome[g0 + genome_size(dims) - 1]
    ran = k
    for i in range(k):
        first = _iterate(genome, g0, dims, work, w0, obs, o0, outputs, u0, mean and i > 0)
        if first > eta:         # §8.2: the first output passed the evolved threshold
            ran = i + 1
            break
    if mean:
        for j in range(dims[2]):
            outputs[u0 + j] /= ran


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
def genome_size(dims: np.ndarray) -> int:
    """Values in a genome with these dims (module docstring; the receptor mask and eta are optional)."""
    n_in, n_reg, n_out, n = dims[0], dims[1], dims[2], dims[3]
    in_sz, reg_sz, out_sz = gene_sizes(dims)
    size = n_in * in_sz + n_reg * reg_sz + n_out * out_sz
    if dims.shape[0] > RECEPTOR_AT and dims[RECEPTOR_AT] == 1:
        size += n
    if dims.shape[0] > STOP_AT and dims[STOP_AT] == 1:
        size += 1
    return size


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
def _iterate(genome: np.ndarray, g0: int, dims: np.ndarray, work: np.ndarray, w0: int, obs: np.ndarray, o0: int,
             outputs: np.ndarray, u0: int, accumulate: bool) -> float:
    """One iteration of Alg. 6.1, writing (or with ``accumulate`` adding to) ``outputs[u0:]``; returns this
    iteration's value of output 0 (the early stop's test). (Views are free
    without reference counting; unsigned indices need no negative-index wraparound code, which otherwise doubles
    the instructions of these short loops.)"""
    n_in, n_reg, n_out, n, mode = dims[0], dims[1], dims[2], dims[3], dims[4]
    boolean_active = dims[5] == BOOLEAN_ACTIVE
    age_first = dims[6] == AGEING_PPSN2012
    q = pair_count(dims)
    in_sz, reg_sz, out_sz = gene_sizes(dims)
    st = work[w0:]
    x = obs[o0:]
    y = outputs[u0:]
    reg = _U(g0 + n_in * in_sz)                 # genome offsets of the regulatory and output genes
    out = reg + _U(n_reg * reg_sz)
    alpha_at = _U(2 * n)                        # parameter offsets within a gene
    beta_at = _U(3 * n + 2)
    tau_at = _U(3 * n + 3)
    t_cap = int(st[0])
    cell = _U(int(st[1]))
    gp = _U(int(st[2]))
    ttl0 = _U(HEADER)
    val0 = ttl0 + _U(n_reg * t_cap)
    sum0 = val0 + _U(n_reg * t_cap)
    cnt0 = sum0 + _U(n_reg)
    p = cnt0 + _U(n_reg)
    if age_first:
        _age(st, ttl0, _U(n_reg * t_cap))
        for g in range(n_reg):
            _recount(st, _U(g), ttl0 + _U(g * t_cap), val0 + _U(g * t_cap), _U(t_cap), sum0, cnt0)
    # merge the input proteins and the stored regulatory proteins into the cell state (§6.2)
    for j in range(n):
        wins = int(st[p])
        cands = int(st[p + _1])
        best = st[p + _2]
        p += _3
        total = 0.0
        count = 0.0
        if wins > 0:
            total = st[p + _1] * x[_U(int(st[p]))]
            count = 1.0
            p += _2
            for _ in range(1, wins):
                total += st[p + _1] * x[_U(int(st[p]))]
                count += 1.0
                p += _2
        for _ in range(cands):
            g = _U(int(st[p]))
            lvl = st[p + _1]
            p += _2
            c = st[cnt0 + g]
            if c == 0.0:
                continue
            if lvl > best:
                best = lvl
                total = st[sum0 + g]
                count = c
            elif lvl == best:
                total += st[sum0 + g]
                count += c
        st[cell + _U(j)] = total / count if count > 0.0 else 0.0
    if not age_first:
        _age(st, ttl0, _U(n_reg * t_cap))  # input proteins have lifespan 1 and are never stored
    # regulatory genes: activation, then emission of a protein merged from the next step on (§6.3.3)
    for g in range(n_reg):
        gene = reg + _U(g * reg_sz)
        cnt = int(st[gp])
        gp += _1
        tau = math.floor(genome[gene + tau_at])
        if not tau >= 1.0:
            # a protein with lifespan 0 would expire before its first merge: the gene never emits, its store
            # stays empty and its activation is not needed
            gp += _U(2 * cnt)
            if q > 0:
                gp += _U(1 + 3 * int(st[gp]))
            continue
        m = 0.0
        for _ in range(cnt):
            m += st[gp + _1] * st[cell + _U(int(st[gp]))]
            gp += _2
        if q > 0:
            m, gp = _pair_sum(st, gp, cell, m)
        a = activation(m, genome[gene + alpha_at], genome[gene + alpha_at + _1])
        slots = ttl0 + _U(g * t_cap)
        vals = val0 + _U(g * t_cap)
        if a > 1e-9:
            for s in range(t_cap):
                if st[slots + _U(s)] <= 0.0:
                    st[slots + _U(s)] = tau
                    st[vals + _U(s)] = genome[gene + beta_at] * a
                    break
        _recount(st, _U(g), slots, vals, _U(t_cap), sum0, cnt0)
    # output genes: a deactivated gene outputs 0 (§6.1.2)
    first = 0.0
    for k in range(n_out):
        gene = out + _U(k * out_sz)
        cnt = int(st[gp])
        gp += _1
        m = 0.0
        for _ in range(cnt):
            m += st[gp + _1] * st[cell + _U(int(st[gp]))]
            gp += _2
        if q > 0:
            m, gp = _pair_sum(st, gp, cell, m)
        a = activation(m, genome[gene + alpha_at], genome[gene + alpha_at + _1])
        if a <= 0.0:
            v = 0.0
        elif mode == OUTPUT_BOOLEAN and boolean_active:
            v = 1.0
        else:
            v = scalar_output(a, genome[gene + alpha_at + _2], mode)
        y[k] = y[k] + v if accumulate else v
        if k == 0:
            first = v
    return first


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
def _pair_sum(st: np.ndarray, gp: int, cell: int, m: float) -> tuple[float, int]:
    """Adds a promoter's sigma-pi terms sum V_jk S_j S_k (§8.2) to the matching score m, reading the plan's
    (pairs, pairs x (j, k, V_jk)) record at ``st[gp:]``; returns m and the offset after the record."""
    cnt = int(st[gp])
    gp += _1
    for _ in range(cnt):
        m += st[gp + _2] * st[cell + _U(int(st[gp]))] * st[cell + _U(int(st[gp + _1]))]
        gp += _3
    return m, gp


@njit(cache=True, error_model="numpy", _nrt=False)
def _age(work: np.ndarray, start: int, n: int) -> None:
    """Decrement every stored protein's time to live; 0 means expired."""
    for k in range(n):
        s = start + _U(k)
        if work[s] > 0.0:
            work[s] -= 1.0


@njit(cache=True, error_model="numpy", _nrt=False)
def _recount(work: np.ndarray, g: int, ttl_at: int, val_at: int, t_cap: int, sum0: int, cnt0: int) -> None:
    """Sum and count of gene g's live proteins (they share the gene's levels, so merge needs only these)."""
    total = 0.0
    count = 0.0
    for k in range(t_cap):
        if work[ttl_at + _U(k)] > 0.0:
            total += work[val_at + _U(k)]
            count += 1.0
    work[sum0 + g] = total
    work[cnt0 + g] = count
