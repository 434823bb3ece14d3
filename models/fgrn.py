"""Bentley's fractal gene regulatory network (FGRN), thesis §3.1 (Alg. 3.2) and §4.1 (Alg. 4.1), with the §4.4
input ranges, the §4.5 behavioural concentration check and any protein encoding of §5 (:mod:`models.proteins`).

Genome (one float64 vector of fixed size, so that it travels as a plain array): ``[n_genes, gene_0, ...,
gene_{max-1}]``, each gene a record ``[type, AT, CT, promoter definition[P], output definition[P]]``; records
past ``n_genes`` are zero. ``type`` is a 4-bit mask (B = 1, R = 2, C = 4, E = 8, as the ppsn2012 code); a gene
with several types acts as one gene of each type (§3.1.1). Only the first receptor gene counts.

Running system, one control step (Alg. 4.1; Alg. 3.2 when there is no input):

- decay (Eq. 3.1) of every regulatory concentration, every step but the first: c <- max(0, 0.8 c - 0.2);
- environmental gene e < n_inputs gets concentration 200 * (a x_e + b) (input range, §4.1/§4.4); the others,
  and all of them in a developmental task, stay at saturation 200;
- merge (§3.1.4): environmental promoter proteins (those with |c| > 2e-5) merge first among themselves and are
  masked by the receptor's output protein (pixel -> 0 where the mask is black); then, per pixel, the highest
  value wins (strictly: the first protein wins ties) over the present regulatory output proteins, in genome
  order, then the masked environmental protein; the winner's concentration goes with the pixel, a black pixel
  carries concentration 0, except when the cytoplasm holds one item: the ppsn2012 code merges the present
  regulatory proteins with the merged environmental protein but copies a lone item, so a lone protein's
  concentration goes with every pixel, and the merged environmental protein alone (merged unmasked, then masked)
  keeps each pixel's winner's concentration on masked pixels (option ``lone_protein``; §3.1.4: "the
  concentration at each point becomes that of the winner");
- compare: dP = sum over the promoter's non-black pixels of |cytoplasm - promoter|, c = the mean cytoplasm
  concentration over the same pixels (0 for an all-black promoter);
- activation (Eq. 3.2, C_t = 0, C_s = 20): p = 0.5 + tanh((dP - AT)/20)/2 for AT >= 0, else
  0.5 - tanh((dP + AT)/20)/2; the gene activates when u < p, u ~ U[0, 1) from the evaluation's own
  random stream (:func:`_uniform`, seeded per evaluation);
- regulatory gene, activated: c += c_bar tanh((c_bar - CT)/30)/2 (Eq. 3.3), clamped to [0, 200]; it acts
  from the next step on;
- behavioural gene, activated (and c_bar >= CT with the §4.5 check, else it is inactive with output 0):
  output o = sgn(AT) (c_bar - CT) x (Eq. 3.4, x = the output protein's first coordinate for fractal proteins,
  1 otherwise); a gene that does not activate keeps its previous output (Alg. 3.2).

Outputs: boolean = activation state of behavioural genes 0 .. n_out - 1 (a missing gene is inactive), real = their
output values. Every protein bitmap is built once, at reset.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from models import proteins

# gene type bits (ppsn2012 code)
T_BEHAVIOURAL = 1
T_REGULATORY = 2
T_RECEPTOR = 4
T_ENVIRONMENTAL = 8

INPUT_UNIT = 0        # [0, 1]   (§4.1)
INPUT_SYMMETRIC = 1   # [-1, 1]  (§4.4, Table 4.7: negative concentrations)
INPUT_DOUBLE = 2      # [0, 2]   (§4.4, doubled range)
INPUT_RANGES = {"unit": INPUT_UNIT, "symmetric": INPUT_SYMMETRIC, "double": INPUT_DOUBLE}

SATURATION = 200.0
ZERO_DELTA = SATURATION * 1e-7   # a protein takes part only above this concentration (ppsn2012 code)
PERSISTENCE = 0.8                # lambda_p, Eq. 3.1
DIFFUSION = 0.2                  # epsilon_d, Eq. 3.1
C_T, C_S = 0.0, 20.0             # Eq. 3.2
C_W, C_I = 30.0, 2.0             # Eq. 3.3

# dims
(D_IN, D_REG, D_OUT, D_ENC, D_PORTIONS, D_P, D_F, D_MAX, D_RANGE, D_CT_CHECK, D_OUTPUT_X, D_MODE, D_LEN,
 D_ENV_FIRST, D_LONE_KEEPS) = range(15)
N_DIMS = 15

# gene record offsets
R_TYPE, R_AT, R_CT, R_PROM = 0, 1, 2, 3


@dataclass(frozen=True)
class FGRNLayout:
    """Shape of an FGRN genome vector (what the search and the wire need to know)."""

    size: int
    max_genes: int
    record: int
    n_params: int

    def validate(self, genomes: np.ndarray) -> None:
        if genomes.ndim != 2 or genomes.shape[1] != self.size:
            raise ValueError(f"genomes must have shape (n, {self.size}), got {genomes.shape}")
        if not np.isfinite(genomes).all():
            raise ValueError("genomes contain NaN or infinite values")


@dataclass(frozen=True)
class FGRNConfig:
    """An FGRN bound to a task; defaults are the §4.2 system (see :class:`protocol.spec.FGRNSpec`)."""

    n_inputs: int
    n_outputs: int
    n_regulatory: int = 4
    encoding: int = proteins.ENC_FRACTAL
    portions: int = 1
    max_genes: int = 32
    input_range: int = INPUT_UNIT
    ct_follows_inputs: bool = False  # CT initialised over the input concentrations' span ([0, 400] when doubled)
    ct_check: bool = False
    output_x: bool = True
    real_output: bool = False
    genome_mutations: bool = True
    type_mutations: bool = True
    per_gene: bool = True
    affinity_init: float = 10_000.0
    affinity_mutation: float = 5_000.0
    concentration_mutation: float = 100.0
    code_protein_mutation: bool = False  # landscape / Mondrian definitions mutate as the ppsn2012 code did
    env_first: bool = False  # Alg. 3.2's merge order: the masked environmental protein before the regulatory ones
    lone_keeps: bool = True  # a cytoplasm of one item is that item copied, concentrations and all (ppsn2012)
    length: int = 225

    @property
    def n_params(self) -> int:
        return proteins.param_count(self.encoding, self.portions)

    @property
    def record(self) -> int:
        return 3 + 2 * self.n_params

    @property
    def composition(self) -> list[int]:
        """Initial genome (§3.3.2, §4.2): max(inputs, 1) environmental, 1 receptor, the regulatory genes and
        one behavioural gene per output, in the order of Fig. 3.2."""
        return ([T_ENVIRONMENTAL] * max(self.n_inputs, 1) + [T_RECEPTOR] + [T_REGULATORY] * self.n_regulatory
                + [T_BEHAVIOURAL] * self.n_outputs)

    def layout(self) -> FGRNLayout:
        if len(self.composition) > self.max_genes:
            raise ValueError(f"the initial FGRN genome has {len(self.composition)} genes; max_genes is "
                             f"{self.max_genes}")
        return FGRNLayout(1 + self.max_genes * self.record, self.max_genes, self.record, self.n_params)

    def dims(self) -> np.ndarray:
        d = np.zeros(N_DIMS, dtype=np.int64)
        d[D_IN], d[D_REG], d[D_OUT] = self.n_inputs, self.n_regulatory, self.n_outputs
        d[D_ENC], d[D_PORTIONS], d[D_P], d[D_F] = self.encoding, self.portions, self.n_params, self.record
        d[D_MAX], d[D_RANGE], d[D_CT_CHECK] = self.max_genes, self.input_range, int(self.ct_check)
        d[D_OUTPUT_X], d[D_MODE], d[D_LEN] = int(self.output_x), int(self.real_output), self.length
        d[D_ENV_FIRST], d[D_LONE_KEEPS] = int(self.env_first), int(self.lone_keeps)
        return d

    # ---- CT initialisation range: [0, 200], or [-200, 200] with negative inputs (Table 4.7) ----------------
    @property
    def ct_low(self) -> float:
        return -SATURATION if self.input_range == INPUT_SYMMETRIC else 0.0

    @property
    def ct_high(self) -> float:
        """200; 400 for the doubled range when CT follows the inputs (§4.4 is silent: an option)."""
        return 2 * SATURATION if self.ct_follows_inputs and self.input_range == INPUT_DOUBLE else SATURATION


# ---- variation operators (plain numpy; a generation has at most a few hundred children) ----------------------
class FGRNGenetics:
    """Random genomes, mutation (§3.1.1, Table 3.1) and crossover on the fixed-size genome vectors."""

    def __init__(self, cfg: FGRNConfig) -> None:
        self.cfg = cfg
        self.lay = cfg.layout()
        self.rules = proteins.rules(cfg.encoding, cfg.portions, cfg.length)

    def _genes(self, g: np.ndarray) -> np.ndarray:
        n = int(g[0])
        return g[1:1 + n * self.lay.record].reshape(n, self.lay.record)

    def _pack(self, genes: np.ndarray) -> np.ndarray:
        out = np.zeros(self.lay.size)
        out[0] = genes.shape[0]
        out[1:1 + genes.size] = genes.reshape(-1)
        return out

    def random_gene(self, rng: np.random.Generator, gtype: int) -> np.ndarray:
        cfg, p = self.cfg, self.lay.n_params
        rec = np.zeros(self.lay.record)
        rec[R_TYPE] = gtype
        a = int(cfg.affinity_init)
        rec[R_AT] = float(rng.integers(-a, a + 1))           # AT is an integer (ppsn2012 code)
        rec[R_CT] = rng.uniform(cfg.ct_low, cfg.ct_high)
        defs = proteins.random_definitions(cfg.encoding, cfg.portions, rng, 2, cfg.length)
        rec[R_PROM:R_PROM + p] = defs[0]
        rec[R_PROM + p:R_PROM + 2 * p] = defs[1]
        return rec

    def random(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return np.stack([self._pack(np.stack([self.random_gene(rng, t) for t in self.cfg.composition]))
                         for _ in range(n)])

    def crossover_one(self, rng: np.random.Generator, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Field by field over the common genes; the child's length is one parent's at random, the genes past
        the shorter parent's coming from the longer (§3.1.1; the ppsn2012 code always kept the first's)."""
        ga, gb = self._genes(a), self._genes(b)
        n_common = min(len(ga), len(gb))
        longer = ga if len(ga) >= len(gb) else gb
        n_child = len(ga) if rng.random() < 0.5 else len(gb)
        take_a = rng.random((n_common, self.lay.record)) < 0.5
        child = np.where(take_a, ga[:n_common], gb[:n_common])
        if n_child > n_common:
            child = np.concatenate([child, longer[n_common:n_child]])
        return self._pack(child)

    def mutate_one(self, rng: np.random.Generator, g: np.ndarray, rate: float) -> np.ndarray:
        """Gene duplication (appended) and deletion, each with p = rate (off in §6.4); then, per gene (picked with
        p = rate in the per-gene scheme), each field with p = rate: type +- one bit, AT + U(-m, m) (integer),
        CT + U(-100, 100), protein parameters by their encoding's rules (§3.1.1, Table 3.1)."""
        cfg, lay = self.cfg, self.lay
        genes = self._genes(g).copy()
        if cfg.genome_mutations and len(genes):
            if rng.random() < rate and len(genes) < lay.max_genes:  # no duplication past max_genes
                genes = np.concatenate([genes, genes[rng.integers(len(genes))][None, :]])
            if rng.random() < rate:
                genes = np.delete(genes, rng.integers(len(genes)), axis=0)
        p = lay.n_params
        for k in range(len(genes)):
            if cfg.per_gene and not rng.random() < rate:
                continue
            rec = genes[k]
            if cfg.type_mutations and rng.random() < rate:
                rec[R_TYPE] = float(int(rec[R_TYPE]) ^ (1 << int(rng.integers(4))))
            if rng.random() < rate:
                m = int(cfg.affinity_mutation)
                rec[R_AT] += float(rng.integers(-m, m + 1))
            if rng.random() < rate:
                rec[R_CT] += rng.uniform(-cfg.concentration_mutation, cfg.concentration_mutation)
            defs = np.stack([rec[R_PROM:R_PROM + p], rec[R_PROM + p:R_PROM + 2 * p]])
            mutate = proteins.mutate_definitions_ppsn2012 if cfg.code_protein_mutation else proteins.mutate_definitions
            defs = mutate(cfg.encoding, cfg.portions, rng, defs, rate, cfg.length)
            rec[R_PROM:R_PROM + p], rec[R_PROM + p:R_PROM + 2 * p] = defs[0], defs[1]
        return self._pack(genes)

    def offspring(self, rng: np.random.Generator, a: np.ndarray, b: np.ndarray, rate: float) -> np.ndarray:
        """Crossover always, then mutation (§3.1.1), row by row."""
        return np.stack([self.mutate_one(rng, self.crossover_one(rng, a[i], b[i]), rate) for i in range(a.shape[0])])


def gene_counts(genome: np.ndarray, record: int) -> dict[str, int]:
    """Genes per type of a genome vector (a multi-typed gene counts once per type)."""
    n = int(genome[0])
    types = genome[1:1 + n * record].reshape(n, record)[:, R_TYPE].astype(np.int64)
    names = {"environmental": T_ENVIRONMENTAL, "receptor": T_RECEPTOR, "regulatory": T_REGULATORY,
             "behavioural": T_BEHAVIOURAL}
    return {"genes": n, **{k: int(((types & bit) != 0).sum()) for k, bit in names.items()}}


# ---- the compiled controller --------------------------------------------------------------------------------
# Block layout in ``work[w0:]`` (integers stored as float64):
#   header[H]: n_env, n_reg, n_beh, n_fed (inputs fed), first-step flag, rng state (two 32-bit halves), length;
#   one block of size 8 + 3L per running environmental, regulatory, then behavioural gene:
#     [conc, AT, CT, x, output, activated, n_promoter_pixels, -] + bitmap[L] + promoter index[L] + value[L]
#   (environmental genes keep their masked promoter protein as the bitmap and the unmasked one in the index
#   area; regulatory genes their output protein and their promoter's non-black pixels; behavioural genes only
#   the promoter's pixels);
#   the cytoplasm: value[L] and winner[L] (the protein whose value won the pixel: regulatory gene r -> r,
#   environmental gene e -> n_reg + e, none -> -1);
#   merge tables (built at reset, :func:`_tables`): the regulatory proteins pixel-major [L x n_reg], the
#   environmental proteins' own merge when all are present (value[L], index[L]);
#   the matching cache: the presence flags it was computed for [n_reg + n_env], per activable gene g and protein
#   k the number of g's promoter pixels won by k [(n_reg + n_beh) x (n_reg + n_env)], dP per gene, and the
#   proteins' concentrations as merged this step [n_reg + n_env] (genes updated in the step do not see updates);
#   the promoters by pixel (built at reset, :func:`_pixel_index`): start[L + 1], then (activable gene, promoter
#   value) pairs, so that a pixel whose winner changes updates dP and the counts of just the genes that read it;
#   per activable gene g and environmental protein e the number of g's promoter pixels that e wins in the merge
#   of all the unmasked environmental proteins [(n_reg + n_beh) x n_env] (:func:`_lone_env_counts`).
# Which protein wins a pixel depends only on which proteins are present, so the merge and dP (an integer sum) are
# updated only when a protein appears or disappears; every step then needs only the mean concentration
# c = sum_k count_k c_k / n (the mean over the promoter's pixels, grouped by the protein that won them). When
# only regulatory proteins come and go (the usual case: their concentrations decay to 0 and come back), the
# update is incremental (:func:`_update`): a vanished protein's pixels are merged again, an appearing one is
# compared with each pixel's winner, and each changed pixel corrects dP and the counts of the genes reading it.
# The pixel values are integers, so dP is exact and the result is the full merge's, bit for bit.
H = 8
B_CONC, B_AT, B_CT, B_X, B_OUT, B_ACT, B_NPROM = range(7)
B_HEAD = 8

_M32 = np.uint64(0xFFFFFFFF)
_S32 = np.uint64(32)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_2M53 = 1.0 / 9007199254740992.0


@njit(cache=True, error_model="numpy", _nrt=False)
def _uniform(state: np.uint64):
    """splitmix64: (u in [0, 1), next state)."""
    s = state + _GOLDEN
    z = s
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    z = z ^ (z >> _S31)
    return float(z >> _S11) * _2M53, s


@njit(cache=True, error_model="numpy", _nrt=False)
def _counts(genome: np.ndarray, g0: int, dims: np.ndarray):
    """(n_env, n_reg, n_beh, receptor record index or -1) of the genome at ``genome[g0:]``."""
    f = dims[D_F]
    n = min(int(genome[g0]), dims[D_MAX])
    n_env = n_reg = n_beh = 0
    receptor = -1
    for r in range(n):
        t = int(genome[g0 + 1 + r * f + R_TYPE])
        if t & T_ENVIRONMENTAL:
            n_env += 1
        if t & T_REGULATORY:
            n_reg += 1
        if t & T_BEHAVIOURAL:
            n_beh += 1
        if t & T_RECEPTOR and receptor < 0:
            receptor = r
    return n_env, n_reg, n_beh, receptor


@njit(cache=True, error_model="numpy", _nrt=False)
def _sizes(n_env: int, n_reg: int, n_beh: int, length: int):
    """Offsets after the gene blocks: (cytoplasm, total size)."""
    cyto = H + (n_env + n_reg + n_beh) * (B_HEAD + 3 * length)
    return cyto, _cache(n_env, n_reg, n_beh, length, cyto)[8]


@njit(cache=True, error_model="numpy", _nrt=False)
def _cache(n_env: int, n_reg: int, n_beh: int, length: int, cyto: int):
    """Offsets of the arrays after the cytoplasm and its merge tables (see the layout above): (presence flags,
    won-pixel counts, dP, concentrations, pixel index starts, its genes, its promoter values, the unmasked
    environmental winners' counts, end)."""
    n_prot, n_act = n_reg + n_env, n_reg + n_beh
    flags = cyto + 4 * length + length * n_reg
    cnt = flags + n_prot
    dpa = cnt + n_act * n_prot
    conc = dpa + n_act
    start = conc + n_prot
    genes = start + length + 1
    vals = genes + n_act * length
    pre = vals + n_act * length
    return flags, cnt, dpa, conc, start, genes, vals, pre, pre + n_act * n_env


@njit(cache=True, error_model="numpy", _nrt=False)
def _bound(genome: np.ndarray, g0: int, dims: np.ndarray) -> int:
    """Block size of the controller of the genome at ``genome[g0:]``."""
    n_env, n_reg, n_beh, _ = _counts(genome, g0, dims)
    return _sizes(n_env, n_reg, n_beh, dims[D_LEN])[1]


@njit(cache=True, error_model="numpy", _nrt=False)
def behavioural_count(work: np.ndarray, w0: int) -> int:
    return int(work[w0 + 2])


@njit(cache=True, error_model="numpy", _nrt=False)
def _promoter_pixels(work: np.ndarray, blk: int, length: int, bitmap_at: int) -> None:
    """Compact the promoter bitmap built in the block's value list into its non-black (index, value) pairs
    (in place: pair k <= pixel i is written after pixel i is read)."""
    k = 0
    for i in range(length):
        v = work[bitmap_at + i]
        if v != 0.0:
            work[blk + B_HEAD + length + k] = i
            work[blk + B_HEAD + 2 * length + k] = v
            k += 1
    work[blk + B_NPROM] = k


_NO_TABLE = np.zeros(0)
_NO_SLOTS = np.zeros(0, dtype=np.int64)
_FNV_BASIS = np.uint64(0xCBF29CE484222325)
_FNV_PRIME = np.uint64(0x100000001B3)


@njit(cache=True)
def protein_table(genomes: np.ndarray, n_genomes: int, size: int, dims: np.ndarray):
    """The distinct protein definitions of a batch of genomes (``genomes`` flat, one genome per ``size``
    values), built once each: (bitmaps float64[U * L], slots int64[n_genomes * 2 * max_genes]); slot
    ``(i * max_genes + r) * 2 + w`` is the bitmap row of genome i's record r, promoter (w = 0) or output (w = 1).
    Children share most definitions with their parents, so a batch holds few distinct ones. Definitions are
    compared bit for bit, so a row is exactly what building the definition in place gives."""
    f, p, enc, portions, length, mx = dims[D_F], dims[D_P], dims[D_ENC], dims[D_PORTIONS], dims[D_LEN], dims[D_MAX]
    bits = genomes.view(np.int64)
    m = n_genomes * mx * 2
    slots = np.full(m, -1, dtype=np.int64)
    keys = np.zeros(m, dtype=np.uint64)
    where = np.zeros(m, dtype=np.int64)       # offset of the definition in ``genomes``
    slot_of = np.zeros(m, dtype=np.int64)
    n = 0
    for i in range(n_genomes):
        g0 = i * size
        for r in range(min(int(genomes[g0]), mx)):
            for w in range(2):
                off = g0 + 1 + r * f + R_PROM + w * p
                h = _FNV_BASIS
                for k in range(p):
                    h = (h ^ np.uint64(bits[off + k])) * _FNV_PRIME
                keys[n], where[n], slot_of[n] = h, off, (i * mx + r) * 2 + w
                n += 1
    order = np.argsort(keys[:n], kind="mergesort")
    first = np.zeros(n, dtype=np.int64)        # the offset of each table row's definition
    rows = 0
    run_start = 0                              # first table row of the current run of equal keys
    for j in range(n):
        q = order[j]
        if j == 0 or keys[q] != keys[order[j - 1]]:
            run_start = rows
        row = -1
        for t in range(run_start, rows):
            same = True
            for k in range(p):
                if bits[first[t] + k] != bits[where[q] + k]:
                    same = False
                    break
            if same:
                row = t
                break
        if row < 0:
            row = rows
            first[rows] = where[q]
            rows += 1
        slots[slot_of[q]] = row
    table = np.zeros(rows * length)
    for t in range(rows):
        proteins.build(enc, genomes, first[t], portions, length, table, t * length)
    return table, slots


@njit(cache=True, error_model="numpy", _nrt=False)
def _protein(enc: int, genome: np.ndarray, off: int, portions: int, length: int, work: np.ndarray, dst: int,
             table: np.ndarray, slots: np.ndarray, s: int) -> None:
    """The protein defined at ``genome[off:]`` into ``work[dst:]``: copied from the batch's table when there is
    one (row ``slots[s]``), else built."""
    if slots.shape[0] > 0:
        row = slots[s] * length
        for i in range(length):
            work[dst + i] = table[row + i]
    else:
        proteins.build(enc, genome, off, portions, length, work, dst)


@njit(cache=True, error_model="numpy", _nrt=False)
def _reset(genome: np.ndarray, g0: int, dims: np.ndarray, work: np.ndarray, w0: int, seed: int) -> None:
    """Split the genome into running genes, build every bitmap once, zero the concentrations, seed the stream."""
    _reset_from(genome, g0, dims, work, w0, seed, _NO_TABLE, _NO_SLOTS, 0)


@njit(cache=True, error_model="numpy", _nrt=False)
def _reset_from(genome: np.ndarray, g0: int, dims: np.ndarray, work: np.ndarray, w0: int, seed: int,
                table: np.ndarray, slots: np.ndarray, s0: int) -> None:
    """:func:`_reset` with the bitmaps taken from a :func:`protein_table` (``slots[s0:]`` this genome's rows;
    empty ``slots``: build them)."""
    f, p, enc, portions, length = dims[D_F], dims[D_P], dims[D_ENC], dims[D_PORTIONS], dims[D_LEN]
    n = min(int(genome[g0]), dims[D_MAX])
    n_env, n_reg, n_beh, receptor = _counts(genome, g0, dims)
    bs = B_HEAD + 3 * length
    cyto = w0 + _sizes(n_env, n_reg, n_beh, length)[0]
    work[w0 + 0] = n_env
    work[w0 + 1] = n_reg
    work[w0 + 2] = n_beh
    work[w0 + 3] = min(dims[D_IN], n_env)
    work[w0 + 4] = 1.0
    s = np.uint64(seed)
    work[w0 + 5] = float(s >> _S32)
    work[w0 + 6] = float(s & _M32)
    work[w0 + 7] = length
    # the receptor's output protein, built in the cytoplasm area (free until the first step)
    if receptor >= 0:
        _protein(enc, genome, g0 + 1 + receptor * f + R_PROM + p, portions, length, work, cyto, table, slots,
                 s0 + 2 * receptor + 1)
    e = r = b = 0
    for g in range(n):
        rec = g0 + 1 + g * f
        t = int(genome[rec + R_TYPE])
        at = genome[rec + R_AT]
        ct = genome[rec + R_CT]
        if t & T_ENVIRONMENTAL:
            blk = w0 + H + e * bs
            work[blk + B_CONC] = SATURATION
            _protein(enc, genome, rec + R_PROM, portions, length, work, blk + B_HEAD, table, slots, s0 + 2 * g)
            for i in range(length):   # unmasked: the code merges environmental proteins before masking them
                work[blk + B_HEAD + length + i] = work[blk + B_HEAD + i]
            if receptor >= 0:
                for i in range(length):
                    if work[cyto + i] == 0.0:
                        work[blk + B_HEAD + i] = 0.0
            e += 1
        if t & T_REGULATORY:
            blk = w0 + H + (n_env + r) * bs
            work[blk + B_CONC] = 0.0
            work[blk + B_AT] = at
            work[blk + B_CT] = ct
            _protein(enc, genome, rec + R_PROM, portions, length, work, blk + B_HEAD + 2 * length, table, slots,
                     s0 + 2 * g)
            _promoter_pixels(work, blk, length, blk + B_HEAD + 2 * length)
            _protein(enc, genome, rec + R_PROM + p, portions, length, work, blk + B_HEAD, table, slots,
                     s0 + 2 * g + 1)
            r += 1
        if t & T_BEHAVIOURAL:
            blk = w0 + H + (n_env + n_reg + b) * bs
            work[blk + B_AT] = at
            work[blk + B_CT] = ct
            x = 1.0
            if dims[D_OUTPUT_X] != 0 and enc == proteins.ENC_FRACTAL:
                x = genome[rec + R_PROM + p]
            work[blk + B_X] = x
            work[blk + B_OUT] = 0.0
            work[blk + B_ACT] = 0.0
            _protein(enc, genome, rec + R_PROM, portions, length, work, blk + B_HEAD + 2 * length, table, slots,
                     s0 + 2 * g)
            _promoter_pixels(work, blk, length, blk + B_HEAD + 2 * length)
            b += 1
    _tables(work, w0 + H, n_env, n_reg, bs, length, cyto)
    _pixel_index(work, w0 + H, n_env, n_reg, n_beh, bs, length, cyto)
    _lone_env_counts(work, w0 + H, n_env, n_reg, n_beh, bs, length, cyto)
    flags = _cache(n_env, n_reg, n_beh, length, cyto)[0]
    for k in range(n_reg + n_env):
        work[flags + k] = -1.0   # no cache yet


@njit(cache=True, error_model="numpy", _nrt=False)
def _tables(work: np.ndarray, base: int, n_env: int, n_reg: int, bs: int, length: int, cyto: int) -> None:
    """The merge tables after the cytoplasm (see the layout above), from the genes' bitmaps."""
    rm = cyto + 2 * length
    for r in range(n_reg):
        blk = base + (n_env + r) * bs
        for i in range(length):
            work[rm + i * n_reg + r] = work[blk + B_HEAD + i]
    ev = rm + length * n_reg
    for i in range(length):
        best = 0.0
        idx = -1
        for e in range(n_env):
            v = work[base + e * bs + B_HEAD + i]
            if v > best:
                best = v
                idx = e
        work[ev + i] = best
        work[ev + length + i] = idx


@njit(cache=True, error_model="numpy", _nrt=False)
def _present(work: np.ndarray, base: int, n_env: int, n_reg: int, bs: int, k: int) -> bool:
    """Protein k (regulatory r -> r, environmental e -> n_reg + e) takes part (|c| > 2e-5)."""
    if k < n_reg:
        return work[base + (n_env + k) * bs + B_CONC] > ZERO_DELTA
    return abs(work[base + (k - n_reg) * bs + B_CONC]) > ZERO_DELTA


@njit(cache=True, error_model="numpy", _nrt=False)
def _all_env_present(work: np.ndarray, base: int, n_env: int, n_reg: int, bs: int) -> bool:
    for e in range(n_env):
        if not _present(work, base, n_env, n_reg, bs, n_reg + e):
            return False
    return True


@njit(cache=True, error_model="numpy", _nrt=False)
def _merge_pixel(work: np.ndarray, base: int, n_env: int, n_reg: int, bs: int, length: int, cyto: int, i: int,
                 all_env: bool, env_first: bool):
    """(value, winner) of pixel i: the first strictly highest value over the present regulatory output proteins
    in genome order, then the present environmental proteins (merged among themselves first); (0, -1) if none.
    ``env_first``: the environmental proteins come first instead (so they win ties with regulatory ones)."""
    rm = cyto + 2 * length
    ev = rm + length * n_reg
    best = 0.0
    win = -1
    row = rm + i * n_reg
    for r in range(n_reg):
        v = work[row + r]
        if v > best and _present(work, base, n_env, n_reg, bs, r):
            best = v
            win = r
    if all_env:
        ev_i = work[ev + i]
        ew = int(work[ev + length + i])
    else:
        ev_i = 0.0
        ew = -1
        for e in range(n_env):
            v = work[base + e * bs + B_HEAD + i]
            if v > ev_i and _present(work, base, n_env, n_reg, bs, n_reg + e):
                ev_i = v
                ew = e
    if ev_i > best or (env_first and ev_i == best and ev_i > 0.0):
        best = ev_i
        win = n_reg + ew
    return best, win


@njit(cache=True, error_model="numpy", _nrt=False)
def _merge(work: np.ndarray, base: int, n_env: int, n_reg: int, bs: int, length: int, cyto: int,
           env_first: bool = False) -> None:
    """§3.1.4 merge into the cytoplasm (values at ``cyto``, winners at ``cyto + length``), pixel by pixel
    (:func:`_merge_pixel`). Needs the tables of :func:`_tables`; presence is read from the concentrations."""
    all_env = _all_env_present(work, base, n_env, n_reg, bs)
    for i in range(length):
        best, win = _merge_pixel(work, base, n_env, n_reg, bs, length, cyto, i, all_env, env_first)
        work[cyto + i] = best
        work[cyto + length + i] = win


@njit(cache=True, error_model="numpy", _nrt=False)
def _pixel_index(work: np.ndarray, base: int, n_env: int, n_reg: int, n_beh: int, bs: int, length: int,
                 cyto: int) -> None:
    """Per pixel, the activable genes whose promoter has it (with the promoter's value there), in gene order.
    Uses the cytoplasm values as scratch (they are computed afresh at the first step)."""
    n_act = n_reg + n_beh
    _, _, _, _, start, genes, vals, _, _ = _cache(n_env, n_reg, n_beh, length, cyto)
    for i in range(length + 1):
        work[start + i] = 0.0
    for g in range(n_act):
        blk = base + (n_env + g) * bs
        for q in range(int(work[blk + B_NPROM])):
            work[start + int(work[blk + B_HEAD + length + q]) + 1] += 1.0
    for i in range(length):
        work[start + i + 1] += work[start + i]
        work[cyto + i] = work[start + i]    # the next free entry of pixel i
    for g in range(n_act):
        blk = base + (n_env + g) * bs
        for q in range(int(work[blk + B_NPROM])):
            i = int(work[blk + B_HEAD + length + q])
            k = int(work[cyto + i])
            work[genes + k] = g
            work[vals + k] = work[blk + B_HEAD + 2 * length + q]
            work[cyto + i] = k + 1


@njit(cache=True, error_model="numpy", _nrt=False)
def _set_pixel(work: np.ndarray, n_env: int, n_reg: int, n_beh: int, length: int, cyto: int, i: int,
               value: float, winner: int) -> None:
    """Pixel i of the cytoplasm becomes (value, winner); dP and the won-pixel counts of every activable gene
    whose promoter has pixel i follow (integers: exact)."""
    old_v = work[cyto + i]
    old_w = int(work[cyto + length + i])
    if value == old_v and winner == old_w:
        return
    work[cyto + i] = value
    work[cyto + length + i] = winner
    n_prot = n_reg + n_env
    _, cnt, dpa, _, start, genes, vals, _, _ = _cache(n_env, n_reg, n_beh, length, cyto)
    for k in range(int(work[start + i]), int(work[start + i + 1])):
        g = int(work[genes + k])
        p = work[vals + k]
        work[dpa + g] += abs(value - p) - abs(old_v - p)
        row = cnt + g * n_prot
        if old_w >= 0:
            work[row + old_w] -= 1.0
        if winner >= 0:
            work[row + winner] += 1.0


@njit(cache=True, error_model="numpy", _nrt=False)
def _update(work: np.ndarray, base: int, n_env: int, n_reg: int, n_beh: int, bs: int, length: int, cyto: int,
            gone: int, came: int, env_first: bool = False) -> None:
    """The merge and the matching cache after regulatory proteins vanished (bit r of ``gone``) and appeared
    (``came``), the environmental ones unchanged: the vanished proteins' pixels are merged again (with every
    protein now present), then each appearing protein takes the pixels where it beats the winner (a higher
    value, or an equal one from a protein earlier in the merge order). Equal to :func:`_merge` + :func:`_match`."""
    # the winners that an equal regulatory protein r displaces: any later protein (regulatory, then the
    # environmental ones), or with ``env_first`` only later regulatory ones
    rm = cyto + 2 * length
    all_env = _all_env_present(work, base, n_env, n_reg, bs)
    for i in range(length):
        w = int(work[cyto + length + i])
        if 0 <= w < n_reg and (gone >> w) & 1:
            best, win = _merge_pixel(work, base, n_env, n_reg, bs, length, cyto, i, all_env, env_first)
            _set_pixel(work, n_env, n_reg, n_beh, length, cyto, i, best, win)
    for r in range(n_reg):
        if not (came >> r) & 1:
            continue
        for i in range(length):
            v = work[rm + i * n_reg + r]
            if v <= 0.0:
                continue
            best = work[cyto + i]
            w = int(work[cyto + length + i])
            if v > best or (v == best and w > r and (not env_first or w < n_reg)):
                _set_pixel(work, n_env, n_reg, n_beh, length, cyto, i, v, r)


@njit(cache=True, error_model="numpy", _nrt=False)
def _match(work: np.ndarray, base: int, n_env: int, n_reg: int, n_beh: int, bs: int, length: int,
           cyto: int) -> None:
    """Compare (§3.1.4) every activable gene's promoter with the merged cytoplasm: dP = sum over the promoter's
    non-black pixels of |cytoplasm - promoter| (exact: integers), and how many of those pixels each protein won."""
    n_prot, n_act = n_reg + n_env, n_reg + n_beh
    _, cnt, dpa, _, _, _, _, _, _ = _cache(n_env, n_reg, n_beh, length, cyto)
    for g in range(n_act):
        blk = base + (n_env + g) * bs
        row = cnt + g * n_prot
        for k in range(n_prot):
            work[row + k] = 0.0
        dp = 0.0
        idx_at = blk + B_HEAD + length
        val_at = blk + B_HEAD + 2 * length
        for q in range(int(work[blk + B_NPROM])):
            i = int(work[idx_at + q])
            dp += abs(work[cyto + i] - work[val_at + q])
            w = int(work[cyto + length + i])
            if w >= 0:
                work[row + w] += 1.0
        work[dpa + g] = dp


@njit(cache=True, error_model="numpy", _nrt=False)
def _mean_concentration(work: np.ndarray, row: int, conc: int, n_prot: int, n_pixels: float) -> float:
    """c = sum_k count_k c_k / n over the proteins k that won some of the promoter's n pixels (0 if n = 0);
    counts at ``work[row:]``, the step's concentrations at ``work[conc:]``."""
    if n_pixels == 0.0:
        return 0.0
    acc = 0.0
    for k in range(n_prot):
        c = work[row + k]
        if c != 0.0:
            acc += c * work[conc + k]
    return acc / n_pixels


@njit(cache=True, error_model="numpy", _nrt=False)
def _unmasked_env_winner(work: np.ndarray, base: int, n_env: int, n_reg: int, bs: int, length: int, i: int,
                         present_only: bool) -> int:
    """The environmental protein whose unmasked value wins pixel i (first strictly highest; -1 if all black),
    over all of them or over the present ones only."""
    best = 0.0
    win = -1
    for e in range(n_env):
        v = work[base + e * bs + B_HEAD + length + i]
        if v > best and (not present_only or _present(work, base, n_env, n_reg, bs, n_reg + e)):
            best = v
            win = e
    return win


@njit(cache=True, error_model="numpy", _nrt=False)
def _lone_env_counts(work: np.ndarray, base: int, n_env: int, n_reg: int, n_beh: int, bs: int, length: int,
                     cyto: int) -> None:
    """Per activable gene, how many of its promoter pixels each environmental protein wins in the merge of all of
    them unmasked (first strictly highest, none if all black): the concentrations the code's lone merged
    environmental protein carries (it is masked after the merge, and masking keeps the concentrations)."""
    pre = _cache(n_env, n_reg, n_beh, length, cyto)[7]
    for g in range(n_reg + n_beh):
        blk = base + (n_env + g) * bs
        for e in range(n_env):
            work[pre + g * n_env + e] = 0.0
        for q in range(int(work[blk + B_NPROM])):
            win = _unmasked_env_winner(work, base, n_env, n_reg, bs, length,
                                       int(work[blk + B_HEAD + length + q]), False)
            if win >= 0:
                work[pre + g * n_env + win] += 1.0


@njit(cache=True, error_model="numpy", _nrt=False)
def _lone_mean(work: np.ndarray, base: int, n_env: int, n_reg: int, bs: int, length: int, conc: int, pre: int,
               g: int, lone: int, n_prot: int) -> float:
    """Mean concentration over activable gene g's promoter pixels when the cytoplasm is one item copied (the
    ppsn2012 code): a lone protein k < n_prot gives its concentration to every pixel; the merged environmental
    protein (``lone == n_prot``) the concentration of each pixel's winner among the unmasked present ones."""
    blk = base + (n_env + g) * bs
    n = work[blk + B_NPROM]
    if n == 0.0:
        return 0.0
    if lone < n_prot:
        return work[conc + lone]
    acc = 0.0
    if _all_env_present(work, base, n_env, n_reg, bs):
        for e in range(n_env):
            acc += work[pre + g * n_env + e] * work[conc + n_reg + e]
        return acc / n
    for q in range(int(n)):
        win = _unmasked_env_winner(work, base, n_env, n_reg, bs, length, int(work[blk + B_HEAD + length + q]), True)
        if win >= 0:
            acc += work[conc + n_reg + win]
    return acc / n


@njit(cache=True, error_model="numpy", _nrt=False)
def _probability(dp: float, at: float) -> float:
    """Eq. 3.2 with C_t = 0, C_s = 20."""
    if at >= 0.0:
        return 0.5 + math.tanh((dp - at - C_T) / C_S) / 2.0
    return 0.5 - math.tanh((dp + at - C_T) / C_S) / 2.0


@njit(cache=True, error_model="numpy", _nrt=False)
def _step(genome: np.ndarray, g0: int, dims: np.ndarray, work: np.ndarray, w0: int, obs: np.ndarray, o0: int,
          outputs: np.ndarray, u0: int) -> None:
    """One FGRN iteration (Alg. 4.1 / 3.2) of the controller in ``work[w0:]``; writes ``outputs[u0:]``."""
    n_env, n_reg, n_beh = int(work[w0]), int(work[w0 + 1]), int(work[w0 + 2])
    n_fed = int(work[w0 + 3])
    length = int(work[w0 + 7])
    bs = B_HEAD + 3 * length
    base = w0 + H
    cyto = w0 + _sizes(n_env, n_reg, n_beh, length)[0]
    n_prot, n_act = n_reg + n_env, n_reg + n_beh
    flags, cnt, dpa, conc, _, _, _, pre, _ = _cache(n_env, n_reg, n_beh, length, cyto)
    # decay (Eq. 3.1), every step but the first
    if work[w0 + 4] != 0.0:
        work[w0 + 4] = 0.0
    else:
        for r in range(n_reg):
            blk = base + (n_env + r) * bs
            work[blk + B_CONC] = max(0.0, PERSISTENCE * work[blk + B_CONC] - DIFFUSION)
    # inputs as environmental concentrations (§4.1, §4.4)
    mode = dims[D_RANGE]
    a, c0 = (0.5, 0.5) if mode == INPUT_UNIT else ((1.0, 0.0) if mode == INPUT_SYMMETRIC else (1.0, 1.0))
    for e in range(n_fed):
        work[base + e * bs + B_CONC] = SATURATION * (a * obs[o0 + e] + c0)
    # merge and compare again only if a protein appeared or disappeared: incrementally when only regulatory
    # proteins did (and their set fits a 63-bit mask), else in full (first step, an environmental change)
    full = n_reg > 63
    env_first = dims[D_ENV_FIRST] != 0
    gone = 0
    came = 0
    for k in range(n_prot):
        f = 1.0 if _present(work, base, n_env, n_reg, bs, k) else 0.0
        was = work[flags + k]
        if f != was:
            work[flags + k] = f
            if k >= n_reg or was < 0.0:
                full = True
            elif f == 0.0:
                gone |= 1 << k
            else:
                came |= 1 << k
    if full:
        _merge(work, base, n_env, n_reg, bs, length, cyto, env_first)
        _match(work, base, n_env, n_reg, n_beh, bs, length, cyto)
    elif gone or came:
        _update(work, base, n_env, n_reg, n_beh, bs, length, cyto, gone, came, env_first)
    for r in range(n_reg):
        work[conc + r] = work[base + (n_env + r) * bs + B_CONC]
    for e in range(n_env):
        work[conc + n_reg + e] = work[base + e * bs + B_CONC]
    # the ppsn2012 code merges the present regulatory proteins and the merged environmental protein, but copies
    # the one item when there is only one, black pixels and all (:func:`_lone_mean`)
    lone = -1
    if dims[D_LONE_KEEPS] != 0:
        n_reg_on = n_env_on = 0
        last = -1
        for k in range(n_prot):
            if work[flags + k] != 0.0:
                last = k
                if k < n_reg:
                    n_reg_on += 1
                else:
                    n_env_on += 1
        if n_reg_on + n_env_on == 1:
            lone = last       # one protein
        elif n_reg_on == 0 and n_env_on > 1:
            lone = n_prot     # several environmental proteins, merged among themselves, alone
    # activation of regulatory then behavioural genes, one uniform draw each
    state = (np.uint64(work[w0 + 5]) << _S32) | np.uint64(work[w0 + 6])
    check = dims[D_CT_CHECK] != 0
    for g in range(n_act):
        blk = base + (n_env + g) * bs
        if lone >= 0:
            cbar = _lone_mean(work, base, n_env, n_reg, bs, length, conc, pre, g, lone, n_prot)
        else:
            cbar = _mean_concentration(work, cnt + g * n_prot, conc, n_prot, work[blk + B_NPROM])
        u, state = _uniform(state)
        fire = u < _probability(work[dpa + g], work[blk + B_AT])
        if g < n_reg:
            if fire:
                c = work[blk + B_CONC] + cbar * math.tanh((cbar - work[blk + B_CT]) / C_W) / C_I
                work[blk + B_CONC] = min(max(c, 0.0), SATURATION)
            continue
        work[blk + B_ACT] = 0.0
        if fire:
            ct = work[blk + B_CT]
            if check and cbar < ct:
                work[blk + B_OUT] = 0.0
            else:
                at = work[blk + B_AT]
                sgn = 1.0 if at > 0.0 else (-1.0 if at < 0.0 else 0.0)
                work[blk + B_OUT] = sgn * (cbar - ct) * work[blk + B_X]
                work[blk + B_ACT] = 1.0
    work[w0 + 5] = float(state >> _S32)
    work[w0 + 6] = float(state & _M32)
    # outputs: every behavioural gene's (the pi series reads them all), zeros for missing ones
    real = dims[D_MODE] != 0
    n_out = max(dims[D_OUT], n_beh)
    for k in range(n_out):
        if k < n_beh:
            blk = base + (n_env + n_reg + k) * bs
            outputs[u0 + k] = work[blk + B_OUT] if real else work[blk + B_ACT]
        else:
            outputs[u0 + k] = 0.0
