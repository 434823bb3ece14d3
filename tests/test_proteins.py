"""models.proteins and `grn proteins`: the fractal pixel rule against a plain-Python twin, the cardioid shortcut's
bit-identity, the seeds' structure, landscape and Mondrian proteins on hand-computed cases, the rules of Tables
5.1 / 5.2, and the §5.5 statistics against the thesis's statements."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from models import proteins as P

ROOT = Path(__file__).resolve().parents[1]

# Black (0) pixels of the ten seeds, in FRACTAL_SEEDS order (golden numbers, from the plain rule).
SEED_BLACKS = [131, 79, 151, 86, 115, 65, 154, 144, 111, 78]


def twin(x: float, y: float, z: float) -> list[int]:
    """The original code's fractal pixel rule (127 - escape count) in plain Python complex arithmetic."""
    out = [0] * 225
    for j in range(15):
        for i in range(15):
            c = complex(x - z / 2 + i * z / 14, y - z / 2 + j * z / 14)
            w, n = c, 0
            while (w.real * w.real + w.imag * w.imag) < 4 and n < 127:
                w = w * w + c
                n += 1
            out[j * 15 + i] = 127 - n
    return out


@njit(cache=False, error_model="numpy", _nrt=False)
def _plain_fractal(params, p0, out):
    """The rule without the cardioid / bulb shortcut (compiled, for many definitions)."""
    x, y, z = params[p0], params[p0 + 1], params[p0 + 2]
    for k in range(225):
        i, j = k % 15, k // 15
        out[k] = 127 - P._escape(x - z / 2.0 + i * z / 14.0, y - z / 2.0 + j * z / 14.0)


@njit(cache=False, error_model="numpy", _nrt=False)
def _caller(encoding, params, portions, length, out):
    """build() called from another _nrt=False function on offsets of flat buffers."""
    P.build(encoding, params, 1, portions, length, out, 3)


# ---- fractal -----------------------------------------------------------------------------------------------------

HAND = [(0.0, 0.0, 4.0), (-0.5, 0.0, 3.0), (-0.75, 0.1, 0.05), (0.25, 0.0, 0.02), (-1.25, 0.0, 0.5),
        (0.3, 0.5, -1.0), (-2.0, 1.0, 0.001), (1.0, -1.0, 2.0)]


@pytest.mark.parametrize("xyz", [tuple(s) for s in P.FRACTAL_SEEDS] + HAND)
def test_fractal_equals_python_twin(xyz):
    assert P.bitmap("fractal", xyz).tolist() == twin(*xyz)


def test_cardioid_shortcut_is_bit_identical():
    rng = np.random.default_rng(20240601)
    box = rng.uniform([-2, -1, -2], [1, 1, 2], size=(1400, 3))
    # definitions straddling the main cardioid / period-2 bulb boundary, at every scale
    t = rng.uniform(0, 2 * np.pi, 300)
    cardioid = np.c_[0.5 * np.cos(t) - 0.25 * np.cos(2 * t), 0.5 * np.sin(t) - 0.25 * np.sin(2 * t)]
    t2 = rng.uniform(0, 2 * np.pi, 290)
    bulb = np.c_[-1 + 0.25 * np.cos(t2), 0.25 * np.sin(t2)]
    edge = np.r_[cardioid, bulb]
    zs = 10.0 ** rng.uniform(-12, 0, len(edge))
    defs = np.r_[box, np.c_[edge, zs], P.FRACTAL_SEEDS]
    assert len(defs) >= 2000
    flat = np.ascontiguousarray(defs).reshape(-1)
    fast = np.zeros(225)
    plain = np.zeros(225)
    skipped = 0
    for r in range(len(defs)):
        P.build(P.ENC_FRACTAL, flat, 3 * r, 1, 225, fast, 0)
        _plain_fractal(flat, 3 * r, plain)
        assert np.array_equal(fast, plain), defs[r]
        skipped += int((fast == 0).sum())
    assert skipped > 50000      # the shortcut really was exercised
    for r in rng.choice(len(defs), 25, replace=False):   # and the plain rule is the Python twin's
        P.build(P.ENC_FRACTAL, flat, 3 * r, 1, 225, fast, 0)
        assert fast.astype(int).tolist() == twin(*defs[r])


def test_seeds_are_blobs_on_white():
    assert P.FRACTAL_SEEDS.shape == (10, 3) and P.FRACTAL_SEEDS.dtype == np.float64
    blacks = []
    for s in P.FRACTAL_SEEDS:
        b = P.bitmap(P.ENC_FRACTAL, s)
        assert b.min() == 0 and b.max() >= 120
        assert (b >= 120).sum() >= 30       # a white background ...
        assert ((b > 0) & (b < 64)).sum() <= 10   # ... with few mid greys (§5.1)
        blacks.append(int((b == 0).sum()))
    assert blacks == SEED_BLACKS


def test_extremes():
    assert (P.bitmap("fractal", [0.0, 0.0, 0.1]) == 0).all()        # inside the main cardioid
    assert (P.bitmap("fractal", [5.0, 5.0, 1.0]) == 127).all()      # |c| >= 2 everywhere
    assert P.bitmap("fractal", [-1.0, 0.0, 0.0]).tolist() == [0] * 225   # z = 0: one point, repeated


# ---- landscape ---------------------------------------------------------------------------------------------------

def test_landscape_interpolation_on_a_ring():
    # rising leg 2 -> 7 over 5 steps, falling leg 7 -> 2 (through the end) over 5 steps
    assert P.bitmap("landscape", [2, 7, 0, 100, 0, 0], length=10).tolist() == \
        [40, 20, 0, 20, 40, 60, 80, 100, 80, 60]
    # truncation toward zero: up 0 -> 10 over 3 (3.33 -> 3, 6.67 -> 6), down 10 -> 0 over 7 (-1.43 -> -1, ...)
    assert P.bitmap("landscape", [0, 3, 0, 10, 0, 0], length=10).tolist() == \
        [0, 3, 6, 10, 9, 8, 6, 5, 3, 2]
    # p1 > p2: the first leg wraps
    assert P.bitmap("landscape", [8, 2, 100, 0, 0, 0], length=10).tolist() == \
        [50, 25, 0, 16, 33, 50, 66, 83, 100, 75]
    # p1 = p2: one leg round the whole ring from h1 towards h2
    assert P.bitmap("landscape", [3, 3, 0, 100, 0, 0], length=10).tolist() == \
        [70, 80, 90, 0, 10, 20, 30, 40, 50, 60]


def test_landscape_valley():
    base = [2, 7, 0, 100]
    # wb pixels from pb - floor(wb / 2), wrapping round the ring
    assert P.bitmap("landscape", base + [0, 3], length=10).tolist() == [0, 0, 0, 20, 40, 60, 80, 100, 80, 0]
    assert P.bitmap("landscape", base + [5, 4], length=10).tolist() == [40, 20, 0, 0, 0, 0, 0, 100, 80, 60]
    assert P.bitmap("landscape", base + [9, 9], length=10).tolist() == [0, 0, 0, 0, 40, 0, 0, 0, 0, 0]
    # the command-line example: 0 -> 127 over 10..200, back to 0 through the end; valley 80..119
    b = P.bitmap("landscape", [10, 200, 0, 127, 100, 40])
    assert b[10] == 0 and b[200] == 127 and b[0] == 127 + int(-127 * 25 / 35) == 37
    assert (b[80:120] == 0).all() and b[79] > 0 and b[120] > 0
    assert np.flatnonzero(b == 0).tolist() == [10, 11] + list(range(80, 120))


def test_landscape_224():
    b = P.bitmap("landscape", [0, 112, 0, 112, 0, 4], length=224)
    assert b.shape == (224,)
    assert np.flatnonzero(b == 0).tolist() == [0, 1, 222, 223]   # the valley wraps at 224, not 225
    b = P.bitmap("landscape", [0, 112, 0, 112, 100, 0], length=224)
    assert b[112] == 112 and b[221] == 112 + int(-112 * 109 / 112) == 3
    assert b.tolist() == [int(v) for v in _buffer_build(P.ENC_LANDSCAPE, [0, 112, 0, 112, 100, 0], 1, 224)]
    r = P.rules(P.ENC_LANDSCAPE, 1, 224)
    assert r.clip_high.tolist() == [223, 223, 127, 127, 223, 223]
    assert r.init_high.tolist() == [223, 223, 127, 127, 223, 157]
    with pytest.raises(ValueError, match="p1 must be in"):
        P.bitmap("landscape", [224, 0, 0, 0, 0, 0], length=224)


# ---- Mondrian ----------------------------------------------------------------------------------------------------

def _grid(b):
    return np.asarray(b).reshape(15, 15)     # [row j, column i]


def test_mondrian_horizontal_split():
    g = _grid(P.bitmap("mondrian", [0, 0, 5, 50, 100, 3]))
    assert (g[:, :3] == 0).all()                                   # black band: first 3 columns
    assert (g[:5, 3:] == 50).all() and (g[5:, 3:] == 100).all()    # rows < 5: v1, rows >= 5: v2


def test_mondrian_vertical_split():
    g = _grid(P.bitmap("mondrian", [0, 1, 7, 20, 90, 2]))
    assert (g[:2] == 0).all()                                      # black band: first 2 rows
    assert (g[2:, :7] == 20).all() and (g[2:, 7:] == 90).all()     # columns < 7: v1, columns >= 7: v2


@pytest.mark.parametrize("pb,lines", [(0, []), (1, [0]), (15, list(range(15))), (16, [14]), (17, [13, 14]),
                                      (29, list(range(1, 15)))])
def test_mondrian_black_band(pb, lines):
    # §5.2: pb <= 15 blacks the first pb lines, pb > 15 the last pb - 15 lines
    for d in (0, 1):
        g = _grid(P.bitmap("mondrian", [0, d, 8, 60, 70, pb]))
        black = g == 0
        rows_or_cols = black.all(axis=0) if d == 0 else black.all(axis=1)
        assert np.flatnonzero(rows_or_cols).tolist() == lines
        assert black.sum() == 15 * len(lines)


def test_mondrian_split_positions():
    assert (P.bitmap("mondrian", [0, 0, 0, 50, 100, 0]) == 100).all()     # p = 0: all v2
    assert (P.bitmap("mondrian", [0, 1, 15, 50, 100, 0]) == 50).all()     # p = 15: all v1
    assert (P.bitmap("mondrian", [1, 1, 15, 0, 0, 0]) == 0).all()         # v = 0 is black too


def test_mondrian_min_max():
    a, b = [0, 5, 50, 100, 3], [1, 7, 20, 90, 20]
    pa, pb = P.bitmap("mondrian", [0] + a), P.bitmap("mondrian", [0] + b)
    assert P.bitmap("mondrian", [0] + a + b, portions=2).tolist() == np.minimum(pa, pb).tolist()
    assert P.bitmap("mondrian", [1] + a + b, portions=2).tolist() == np.maximum(pa, pb).tolist()
    g = _grid(P.bitmap("mondrian", [0] + a + b, portions=2))
    assert g[0, 0] == 0 and g[0, 3] == 20 and g[0, 7] == 50 and g[5, 7] == 90 and (g[10:] == 0).all()
    g = _grid(P.bitmap("mondrian", [1] + a + b, portions=2))
    assert g[0, 0] == 20 and g[0, 3] == 50 and g[0, 7] == 90 and g[5, 7] == 100 and g[10, 0] == 0
    assert (g == 0).sum() == 15                       # only the two bands' overlap stays black
    four = [a, b, [0, 2, 127, 1, 0], [1, 9, 3, 4, 28]]
    maps = [P.bitmap("mondrian", [0] + p) for p in four]
    assert P.bitmap("mondrian", [1] + sum(four, []), portions=4).tolist() == np.max(maps, axis=0).tolist()
    assert P.bitmap("mondrian", [0] + sum(four, []), portions=4).tolist() == np.min(maps, axis=0).tolist()


# ---- the compiled builder ----------------------------------------------------------------------------------------

def _buffer_build(code, params, portions, length):
    flat = np.r_[-7.0, np.asarray(params, dtype=np.float64), -7.0]
    out = np.full(length + 6, -1.0)
    _caller(code, flat, portions, length, out)
    assert (out[:3] == -1).all() and (out[3 + length:] == -1).all()
    return out[3:3 + length]


@pytest.mark.parametrize("code,params,portions,length", [
    (0, P.FRACTAL_SEEDS[3], 1, 225), (1, [10, 200, 0, 127, 100, 40], 1, 224),
    (2, [1, 0, 5, 50, 100, 3, 1, 7, 20, 90, 20], 2, 225)])
def test_build_from_nrt_free_code(code, params, portions, length):
    assert _buffer_build(code, params, portions, length).tolist() == \
        P.bitmap(code, params, portions, length).astype(float).tolist()


@pytest.mark.parametrize("code,params,portions", [
    (1, [-50, 1e9, -3, 400, np.nan, 1e12], 1), (1, [np.inf, -np.inf, 0, 0, 224, 224], 1),
    (2, [7, -3, 99, -5, 900, 1e6, 3, np.nan, 1, 2, 3], 2)])
def test_build_clamps_wild_parameters(code, params, portions):
    for length in (225, 224):
        out = _buffer_build(code, params, portions, length)
        assert ((out >= 0) & (out <= 127) & (out == np.round(out))).all()


def test_validate_errors():
    with pytest.raises(ValueError, match="takes 6 parameters"):
        P.bitmap("landscape", [1, 2, 3])
    with pytest.raises(ValueError, match="h1 must be an integer"):
        P.bitmap("landscape", [1, 2, 3.5, 4, 5, 6])
    with pytest.raises(ValueError, match=r"pb0 must be in \[0, 29\]"):
        P.bitmap("mondrian", [0, 0, 5, 50, 100, 30])
    with pytest.raises(ValueError, match="finite"):
        P.bitmap("fractal", [np.nan, 0, 1])
    with pytest.raises(ValueError, match="unknown encoding"):
        P.bitmap("voronoi", [1])
    assert P.param_count(P.ENC_FRACTAL, 1) == 3 and P.param_count(P.ENC_LANDSCAPE, 4) == 6
    assert [P.param_count(P.ENC_MONDRIAN, k) for k in (1, 2, 4)] == [6, 11, 21]
    assert P.ENCODINGS == {"fractal": 0, "landscape": 1, "mondrian": 2}


# ---- rules, initialisation and mutation --------------------------------------------------------------------------

def test_rules_tables():
    r = P.rules(P.ENC_LANDSCAPE, 1)             # Table 5.2, order (p1, p2, h1, h2, pb, wb)
    assert r.clip_low.tolist() == [0] * 6 and r.clip_high.tolist() == [224, 224, 127, 127, 224, 224]
    assert r.init_low.tolist() == [0] * 6 and r.init_high.tolist() == [224, 224, 127, 127, 224, 157]
    assert r.delta.tolist() == [112, 112, 64, 64, 112, 56] and r.integer.all() and not r.flip.any()
    r = P.rules(P.ENC_MONDRIAN, 2)              # Table 5.1, (op, then d, p, v1, v2, pb per portion)
    assert r.clip_high.tolist() == [1] + [1, 15, 127, 127, 29] * 2
    assert r.init_high.tolist() == r.clip_high.tolist() and r.init_low.tolist() == [0] * 11
    assert r.delta[[2, 3, 4, 5]].tolist() == [8, 64, 64, 15]
    assert r.flip.tolist() == [True] + [True, False, False, False, False] * 2 and r.integer.all()
    r = P.rules(P.ENC_FRACTAL, 1)               # §3.1.3: +-0.5, no clipping; §5.5 box for random sampling
    assert r.delta.tolist() == [0.5] * 3 and np.isinf(r.clip_low).all() and np.isinf(r.clip_high).all()
    assert r.init_low.tolist() == [-2, -1, -2] and r.init_high.tolist() == [1, 1, 2] and not r.integer.any()


def test_random_definitions():
    rng = np.random.default_rng(5)
    d = P.random_definitions(P.ENC_FRACTAL, 1, rng, 2000)
    idx = [int(np.flatnonzero((P.FRACTAL_SEEDS == row).all(axis=1))[0]) for row in d]
    assert np.bincount(idx, minlength=10).min() > 150                 # every seed, uniformly
    d = P.random_definitions(P.ENC_FRACTAL, 1, rng, 5000, seeds=False)
    assert (d.min(axis=0) >= [-2, -1, -2]).all() and (d.max(axis=0) <= [1, 1, 2]).all()
    assert (d.min(axis=0) < [-1.99, -0.99, -1.99]).all() and (d.max(axis=0) > [0.99, 0.99, 1.99]).all()
    for code, k in ((P.ENC_LANDSCAPE, 1), (P.ENC_MONDRIAN, 1), (P.ENC_MONDRIAN, 4)):
        r = P.rules(code, k)
        d = P.random_definitions(code, k, rng, 20000)
        assert d.dtype == np.float64 and d.shape == (20000, P.param_count(code, k))
        assert (d == np.round(d)).all()
        assert d.min(axis=0).tolist() == r.init_low.tolist() and d.max(axis=0).tolist() == r.init_high.tolist()
    d = P.random_definitions(P.ENC_LANDSCAPE, 1, rng, 500, length=224)
    assert d[:, [0, 1, 4]].max() <= 223 and d[:, 5].max() <= 157


def test_mutation_ranges_and_clipping():
    rng = np.random.default_rng(9)
    for code, k in ((P.ENC_LANDSCAPE, 1), (P.ENC_MONDRIAN, 2)):
        r = P.rules(code, k)
        d = P.random_definitions(code, k, rng, 4000)
        assert np.array_equal(P.mutate_definitions(code, k, rng, d, 0.0), d)
        m = P.mutate_definitions(code, k, rng, d, 1.0)
        assert (m == np.round(m)).all() and (m >= r.clip_low).all() and (m <= r.clip_high).all()
        step = np.abs(m - d)
        assert (step[:, ~r.flip] <= r.delta[~r.flip]).all()
        assert (m[:, r.flip] == 1 - d[:, r.flip]).all()                 # op and d flip
        room = d + r.delta <= r.clip_high                              # unclipped upward steps reach +delta
        assert all((m - d)[room[:, c], c].max() == r.delta[c] for c in np.flatnonzero(~r.flip))
        # clipping piles the overshoot on the bounds
        low = P.mutate_definitions(code, k, rng, np.zeros_like(d) + r.clip_low, 1.0)
        assert ((low[:, ~r.flip] == 0).mean(axis=0) > 0.45).all()
    d = P.random_definitions(P.ENC_LANDSCAPE, 1, rng, 20000)
    m = P.mutate_definitions(P.ENC_LANDSCAPE, 1, rng, d, 0.1)
    assert 0.09 < (m != d).mean() < 0.105                          # p = rate per parameter (minus zero steps)
    f = np.tile(P.FRACTAL_SEEDS, (400, 1))
    m = P.mutate_definitions(P.ENC_FRACTAL, 1, rng, f, 1.0)
    assert (np.abs(m - f) <= 0.5).all() and np.abs(m - f).max() > 0.49 and (m != f).all()
    far = P.mutate_definitions(P.ENC_FRACTAL, 1, rng, np.full((1000, 3), 50.0), 1.0)
    assert far.max() > 50.4                                         # no clipping for fractal coordinates
    with pytest.raises(ValueError, match="float64"):
        P.mutate_definitions(P.ENC_LANDSCAPE, 1, rng, np.zeros((3, 5)), 0.1)


def test_ppsn2012_mutation_wraps_landscape_positions_and_flips_mondrian_bits():
    rng = np.random.default_rng(5)
    d = P.random_definitions(P.ENC_LANDSCAPE, 1, rng, 4000)
    assert np.array_equal(P.mutate_definitions_ppsn2012(P.ENC_LANDSCAPE, 1, rng, d, 0.0), d)
    m = P.mutate_definitions_ppsn2012(P.ENC_LANDSCAPE, 1, rng, d, 1.0)
    r = P.rules(P.ENC_LANDSCAPE, 1)
    assert (m >= r.clip_low).all() and (m <= r.clip_high).all() and (m == np.round(m)).all()
    edge = np.full((4000, 6), 224.0)
    w = P.mutate_definitions_ppsn2012(P.ENC_LANDSCAPE, 1, rng, edge, 1.0)
    assert (w[:, [0, 1, 4]] < 112).mean() > 0.45           # positions wrap past 224 to the start, not clipped
    assert (w[:, [2, 3]] == 127).mean() > 0.45             # heights clip at 127
    md = P.random_definitions(P.ENC_MONDRIAN, 2, rng, 4000)
    mm = P.mutate_definitions_ppsn2012(P.ENC_MONDRIAN, 2, rng, md, 1.0)
    for b in (1, 6):
        assert (mm[:, b] == 1 - md[:, b]).all()                                    # d flips
        assert (np.abs(mm[:, b + 1] - md[:, b + 1]) == 1).all()                    # p: lowest bit
        diff = mm[:, b + 2].astype(int) ^ md[:, b + 2].astype(int)                 # v1: one bit of seven
        assert set(np.unique(diff)) == {1, 2, 4, 8, 16, 32, 64}
        assert ((mm[:, b + 4] >= 0) & (mm[:, b + 4] <= 29)).all()
    f = np.tile(P.FRACTAL_SEEDS, (10, 1))
    assert np.array_equal(P.mutate_definitions_ppsn2012(P.ENC_FRACTAL, 1, np.random.default_rng(1), f, 1.0),
                          P.mutate_definitions(P.ENC_FRACTAL, 1, np.random.default_rng(1), f, 1.0))


# ---- §5.5 statistics ----------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def stats():
    rng = np.random.default_rng(55)
    return {key: P.sample_statistics(code, k, rng, 20000)
            for key, code, k in (("fractal", 0, 1), ("landscape", 1, 1), ("m1", 2, 1), ("m2", 2, 2), ("m4", 2, 4))}


def test_stats_fractal(stats):
    s = stats["fractal"]       # §5.5.1 (measured at 100,000: 0.219 / 0.034 / 0.243)
    assert abs(s.no_black_fraction - 0.22) < 0.02                  # "about 22% ... not one black pixel"
    assert 0.025 < s.all_black_fraction < 0.05                     # "approximately 4% ... fully black"
    assert 0.21 < s.mean_black_fraction < 0.29                     # "one quarter of black pixels"
    assert s.values[96:].sum() > 0.65 and s.values[1:96].sum() < 0.03   # three quarters near white
    assert int(np.argmax(s.nonblack)) + 1 >= 118                   # the spike close to white
    assert abs(s.values.sum() - 1) < 1e-12 and abs(s.black_counts.sum() - 1) < 1e-12


def test_stats_landscape(stats):
    s = stats["landscape"]     # §5.5.2
    assert abs(s.mean_black_fraction - 1 / 3) < 0.03               # "on average a third of black pixels"
    assert s.black_counts[158:].sum() < 0.003                      # "dropping to zero outside [0, 157]"
    mid = s.nonblack[40:88].mean() / s.nonblack[[0, 1, 124, 125]].mean()
    assert mid > 1.3                                               # semi-circular: middle values more likely


def test_stats_mondrian(stats):
    m1, m2, m4 = stats["m1"], stats["m2"], stats["m4"]   # §5.5.3
    for s in (m1, m2, m4):
        assert abs(s.mean_black_fraction - 0.5) < 0.03             # "fifty percent of black pixels"
    extremes = [s.no_black_fraction + s.all_black_fraction for s in (m1, m2, m4)]
    assert extremes[0] < extremes[1] < extremes[2] and extremes[2] > 0.5   # "most ... all black or none"
    counts = np.arange(226)
    assert m1.black_counts[counts % 15 == 0].sum() > 0.97          # Mondrian-1: multiples of 15
    light = lambda s: (s.nonblack[63:] * np.arange(64, 128)).sum() / s.nonblack[63:].sum()  # noqa: E731
    assert np.mean(m4.nonblack[:64]) < np.mean(m1.nonblack[:64])   # darker values give way to lighter ones
    assert light(m4) > light(m1)


# ---- command line ------------------------------------------------------------------------------------------------

def _grn(*args):
    return subprocess.run([sys.executable, "-m", "grn.cli", "proteins", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)


def test_cli_show_json():
    r = _grn("show", "fractal", "-0.7386,0.2633,0.9506", "--json")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1
    obj = json.loads(lines[0])
    assert obj["encoding"] == "fractal" and obj["params"] == [-0.7386, 0.2633, 0.9506]
    assert obj["pixels"] == twin(-0.7386, 0.2633, 0.9506)
    r = _grn("show", "landscape", "10,200,0,127,100,40", "--json", "--length", "224")
    obj = json.loads(r.stdout)
    assert obj["params"] == [10, 200, 0, 127, 100, 40]
    assert obj["pixels"] == P.bitmap("landscape", [10, 200, 0, 127, 100, 40], length=224).tolist()


@pytest.mark.parametrize("args,msg", [
    (("landscape", "10,200,0,127,100"), "takes 6 parameters"),
    (("fractal", "0.1,abc,0.5"), "'abc' is not a number"),
    (("mondrian", "0,0,5,50,100,31"), "pb0 must be in"),
])
def test_cli_bad_params_exit_2(args, msg):
    from grn.cli import main
    if args[0] == "landscape":          # one case through a real process, the rest in-process
        r = _grn("show", *args)
        assert r.returncode == 2 and msg in r.stderr and not r.stdout
        return
    with pytest.raises(SystemExit) as e:
        sys.exit(main(["proteins", "show", *args]))
    assert e.value.code == 2


def test_cli_text_and_stats(capsys):
    from grn.cli import main
    assert main(["proteins", "show", "mondrian", "1,0,5,50,100,3,1,7,20,90,20"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("# mondrian-2") and len(out) == 16
    first_row = P.bitmap("mondrian", [1, 0, 5, 50, 100, 3, 1, 7, 20, 90, 20], 2)[:15]
    assert [int(v) for v in out[1].split()] == first_row.tolist()
    assert main(["proteins", "stats", "mondrian", "--portions", "2", "--samples", "3000", "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["samples"] == 3000 and obj["portions"] == 2 and len(obj["black_counts"]) == 226
    assert abs(obj["mean_black_fraction"] - 0.5) < 0.05


def test_cli_png(tmp_path, capsys, monkeypatch):
    """Each figure shows the protein's pixels: its images' arrays and its bars, read back from matplotlib."""
    pytest.importorskip("matplotlib")
    from grn import proteins_cli
    from grn.cli import main
    from grn.figures import save_png
    drawn = {}

    def record(fig, path):
        drawn[Path(path).name] = fig
        return save_png(fig, path)
    monkeypatch.setattr(proteins_cli, "save_png", record)
    seeds = tmp_path / "seeds.png"
    assert main(["proteins", "show", "fractal", "seeds", "--png", str(seeds)]) == 0
    assert main(["proteins", "show", "landscape", "1,2,3,4,5,6", "--png", str(tmp_path / "l.png")]) == 0
    assert main(["proteins", "stats", "mondrian", "--portions", "4", "--samples", "500",
                 "--png-dir", str(tmp_path / "st")]) == 0
    files = [seeds, tmp_path / "l.png"] + sorted((tmp_path / "st").glob("*.png"))
    assert [f.name for f in files] == ["seeds.png", "l.png", "mondrian-4-a-gradient.png", "mondrian-4-b-nonblack.png",
                                       "mondrian-4-c-blacks.png"] == list(drawn)
    for f in files:
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    panels = drawn["seeds.png"].axes
    assert len(panels) == 10
    for ax, s in zip(panels, P.FRACTAL_SEEDS):
        np.testing.assert_array_equal(ax.images[0].get_array(), P.bitmap("fractal", s).reshape(15, 15))

    pixels = P.bitmap("landscape", [1, 2, 3, 4, 5, 6])
    strip, square = drawn["l.png"].axes
    np.testing.assert_array_equal(strip.images[0].get_array(), pixels[None, :])
    np.testing.assert_array_equal(strip.get_lines()[0].get_ydata(), pixels)
    np.testing.assert_array_equal(square.images[0].get_array(), pixels.reshape(15, 15))

    st = P.sample_statistics("mondrian", 4, np.random.default_rng(0), 500)      # --seed 0, the default
    average, gradient = drawn["mondrian-4-a-gradient.png"].axes
    np.testing.assert_allclose(average.images[0].get_array(), st.mean_protein.reshape(15, 15))
    shades = gradient.images[0].get_array()[0]
    assert shades.size == 1000 and (np.diff(shades) >= 0).all()     # black to white, by frequency
    assert (shades == 0).mean() == pytest.approx(st.values[0], abs=1e-3)
    for name, want in (("mondrian-4-b-nonblack.png", st.nonblack), ("mondrian-4-c-blacks.png", st.black_counts)):
        heights = [bar.get_height() for bar in drawn[name].axes[0].patches]
        np.testing.assert_array_equal(heights, want)
