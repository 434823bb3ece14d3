"""Protein encodings: a short definition (float64 parameters) -> a bitmap of integer pixels 0..127 (0 = black).

Every encoding yields ``length`` pixels, 225 (= 15 x 15, pixel (i, j) = column i, row j at index j*15 + i) or 224
for landscape proteins inside IMRO (§7.1: 224 = 8 x 28). The FGRN chemistry works pixel by pixel (§5), so a
bitmap is just a flat array; pixel values are stored as float64 holding integers.

Fractal (§3.1.3, §5.1), definition (x, y, z), 3 floats: the square of side z centred on x + yi of the
Mandelbrot set, sampled at 15 x 15 points:
    c = (x - z/2 + i*z/14) + (y - z/2 + j*z/14) i,   w_0 = c,   w <- w*w + c  while |w|^2 < 4 and n < 127,
    pixel = 127 - n                       (points of the set: 0 = black; |c| >= 2: 127 = white).
    Initial definitions are one of the ten pre-evolved proteins FRACTAL_SEEDS (§3.1.3, Fig. 3.5); §5.5 samples
    uniformly from [-2, 1] x [-1, 1] x [-2, 2]. Mutation adds U(-0.5, 0.5) to a coordinate, no clipping.

Landscape (§5.3, Table 5.2), definition (p1, p2, h1, h2, pb, wb), 6 integers, L = length:
    heights h1 at position p1 and h2 at p2; the array is a ring: from p1 forward (mod L) to p2 over
    D = (p2 - p1) mod L steps (D = L when p1 = p2) the value at distance d is h1 + trunc((h2 - h1) d / D); from
    p2 forward to p1 over L - D steps, h2 + trunc((h1 - h2) e / (L - D)). Then a valley of wb zeros, pixels
    pb - floor(wb/2) ... pb - floor(wb/2) + wb - 1 (mod L), is carved out around pb.
    param     full          init          mutation
    p1,p2,pb  [0, L-1]      [0, L-1]      +-112
    h1,h2     [0, 127]      [0, 127]      +-64
    wb        [0, L-1]      [0, 157]      +-56     (157 ~ 0.7 x 225, kept for L = 224: §7.1 "identical settings")

Mondrian (§5.2, Table 5.1, Fig. 5.5), definition (op, then per portion d, p, v1, v2, pb), 1 + 5K integers:
    a portion splits the 15 x 15 bitmap at p in [0, 15] along its direction d:
      d = 0, horizontal split: rows j < p get v1, rows j >= p get v2; the black band is vertical (columns i);
      d = 1, vertical split:   columns i < p get v1, columns i >= p get v2; the black band is horizontal (rows j).
    the black band (perpendicular to the split, on a side): pb <= 15 blacks the first pb lines,
    pb > 15 the last pb - 15 lines (pb in [0, 29]; a band is always a multiple of 15 pixels).
    K portions combine per pixel by min (op = 0) or max (op = 1).
    param     full          init          mutation
    op, d     {0, 1}        {0, 1}        flip
    p         [0, 15]       [0, 15]       +-8
    v1, v2    [0, 127]      [0, 127]      +-64
    pb        [0, 29]       [0, 29]       +-15
Initial and mutation values are uniform (integers for the integer parameters); mutated parameters are clipped
to the full range (Tables 5.1, 5.2).

Facts taken from the ppsn2012 code where the thesis is silent: the landscape ring (both legs, the valley wraps),
integer truncation of the gradient, the valley's start pb - floor(wb/2). Where they differ the thesis wins:
Mondrian pb > 15 blacks the last pb - 15 lines (the code: the last 30 - pb), Tables 5.1 / 5.2 for initial
ranges and mutation (the code: positions wrap mod L, Mondrian values flip bits, wb initialised in [0, 156]).

The compiled :func:`build` allocates nothing and has no raise path (``_nrt=False``, ``error_model="numpy"``),
so other ``_nrt=False`` numba code can call it on flat buffers; integer parameters are truncated and clamped to
their full range there, so no definition can write out of bounds. The Python helpers validate strictly.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["ENC_FRACTAL", "ENC_LANDSCAPE", "ENC_MONDRIAN", "ENCODINGS", "SIDE", "PIXELS", "FRACTAL_SEEDS",
           "param_count", "param_names", "build", "build_many", "bitmap", "Rules", "rules", "random_definitions",
           "mutate_definitions", "validate", "encoding_code", "ProteinStats", "sample_statistics"]

ENC_FRACTAL = 0
ENC_LANDSCAPE = 1
ENC_MONDRIAN = 2
ENCODINGS = {"fractal": ENC_FRACTAL, "landscape": ENC_LANDSCAPE, "mondrian": ENC_MONDRIAN}

SIDE = 15                # bitmap side (pixels)
PIXELS = SIDE * SIDE     # 225
MAX_ITER = 127           # fractal iteration cap = the white value
WHITE = 127              # largest pixel value
LANDSCAPE_BLACK_INIT = 157   # Table 5.2: wb initialised in [0, 157] (~70% of 225, §5.5.2)

# The ten pre-evolved proteins (x, y, z) of Fig. 3.5 (values from the thesis's published ppsn2012 code).
FRACTAL_SEEDS = np.array([
    [-0.738639485, 0.263344218, 0.950590533],
    [0.446195868, 0.075411237, 0.556855983],
    [0.029328288, -0.559617908, 0.571611682],
    [0.372295297, -0.393093661, 0.532761620],
    [0.115878780, -0.599185156, 0.326792199],
    [0.315958129, 0.560350352, 1.319956053],
    [0.056062502, -0.400830103, 0.802072207],
    [-0.334253975, 0.578844569, 0.505890072],
    [-0.036454360, 0.690664388, 0.516281625],
    [0.132541887, 0.698126164, 0.468306528],
], dtype=np.float64)
FRACTAL_SEEDS.setflags(write=False)

FRACTAL_BOX = ((-2.0, 1.0), (-1.0, 1.0), (-2.0, 2.0))   # §5.5: random fractal coordinates


def encoding_code(encoding: str | int) -> int:
    """The integer code of an encoding given by name ("fractal", "landscape", "mondrian") or code.

    Raises:
        ValueError: unknown name or code."""
    if isinstance(encoding, str):
        try:
            return ENCODINGS[encoding.lower()]
        except KeyError:
            raise ValueError(f"unknown encoding {encoding!r}: expected one of {', '.join(ENCODINGS)}") from None
    code = int(encoding)
    if code not in ENCODINGS.values():
        raise ValueError(f"unknown encoding code {encoding!r}: expected 0 (fractal), 1 (landscape), 2 (mondrian)")
    return code


def param_count(encoding: int, portions: int) -> int:
    """Number of float64 values of one protein definition (``portions`` matters for Mondrian only)."""
    if encoding == ENC_FRACTAL:
        return 3
    if encoding == ENC_LANDSCAPE:
        return 6
    if encoding == ENC_MONDRIAN:
        if portions < 1:
            raise ValueError(f"a Mondrian protein needs at least one portion, got {portions}")
        return 1 + 5 * portions
    raise ValueError(f"unknown encoding code {encoding!r}")


def param_names(encoding: int, portions: int = 1) -> list[str]:
    """The definition's parameter names in storage order."""
    if encoding == ENC_FRACTAL:
        return ["x", "y", "z"]
    if encoding == ENC_LANDSCAPE:
        return ["p1", "p2", "h1", "h2", "pb", "wb"]
    param_count(encoding, portions)
    names = ["op"]
    for k in range(portions):
        names += [f"d{k}", f"p{k}", f"v1_{k}", f"v2_{k}", f"pb{k}"]
    return names


# ---- compiled builders -----------------------------------------------------------------------------------------

@njit(cache=True, error_model="numpy", _nrt=False)
def _clampi(v: float, lo: int, hi: int) -> int:
    if not v >= lo:          # also NaN
        return lo
    if v >= hi:
        return hi
    return int(v)            # truncation, as the integer parameters are stored as float64


@njit(cache=True, error_model="numpy", _nrt=False)
def _escape(cr: float, ci: float) -> int:
    """Iterations n of w <- w*w + c (w_0 = c) while |w|^2 < 4 and n < 127 (same operations as Python's complex)."""
    a = cr
    b = ci
    n = 0
    while n < MAX_ITER:
        a2 = a * a
        b2 = b * b
        if a2 + b2 >= 4.0:
            break
        b = 2.0 * a * b + ci     # = a*b + b*a exactly (doubling is exact)
        a = (a2 - b2) + cr
        n += 1
    return n


@njit(cache=True, error_model="numpy", _nrt=False)
def _in_main_parts(cr: float, ci: float) -> bool:
    """c inside the main cardioid or the period-2 bulb: a point of the set, its orbit never escapes."""
    ci2 = ci * ci
    t = cr - 0.25
    q = t * t + ci2
    if q * (q + t) < 0.25 * ci2:
        return True
    u = cr + 1.0
    return u * u + ci2 < 0.0625


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
def _next_pixel(x, y, z, k, length, out, o0):
    """(k', cr, ci): the first pixel k' >= k that needs iterating, writing the others on the way (0 inside the
    main cardioid / period-2 bulb, 127 when |c|^2 >= 4 at once); k' = length when none is left."""
    while k < length:
        cr = x - z / 2.0 + (k % SIDE) * z / 14.0
        ci = y - z / 2.0 + (k // SIDE) * z / 14.0
        if cr * cr + ci * ci >= 4.0:
            out[o0 + k] = float(WHITE)
        elif _in_main_parts(cr, ci):
            out[o0 + k] = 0.0
        else:
            return k, cr, ci
        k += 1
    return length, 0.0, 0.0


# The fractal builder runs the plain rule (_escape) on four pixels at once: each of the four lanes iterates one
# pixel and, when it escapes or reaches 127 iterations, writes it and takes the next pixel. The four independent
# dependency chains roughly double the throughput of one (measured); every pixel sees exactly the operations of
# _escape, so the bits are the same (tests/test_proteins.py checks it against the plain rule and a Python twin).
@njit(cache=True, error_model="numpy", _nrt=False)
def _fractal(params, p0, length, out, o0):
    x = params[p0]
    y = params[p0 + 1]
    z = params[p0 + 2]
    k0, cr0, ci0 = _next_pixel(x, y, z, 0, length, out, o0)
    k1, cr1, ci1 = _next_pixel(x, y, z, k0 + 1, length, out, o0)
    k2, cr2, ci2 = _next_pixel(x, y, z, k1 + 1, length, out, o0)
    k3, cr3, ci3 = _next_pixel(x, y, z, k2 + 1, length, out, o0)
    nxt = k3 + 1
    a0, b0, a1, b1, a2, b2, a3, b3 = cr0, ci0, cr1, ci1, cr2, ci2, cr3, ci3
    n0 = n1 = n2 = n3 = 0
    while k0 < length or k1 < length or k2 < length or k3 < length:
        s0 = a0 * a0
        q0 = b0 * b0
        s1 = a1 * a1
        q1 = b1 * b1
        s2 = a2 * a2
        q2 = b2 * b2
        s3 = a3 * a3
        q3 = b3 * b3
        if k0 < length and (s0 + q0 >= 4.0 or n0 == MAX_ITER):
            out[o0 + k0] = float(MAX_ITER - n0)
            k0, cr0, ci0 = _next_pixel(x, y, z, nxt, length, out, o0)
            nxt = k0 + 1
            a0, b0, n0 = cr0, ci0, 0
            s0 = a0 * a0
            q0 = b0 * b0
        if k1 < length and (s1 + q1 >= 4.0 or n1 == MAX_ITER):
            out[o0 + k1] = float(MAX_ITER - n1)
            k1, cr1, ci1 = _next_pixel(x, y, z, nxt, length, out, o0)
            nxt = k1 + 1
            a1, b1, n1 = cr1, ci1, 0
            s1 = a1 * a1
            q1 = b1 * b1
        if k2 < length and (s2 + q2 >= 4.0 or n2 == MAX_ITER):
            out[o0 + k2] = float(MAX_ITER - n2)
            k2, cr2, ci2 = _next_pixel(x, y, z, nxt, length, out, o0)
            nxt = k2 + 1
            a2, b2, n2 = cr2, ci2, 0
            s2 = a2 * a2
            q2 = b2 * b2
        if k3 < length and (s3 + q3 >= 4.0 or n3 == MAX_ITER):
            out[o0 + k3] = float(MAX_ITER - n3)
            k3, cr3, ci3 = _next_pixel(x, y, z, nxt, length, out, o0)
            nxt = k3 + 1
            a3, b3, n3 = cr3, ci3, 0
            s3 = a3 * a3
            q3 = b3 * b3
        b0 = 2.0 * a0 * b0 + ci0     # the operations of _escape, lane by lane
        a0 = (s0 - q0) + cr0
        b1 = 2.0 * a1 * b1 + ci1
        a1 = (s1 - q1) + cr1
        b2 = 2.0 * a2 * b2 + ci2
        a2 = (s2 - q2) + cr2
        b3 = 2.0 * a3 * b3 + ci3
        a3 = (s3 - q3) + cr3
        n0 += 1
        n1 += 1
        n2 += 1
        n3 += 1


@njit(cache=True, error_model="numpy", _nrt=False)
def _landscape(params, p0, length, out, o0):
    last = length - 1
    p1 = _clampi(params[p0], 0, last)
    p2 = _clampi(params[p0 + 1], 0, last)
    h1 = _clampi(params[p0 + 2], 0, WHITE)
    h2 = _clampi(params[p0 + 3], 0, WHITE)
    pb = _clampi(params[p0 + 4], 0, last)
    wb = _clampi(params[p0 + 5], 0, length)
    # The array is a ring: a leg p1 -> p2 and a leg p2 -> p1 (the ppsn2012 code; §5.3 only says "between").
    dist = (p2 - p1 + length) % length
    if dist == 0:
        dist = length          # p1 = p2: one leg round the whole ring from h1 towards h2
    start = pb - wb // 2
    for k in range(length):
        d = (k - p1 + length) % length
        if d < dist:
            v = h1 + int(float((h2 - h1) * d) / dist)          # truncation toward 0, as coded
        else:
            e = d - dist
            v = h2 + int(float((h1 - h2) * e) / (length - dist))
        if (k - start + 2 * length) % length < wb:
            v = 0
        out[o0 + k] = float(v)


@njit(cache=True, error_model="numpy", _nrt=False)
def _portion_value(params, q, i, j) -> int:
    """Pixel (column i, row j) of the Mondrian portion defined at params[q : q + 5] = (d, p, v1, v2, pb)."""
    d = _clampi(params[q], 0, 1)
    p = _clampi(params[q + 1], 0, SIDE)
    pb = _clampi(params[q + 4], 0, 2 * SIDE - 1)
    # d = 0 (horizontal split) splits rows, black band over columns; d = 1 the transpose. The ppsn2012 code
    # numbers these the other way round (its 0 = "vertical split"); only the label differs.
    along = j if d == 0 else i
    across = i if d == 0 else j
    if pb <= SIDE:
        if across < pb:
            return 0
    elif across >= 2 * SIDE - pb:  # §5.2: pb > 15 blacks the last pb - 15 lines (the code: the last 30 - pb)
        return 0
    if along < p:
        return _clampi(params[q + 2], 0, WHITE)
    return _clampi(params[q + 3], 0, WHITE)


@njit(cache=True, error_model="numpy", _nrt=False)
def _mondrian(params, p0, portions, length, out, o0):
    use_max = _clampi(params[p0], 0, 1) == 1
    for k in range(length):
        i = k % SIDE
        j = k // SIDE
        v = _portion_value(params, p0 + 1, i, j)
        for m in range(1, portions):
            w = _portion_value(params, p0 + 1 + 5 * m, i, j)
            if use_max:
                if w > v:
                    v = w
            elif w < v:
                v = w
        out[o0 + k] = float(v)


@njit(cache=True, error_model="numpy", _nrt=False)
def build(encoding, params, p0, portions, length, out, o0):
    """Write the ``length`` pixels of the protein defined at ``params[p0 : p0 + param_count]`` into
    ``out[o0 : o0 + length]`` (float64 holding integers 0..127). ``params``, ``out``: 1-d float64 arrays."""
    if encoding == ENC_FRACTAL:
        _fractal(params, p0, length, out, o0)
    elif encoding == ENC_LANDSCAPE:
        _landscape(params, p0, length, out, o0)
    else:
        _mondrian(params, p0, portions, length, out, o0)


@njit(cache=True, error_model="numpy", _nrt=False)
def build_many(encoding, defs, n, n_params, portions, length, out):
    """Row r of the flat definitions ``defs[r*n_params : ...]`` -> pixels ``out[r*length : (r+1)*length]``."""
    for r in range(n):
        build(encoding, defs, r * n_params, portions, length, out, r * length)


@njit(cache=True, error_model="numpy", _nrt=False)
def _accumulate(encoding, defs, n, n_params, portions, length, scratch, values, blacks, pixel_sum):
    """Histograms of n proteins: values[128] pixel values, blacks[length + 1] black pixels per protein,
    pixel_sum[length] the per-position sum (for the average protein)."""
    for r in range(n):
        build(encoding, defs, r * n_params, portions, length, scratch, 0)
        nb = 0
        for k in range(length):
            v = int(scratch[k])
            values[v] += 1
            pixel_sum[k] += scratch[k]
            if v == 0:
                nb += 1
        blacks[nb] += 1


# ---- Python helpers --------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Rules:
    """Per-parameter initialisation and mutation rules of one encoding (arrays of the definition's length P).

    init_low, init_high: float64[P] uniform initial range (inclusive for integers); integer: bool[P];
    delta: float64[P] mutation half-width; clip_low, clip_high: float64[P] full range (+-inf: none);
    flip: bool[P] binary parameters that mutate by flipping 0 <-> 1."""

    init_low: np.ndarray
    init_high: np.ndarray
    integer: np.ndarray
    delta: np.ndarray
    clip_low: np.ndarray
    clip_high: np.ndarray
    flip: np.ndarray


def rules(encoding: int, portions: int, length: int = 225) -> Rules:
    """Table 5.1 (Mondrian), Table 5.2 (landscape), §3.1.3 / §5.5 (fractal) as arrays; see the module docstring."""
    encoding = encoding_code(encoding)
    if encoding == ENC_FRACTAL:
        lo = [b[0] for b in FRACTAL_BOX]
        hi = [b[1] for b in FRACTAL_BOX]
        rows = [(lo[k], hi[k], False, 0.5, -np.inf, np.inf, False) for k in range(3)]
    elif encoding == ENC_LANDSCAPE:
        if length < 2:
            raise ValueError(f"a landscape protein needs length >= 2, got {length}")
        last = length - 1
        # rows: (init_low, init_high, integer, delta, clip_low, clip_high, flip)
        pos = (0, last, True, 112, 0, last, False)   # Table 5.2: clipped (the code wrapped positions mod L)
        height = (0, WHITE, True, 64, 0, WHITE, False)   # Table 5.2: init [0, 127] (the code: rand(max_value))
        # Table 5.2: wb init [0, 157], full [0, 224] (the code: rand(157) = [0, 156], bound at 225)
        width = (0, min(LANDSCAPE_BLACK_INIT, last), True, 56, 0, last, False)
        rows = [pos, pos, height, height, pos, width]
    else:
        param_count(encoding, portions)
        # Table 5.1: uniform steps p +-8, v +-64, pb +-15, clipped (the code flipped bits / shifted pb mod 30)
        binary = (0, 1, True, 0, 0, 1, True)
        rows = [binary]
        for _ in range(portions):
            rows += [binary, (0, SIDE, True, 8, 0, SIDE, False), (0, WHITE, True, 64, 0, WHITE, False),
                     (0, WHITE, True, 64, 0, WHITE, False), (0, 2 * SIDE - 1, True, 15, 0, 2 * SIDE - 1, False)]
    cols = list(zip(*rows))
    f = lambda c: np.array(c, dtype=np.float64)  # noqa: E731
    b = lambda c: np.array(c, dtype=bool)  # noqa: E731
    return Rules(f(cols[0]), f(cols[1]), b(cols[2]), f(cols[3]), f(cols[4]), f(cols[5]), b(cols[6]))


def random_definitions(encoding: int, portions: int, rng: np.random.Generator, n: int, length: int = 225,
                       seeds: bool = True) -> np.ndarray:
    """n random definitions, float64[n, P]. Fractal: one of the ten FRACTAL_SEEDS per row, uniformly (§3.1.3),
    or with ``seeds=False`` uniform in [-2, 1] x [-1, 1] x [-2, 2] (§5.5). Others: uniform (integers) over the
    initialisation ranges of Tables 5.1 / 5.2."""
    encoding = encoding_code(encoding)
    if encoding == ENC_FRACTAL and seeds:
        return FRACTAL_SEEDS[rng.integers(0, len(FRACTAL_SEEDS), size=n)].copy()
    r = rules(encoding, portions, length)
    if encoding == ENC_FRACTAL:
        return rng.uniform(r.init_low, r.init_high, size=(n, r.init_low.size))
    return rng.integers(r.init_low.astype(np.int64), r.init_high.astype(np.int64) + 1,
                        size=(n, r.init_low.size)).astype(np.float64)


def _rules_and_definitions(encoding: int, portions: int, defs, length: int) -> tuple[Rules, np.ndarray]:
    """The encoding's rules and ``defs`` as float64[n, P], checked against them."""
    r = rules(encoding, portions, length)
    defs = np.asarray(defs, dtype=np.float64)
    if defs.ndim != 2 or defs.shape[1] != r.delta.size:
        raise ValueError(f"definitions must be float64[n, {r.delta.size}], got shape {defs.shape}")
    return r, defs


def mutate_definitions(encoding: int, portions: int, rng: np.random.Generator, defs: np.ndarray, rate: float,
                       length: int = 225) -> np.ndarray:
    """A mutated copy of ``defs`` (float64[n, P]): each parameter independently with probability ``rate`` gets
    + U(-delta, delta) (integer parameters: a uniform integer in [-delta, delta]) and is clipped to the full
    range; binary parameters (Mondrian op and d) flip instead."""
    r, defs = _rules_and_definitions(encoding, portions, defs, length)
    hit = rng.random(defs.shape) < rate
    real = rng.uniform(-r.delta, r.delta, size=defs.shape)
    whole = rng.integers(-r.delta.astype(np.int64), r.delta.astype(np.int64) + 1, size=defs.shape)
    step = np.where(r.integer, whole, real)
    new = np.where(r.flip, 1.0 - defs, np.clip(defs + step, r.clip_low, r.clip_high))
    return np.where(hit, new, defs)


def mutate_definitions_ppsn2012(encoding: int, portions: int, rng: np.random.Generator, defs: np.ndarray,
                                rate: float, length: int = 225) -> np.ndarray:
    """Mutation as the ppsn2012 code did it, each parameter with probability ``rate``: landscape positions
    p1, p2, pb + U{-L/2 .. L/2 - 1} wrapped mod L, heights + U{-64 .. 63} and wb + U{-56 .. 56} clipped;
    Mondrian d and p flip their lowest bit, v1 / v2 one random bit of seven, pb + U{0 .. 29} mod 30, the
    min/max operator flips. Fractal definitions mutate as in the thesis."""
    encoding = encoding_code(encoding)
    if encoding == ENC_FRACTAL:
        return mutate_definitions(encoding, portions, rng, defs, rate, length)
    r, defs = _rules_and_definitions(encoding, portions, defs, length)
    hit = rng.random(defs.shape) < rate
    d = defs.astype(np.int64)
    new = d.copy()
    if encoding == ENC_LANDSCAPE:
        for k in (0, 1, 4):
            new[:, k] = (d[:, k] + rng.integers(0, length, size=len(d)) - length // 2) % length
        for k in (2, 3):
            new[:, k] = np.clip(d[:, k] + rng.integers(0, WHITE + 1, size=len(d)) - (WHITE + 1) // 2, 0, WHITE)
        new[:, 5] = np.clip(d[:, 5] + (rng.integers(0, length, size=len(d)) - length // 2) // 2, 0, length - 1)
    else:
        new[:, 0] = 1 - d[:, 0]
        for q in range(portions):
            b = 1 + 5 * q
            new[:, b] = 1 - d[:, b]
            new[:, b + 1] = d[:, b + 1] ^ 1
            new[:, b + 2] = d[:, b + 2] ^ (1 << rng.integers(0, 7, size=len(d)))
            new[:, b + 3] = d[:, b + 3] ^ (1 << rng.integers(0, 7, size=len(d)))
            new[:, b + 4] = (d[:, b + 4] + rng.integers(0, 2 * SIDE, size=len(d))) % (2 * SIDE)
    return np.where(hit, new.astype(np.float64), defs)


def validate(encoding: str | int, params, portions: int = 1, length: int = 225) -> np.ndarray:
    """The definition as float64[P] after checking its size, finiteness, integrality and full ranges.

    Raises:
        ValueError: naming the offending parameter, what was expected and what came."""
    code = encoding_code(encoding)
    if length < 1 or length > PIXELS:
        raise ValueError(f"length must be in [1, {PIXELS}], got {length}")
    names = param_names(code, portions)
    p = np.asarray(params, dtype=np.float64).reshape(-1)
    if p.size != len(names):
        raise ValueError(f"a {_label(code, portions)} protein takes {len(names)} parameters "
                         f"({', '.join(names)}), got {p.size}")
    r = rules(code, portions, length)
    for k, name in enumerate(names):
        v = p[k]
        if not np.isfinite(v):
            raise ValueError(f"parameter {name} must be a finite number, got {v}")
        if r.integer[k] and v != np.round(v):
            raise ValueError(f"parameter {name} must be an integer, got {v}")
        if not r.clip_low[k] <= v <= r.clip_high[k]:
            raise ValueError(f"parameter {name} must be in [{r.clip_low[k]:g}, {r.clip_high[k]:g}], got {v:g}")
    return p


def _label(code: int, portions: int) -> str:
    name = [k for k, v in ENCODINGS.items() if v == code][0]
    return f"{name}-{portions}" if code == ENC_MONDRIAN else name


def bitmap(encoding: str | int, params, portions: int = 1, length: int = 225) -> np.ndarray:
    """The protein's pixels, int64[length] (index j*15 + i for column i, row j).

    Raises:
        ValueError: see :func:`validate`."""
    code = encoding_code(encoding)
    p = validate(code, params, portions, length)
    out = np.zeros(length, dtype=np.float64)
    build(code, p, 0, portions, length, out, 0)
    return out.astype(np.int64)


@dataclass(frozen=True, eq=False)
class ProteinStats:
    """§5.5 statistics of n random proteins (Figs. 5.8-5.12)."""

    encoding: int
    portions: int
    samples: int
    length: int
    values: np.ndarray        # float64[128]: fraction of all pixels with each value
    nonblack: np.ndarray      # float64[127]: fraction of non-black pixels with values 1..127
    black_counts: np.ndarray  # float64[length + 1]: fraction of proteins with k black pixels
    mean_protein: np.ndarray  # float64[length]: the average protein (Fig. 5.10a left)

    @property
    def mean_black_fraction(self) -> float:
        return float(self.values[0])

    @property
    def no_black_fraction(self) -> float:
        return float(self.black_counts[0])

    @property
    def all_black_fraction(self) -> float:
        return float(self.black_counts[-1])

    def as_dict(self) -> dict:
        return {"encoding": _label(self.encoding, self.portions).split("-")[0], "portions": self.portions,
                "samples": self.samples, "length": self.length,
                "mean_black_fraction": self.mean_black_fraction, "no_black_fraction": self.no_black_fraction,
                "all_black_fraction": self.all_black_fraction, "values": self.values.tolist(),
                "nonblack": self.nonblack.tolist(), "black_counts": self.black_counts.tolist(),
                "mean_protein": self.mean_protein.tolist()}


def sample_statistics(encoding: str | int, portions: int, rng: np.random.Generator, n: int,
                      length: int = 225, chunk: int = 20000) -> ProteinStats:
    """§5.5: statistics of n random proteins (fractal from the §5.5 box, the others from their init ranges)."""
    code = encoding_code(encoding)
    P = param_count(code, portions)
    values = np.zeros(WHITE + 1, dtype=np.int64)
    blacks = np.zeros(length + 1, dtype=np.int64)
    pixel_sum = np.zeros(length, dtype=np.float64)
    scratch = np.zeros(length, dtype=np.float64)
    done = 0
    while done < n:
        m = min(chunk, n - done)
        defs = random_definitions(code, portions, rng, m, length, seeds=False)
        _accumulate(code, np.ascontiguousarray(defs).reshape(-1), m, P, portions, length, scratch, values,
                    blacks, pixel_sum)
        done += m
    nonblack = values[1:].astype(np.float64)
    return ProteinStats(code, portions, n, length, values / max(values.sum(), 1),
                        nonblack / max(nonblack.sum(), 1.0), blacks / max(n, 1), pixel_sum / max(n, 1))
