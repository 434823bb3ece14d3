"""Variation operators of the flat genomes (models.genome) on the IMRO layout with the §6.4 constants
(N = 8, L_max = 128, tau_max = 4, W/alpha/beta max 8) and on the RNN layout (§4.6)."""
from __future__ import annotations

import re

import numpy as np
import pytest

from models.genome import LayoutBuilder
from models.imro import IMROConfig
from models.registry import MODEL_IMRO, MODEL_RNN, Model, build_model
from models.rnn import RNNConfig
from protocol.spec import IMROSpec, RNNSpec

N = 8
N_IN = 4      # single pole with velocities
N_REG = 2
N_OUT = 1


@pytest.fixture(scope="module")
def layout():
    return IMROConfig(n_inputs=N_IN, n_outputs=N_OUT).layout()


def idx(layout, pattern: str) -> np.ndarray:
    """Positions whose name fully matches the regular expression ``pattern``."""
    rx = re.compile(pattern)
    out = np.array([i for i, n in enumerate(layout.names) if rx.fullmatch(n)], dtype=np.int64)
    assert out.size, f"no parameter matches {pattern!r}"
    return out


def is_int(x: np.ndarray) -> bool:
    return bool(np.all(x == np.round(x)))


# ---- layout shape -------------------------------------------------------------------------------------
def test_imro_layout_size_and_offsets_match_the_compiled_step(layout):
    """The names at the offsets models.imro.step reads must be the parameters it means."""
    in_sz, reg_sz, out_sz = N + 1, 3 * N + 4, 2 * N + 3
    assert layout.size == N_IN * in_sz + N_REG * reg_sz + N_OUT * out_sz == 111
    for i in range(N_IN):
        assert layout.names[i * in_sz + N] == f"in{i}.beta"
        assert [layout.names[i * in_sz + j] for j in range(N)] == [f"in{i}.L[{j}]" for j in range(N)]
    reg0 = N_IN * in_sz
    for g in range(N_REG):
        b = reg0 + g * reg_sz
        assert layout.names[b] == f"reg{g}.M[0]"
        assert layout.names[b + N] == f"reg{g}.W[0]"
        assert layout.names[b + 2 * N] == f"reg{g}.alpha"
        assert layout.names[b + 2 * N + 1] == f"reg{g}.theta"
        assert layout.names[b + 2 * N + 2] == f"reg{g}.L[0]"
        assert layout.names[b + 3 * N + 2] == f"reg{g}.beta"
        assert layout.names[b + 3 * N + 3] == f"reg{g}.tau"
    out0 = reg0 + N_REG * reg_sz
    assert layout.names[out0] == "out0.M[0]"
    assert layout.names[out0 + N] == "out0.W[0]"
    assert layout.names[out0 + 2 * N] == "out0.alpha"
    assert layout.names[out0 + 2 * N + 1] == "out0.theta"
    assert layout.names[out0 + 2 * N + 2] == "out0.gamma"


def test_units_every_scalar_is_its_own_unit_and_each_mask_is_one(layout):
    masks = idx(layout, r".*\.M\[\d\]")
    assert layout.is_mask[masks].all() and layout.is_mask.sum() == masks.size == (N_REG + N_OUT) * N
    scalars = np.nonzero(~layout.is_mask)[0]
    assert np.unique(layout.unit[scalars]).size == scalars.size
    for gene in [f"reg{g}" for g in range(N_REG)] + [f"out{k}" for k in range(N_OUT)]:
        m = idx(layout, rf"{gene}\.M\[\d\]")
        assert np.unique(layout.unit[m]).size == 1
        assert not np.isin(layout.unit[m], layout.unit[scalars]).any()
    assert layout.n_units == scalars.size + N_REG + N_OUT


def test_model_registry_builds_the_same_layout_with_rate_0_1():
    model = build_model(IMROSpec(name="imro"), N_IN, N_OUT, real_outputs=False)
    ref = IMROConfig(n_inputs=N_IN, n_outputs=N_OUT).layout()
    assert model.kind == MODEL_IMRO and model.mutation_rate == 0.1
    assert model.layout.names == ref.names
    for f in ("init_low", "init_high", "integer", "delta", "clip_low", "clip_high", "unit", "is_mask"):
        np.testing.assert_array_equal(getattr(model.layout, f), getattr(ref, f))


# ---- initialisation ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def population(layout):
    return layout.random(np.random.default_rng(12345), 4000)


@pytest.mark.parametrize("pattern,lo,hi", [
    (r"(reg|out)\d\.W\[\d\]", -8.0, 8.0),
    (r"(reg|out)\d\.alpha", -8.0, 8.0),
    (r"(in|reg)\d\.beta", -8.0, 8.0),
    (r"(reg|out)\d\.theta", -1.0, 1.0),
    (r"out\d\.gamma", -1.0, 1.0),
])
def test_random_real_parameters_uniform_in_init_range(layout, population, pattern, lo, hi):
    v = population[:, idx(layout, pattern)]
    assert v.min() >= lo and v.max() <= hi
    span = hi - lo
    assert v.min() < lo + 0.01 * span and v.max() > hi - 0.01 * span   # the whole range is used
    assert not is_int(v)
    assert abs(v.mean() - (lo + hi) / 2) < 0.02 * span
    # uniform: each quarter of the range holds ~25%
    counts = np.histogram(v, bins=4, range=(lo, hi))[0] / v.size
    np.testing.assert_allclose(counts, 0.25, atol=0.02)


def test_random_regulatory_levels_are_integers_in_pm128(layout, population):
    v = population[:, idx(layout, r"reg\d\.L\[\d\]")]
    assert is_int(v)
    assert v.min() == -128 and v.max() == 128
    values, counts = np.unique(v, return_counts=True)
    assert values.size == 257                      # every integer of [-128, 128] occurs
    assert counts.min() > 0.3 * v.size / 257        # roughly uniform, endpoints included


def test_random_tau_integers_0_to_4(layout, population):
    v = population[:, idx(layout, r"reg\d\.tau")]
    values, counts = np.unique(v, return_counts=True)
    np.testing.assert_array_equal(values, [0, 1, 2, 3, 4])
    np.testing.assert_allclose(counts / v.size, 0.2, atol=0.02)


def test_random_input_levels_are_zero_except_own_level(layout, population):
    for i in range(N_IN):
        lv = population[:, idx(layout, rf"in{i}\.L\[\d\]")]
        expected = np.zeros(N)
        expected[i] = 128
        assert (lv == expected).all()


def test_negative_input_levels_option_starts_inputs_at_minus_lmax_off_their_position():
    model = build_model(IMROSpec(name="imro", input_levels="negative"), N_IN, N_OUT, False)
    lay = model.layout
    pop = model.random(np.random.default_rng(3), 50)
    for i in range(N_IN):
        expected = np.full(N, -128.0)
        expected[i] = 128
        assert (pop[:, idx(lay, rf"in{i}\.L\[\d\]")] == expected).all()
    # regulatory levels are untouched by the option
    assert (pop[:, idx(lay, r"reg0\.L\[\d\]")] > 0).any()


def test_random_masks_are_fair_bits(layout, population):
    v = population[:, layout.is_mask]
    assert set(np.unique(v)) == {0.0, 1.0}
    assert abs(v.mean() - 0.5) < 0.01


def test_random_same_seed_same_genomes_different_seed_differs(layout):
    a = layout.random(np.random.default_rng(7), 10)
    b = layout.random(np.random.default_rng(7), 10)
    c = layout.random(np.random.default_rng(8), 10)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    layout.validate(a)
    assert a.dtype == np.float64 and a.shape == (10, layout.size)


# ---- mutation ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def all_mutated(layout, population):
    """Rate 1: every unit mutates once."""
    return population, layout.mutate(np.random.default_rng(99), population, 1.0)


def test_mutate_returns_a_new_array(layout, population):
    before = population.copy()
    out = layout.mutate(np.random.default_rng(1), population, 1.0)
    np.testing.assert_array_equal(population, before)
    assert out is not population and out.shape == population.shape


@pytest.mark.parametrize("pattern,half", [
    (r"(reg|out)\d\.W\[\d\]", 4.0),
    (r"(reg|out)\d\.alpha", 4.0),
    (r"(in|reg)\d\.beta", 4.0),
])
def test_real_mutation_within_half_init_range(layout, all_mutated, pattern, half):
    before, after = all_mutated
    j = idx(layout, pattern)
    d = after[:, j] - before[:, j]
    assert np.abs(d).max() <= half
    assert np.abs(d).max() > 0.98 * half        # the whole +-half range is used
    assert abs(d.mean()) < 0.03 * half
    np.testing.assert_allclose(np.histogram(d, bins=4, range=(-half, half))[0] / d.size, 0.25, atol=0.03)
    # not clipped: values leave the initial range
    assert np.abs(after[:, j]).max() > 8.0


@pytest.mark.parametrize("pattern", [r"reg\d\.L\[\d\]", r"in\d\.L\[\d\]"])
def test_level_mutation_integer_within_pm64(layout, all_mutated, pattern):
    before, after = all_mutated
    j = idx(layout, pattern)
    d = after[:, j] - before[:, j]
    assert is_int(after[:, j]) and is_int(d)
    values = np.unique(d)
    assert values.min() == -64 and values.max() == 64 and values.size == 129
    # levels are not clipped (§6.4: evolution may leave the initial bounds)
    if pattern.startswith("reg"):
        assert after[:, j].max() > 128 and after[:, j].min() < -128


def test_tau_mutation_pm1_integer_and_never_negative(layout, all_mutated):
    before, after = all_mutated
    j = idx(layout, r"reg\d\.tau")
    d = after[:, j] - before[:, j]
    assert is_int(after[:, j])
    assert set(np.unique(d)) == {-1.0, 0.0, 1.0}
    assert after[:, j].min() == 0
    assert after[:, j].max() == 5                  # not clipped above
    # from tau = 0 the step -1 is clipped back to 0
    zero = before[:, j] == 0
    assert (after[:, j][zero] >= 0).all() and (after[:, j][zero] == 1).any()
    # repeated mutation never produces a negative lifespan
    g = before
    rng = np.random.default_rng(5)
    for _ in range(20):
        g = layout.mutate(rng, g, 1.0)
        assert g[:, j].min() >= 0


def test_theta_mutation_pm_half_and_clipped_to_unit_interval(layout, all_mutated):
    before, after = all_mutated
    j = idx(layout, r"(reg|out)\d\.theta")
    d = after[:, j] - before[:, j]
    assert np.abs(d).max() <= 0.5 and np.abs(d).max() > 0.49
    assert after[:, j].min() >= -1.0 and after[:, j].max() <= 1.0
    # at the bound: a clipped value sits exactly on it
    g = before.copy()
    g[:, j] = 1.0
    m = layout.mutate(np.random.default_rng(3), g, 1.0)[:, j]
    assert m.max() == 1.0 and (m == 1.0).mean() > 0.4 and m.min() >= 0.5
    g[:, j] = -1.0
    m = layout.mutate(np.random.default_rng(4), g, 1.0)[:, j]
    assert m.min() == -1.0 and (m == -1.0).mean() > 0.4 and m.max() <= -0.5


def test_gamma_mutation_pm_0_1_unclipped(layout, all_mutated):
    before, after = all_mutated
    j = idx(layout, r"out\d\.gamma")
    d = after[:, j] - before[:, j]
    assert np.abs(d).max() <= 0.1 and np.abs(d).max() > 0.098
    g = before.copy()
    g[:, j] = 1.0
    m = layout.mutate(np.random.default_rng(6), g, 1.0)[:, j]
    assert m.max() > 1.05 and 0.4 < (m > 1.0).mean() < 0.6    # gamma can leave [-1, 1]
    g[:, j] = -1.0
    m = layout.mutate(np.random.default_rng(7), g, 1.0)[:, j]
    assert m.min() < -1.05


def test_mask_mutation_flips_exactly_one_bit(layout, all_mutated):
    before, after = all_mutated
    for gene in ("reg0", "reg1", "out0"):
        j = idx(layout, rf"{gene}\.M\[\d\]")
        flipped = (after[:, j] != before[:, j]).sum(axis=1)
        assert (flipped == 1).all()
        assert set(np.unique(after[:, j])) == {0.0, 1.0}
        # the flipped bit is uniform over the N positions
        which = np.argmax(after[:, j] != before[:, j], axis=1)
        np.testing.assert_allclose(np.bincount(which, minlength=N) / which.size, 1 / N, atol=0.025)


def test_mask_mutation_at_rate_0_1_flips_at_most_one_bit_per_mask(layout, population):
    after = layout.mutate(np.random.default_rng(11), population, 0.1)
    for gene in ("reg0", "reg1", "out0"):
        j = idx(layout, rf"{gene}\.M\[\d\]")
        flipped = (after[:, j] != population[:, j]).sum(axis=1)
        assert flipped.max() == 1
        p = flipped.mean()
        assert abs(p - 0.1) < 4 * np.sqrt(0.1 * 0.9 / flipped.size)


@pytest.mark.parametrize("rate", [0.1, 0.3])
def test_per_parameter_mutation_rate(layout, population, rate):
    after = layout.mutate(np.random.default_rng(21), population, rate)
    # real-valued parameters: a hit always changes the value (clip can only shrink a theta step)
    j = idx(layout, r"(reg|out)\d\.(W\[\d\]|alpha)|(in|reg)\d\.beta|out\d\.gamma")
    changed = after[:, j] != population[:, j]
    n = changed.size
    assert abs(changed.mean() - rate) < 4 * np.sqrt(rate * (1 - rate) / n)
    # independently per parameter and per genome
    per_param = changed.mean(axis=0)
    assert np.all(np.abs(per_param - rate) < 5 * np.sqrt(rate * (1 - rate) / changed.shape[0]))
    # integer levels: a hit changes the value unless the drawn step is 0 (p = 1/129)
    k = idx(layout, r"reg\d\.L\[\d\]")
    ch = (after[:, k] != population[:, k]).mean()
    expected = rate * 128 / 129
    assert abs(ch - expected) < 4 * np.sqrt(expected * (1 - expected) / (population.shape[0] * k.size))


def test_rate_zero_changes_nothing_rate_given_by_model(layout, population):
    np.testing.assert_array_equal(layout.mutate(np.random.default_rng(0), population, 0.0), population)
    model = Model(MODEL_IMRO, IMROConfig(N_IN, N_OUT).dims(), layout, 0.0)
    a = population[:50]
    np.testing.assert_array_equal(model.offspring(np.random.default_rng(0), a, np.arange(50), np.arange(50)), a)



# ---- mutation scale first, then value (§8.2, Hornby 2009) -------------------------------------------------
def test_mutation_scales_draw_the_decade_first_then_the_step(layout, population):
    """Three decades: a real step's magnitude falls in [0, 4], [0, 0.4] or [0, 0.04], each a third of the time;
    integer levels keep steps of at least 1 (64, 6 or 1); masks still flip one bit."""
    after = layout.mutate(np.random.default_rng(99), population, 1.0, scales=3)
    j = idx(layout, r"(reg|out)\d\.(W\[\d\]|alpha)|(in|reg)\d\.beta")
    d = np.abs(after[:, j] - population[:, j]).ravel()
    assert d.max() <= 4.0 and d.max() > 3.9
    shares = np.array([(d > 0.4).mean(), ((d > 0.04) & (d <= 0.4)).mean(), (d <= 0.04).mean()])
    # |step| uniform in [0, 4], [0, 0.4] or [0, 0.04]: P(> 0.4) = 0.9 / 3, P(0.04, 0.4] = (0.09 + 0.9) / 3
    np.testing.assert_allclose(shares, [0.9 / 3, 0.99 / 3, 1.11 / 3], atol=0.01)
    k = idx(layout, r"reg\d\.L\[\d\]")
    steps = np.abs(after[:, k] - population[:, k]).ravel()
    assert is_int(steps) and steps.max() == 64
    assert 0.6 < (steps <= 6).mean() < 0.75          # two thirds at scales 6 and 1, plus small steps at 64
    m = idx(layout, r"reg0\.M\[\d\]")
    assert ((after[:, m] != population[:, m]).sum(axis=1) == 1).all()


def test_one_mutation_scale_is_the_thesis_rule_bit_for_bit(layout, population):
    np.testing.assert_array_equal(layout.mutate(np.random.default_rng(5), population, 0.1, scales=1),
                                  layout.mutate(np.random.default_rng(5), population, 0.1))
    spec = IMROSpec(name="imro", mutation_scales=3)
    model = build_model(spec, N_IN, N_OUT, real_outputs=False)
    a = population[:40]
    r = np.random.default_rng(8)
    expected = layout.mutate(r, layout.crossover(r, a, a[::-1]), 0.1, scales=3)
    np.testing.assert_array_equal(model.offspring(np.random.default_rng(8), a, np.arange(40), np.arange(40)[::-1]),
                                  expected)


def test_sigma_pi_layout_appends_pair_mask_and_weights_to_each_gene():
    """N = 8: 28 pairs; each regulatory and output gene gains a 28-bit mask (one mutation unit) and 28 weights in
    [-1, 1] (W_max / beta_max) mutating by +-0.5, after its §6.3 parameters."""
    plain = IMROConfig(n_inputs=N_IN, n_outputs=N_OUT).layout()
    sp = IMROConfig(n_inputs=N_IN, n_outputs=N_OUT, sigma_pi=True).layout()
    assert sp.size == plain.size + (N_REG + N_OUT) * 56
    v = idx(sp, r"(reg|out)\d\.V\[\d+\]")
    assert v.size == 3 * 28 and (sp.init_low[v] == -1).all() and (sp.init_high[v] == 1).all()
    assert (sp.delta[v] == 0.5).all()
    p = idx(sp, r"reg0\.P\[\d+\]")
    assert p.size == 28 and sp.is_mask[p].all() and np.unique(sp.unit[p]).size == 1
    assert sp.names.index("reg0.P[0]") == sp.names.index("reg0.tau") + 1
    assert sp.names.index("out0.P[0]") == sp.names.index("out0.gamma") + 1
    after = sp.mutate(np.random.default_rng(2), sp.random(np.random.default_rng(1), 500), 1.0)
    before = sp.random(np.random.default_rng(1), 500)
    assert ((after[:, p] != before[:, p]).sum(axis=1) == 1).all()

# ---- crossover --------------------------------------------------------------------------------------------
def test_uniform_crossover_unit_by_unit(layout):
    n = 4000
    a = np.zeros((n, layout.size))
    b = np.ones((n, layout.size))
    child = layout.crossover(np.random.default_rng(31), a, b)
    assert set(np.unique(child)) == {0.0, 1.0}
    # every position of a unit comes from the same parent; masks are taken whole
    for u in range(layout.n_units):
        cols = np.nonzero(layout.unit == u)[0]
        assert (child[:, cols] == child[:, cols[:1]]).all()
    for gene in ("reg0", "reg1", "out0"):
        j = idx(layout, rf"{gene}\.M\[\d\]")
        s = child[:, j].sum(axis=1)
        assert set(np.unique(s)) == {0.0, float(N)}
    # p = 0.5 per unit, independently across units
    first = child[:, [np.nonzero(layout.unit == u)[0][0] for u in range(layout.n_units)]]
    assert abs(first.mean() - 0.5) < 4 * np.sqrt(0.25 / first.size)
    per_unit = first.mean(axis=0)
    assert np.all(np.abs(per_unit - 0.5) < 5 * np.sqrt(0.25 / n))
    assert abs(np.corrcoef(first[:, 0], first[:, 1])[0, 1]) < 0.1


def test_crossover_children_take_values_from_their_own_parents(layout):
    rng = np.random.default_rng(41)
    a = layout.random(rng, 200)
    b = layout.random(rng, 200)
    child = layout.crossover(rng, a, b)
    assert ((child == a) | (child == b)).all()
    # row r of the child mixes a[r] and b[r] only
    other = np.roll(b, 1, axis=0)
    differs = (a != b) & (a != other) & (b != other)
    assert not ((child == other) & differs).any()
    np.testing.assert_array_equal(layout.crossover(rng, a, a), a)


def test_offspring_is_crossover_then_mutation(layout):
    model = Model(MODEL_IMRO, IMROConfig(N_IN, N_OUT).dims(), layout, 0.1)
    rng = np.random.default_rng(51)
    a, b = layout.random(rng, 100), layout.random(rng, 100)
    got = model.offspring(np.random.default_rng(52), np.concatenate([a, b]), np.arange(100), np.arange(100, 200))
    r = np.random.default_rng(52)
    expected = layout.mutate(r, layout.crossover(r, a, b), 0.1)
    np.testing.assert_array_equal(got, expected)


# ---- RNN layout -------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def rnn_layout():
    return RNNConfig(n_inputs=N_IN).layout()


def test_rnn_layout_shape(rnn_layout):
    w = N_IN + 5 + 1
    assert rnn_layout.size == 5 * w
    assert not rnn_layout.is_mask.any() and not rnn_layout.integer.any()
    assert rnn_layout.n_units == rnn_layout.size          # crossover weight by weight (§4.6)
    model = build_model(RNNSpec(name="rnn"), N_IN, 1, real_outputs=False)
    assert model.kind == MODEL_RNN and model.mutation_rate == 0.1 and model.layout.size == 5 * w


def test_rnn_weights_uniform_in_pm1_and_mutate_by_pm_half(rnn_layout):
    rng = np.random.default_rng(61)
    g = rnn_layout.random(rng, 4000)
    assert g.min() >= -1.0 and g.max() <= 1.0 and g.min() < -0.99 and g.max() > 0.99
    assert abs(g.mean()) < 0.01
    np.testing.assert_allclose(np.histogram(g, bins=4, range=(-1, 1))[0] / g.size, 0.25, atol=0.01)
    m = rnn_layout.mutate(rng, g, 1.0)
    d = m - g
    assert np.abs(d).max() <= 0.5 and np.abs(d).max() > 0.499 and (d != 0).all()
    assert np.abs(m).max() > 1.0                         # weights are not clipped
    m = rnn_layout.mutate(rng, g, 0.1)
    rate = (m != g).mean()
    assert abs(rate - 0.1) < 4 * np.sqrt(0.09 / g.size)


def test_rnn_crossover_weight_by_weight(rnn_layout):
    n = 2000
    child = rnn_layout.crossover(np.random.default_rng(71), np.zeros((n, rnn_layout.size)),
                                 np.ones((n, rnn_layout.size)))
    assert abs(child.mean() - 0.5) < 0.01
    # the weights of one neuron are not taken as a block
    w = N_IN + 5 + 1
    block = child[:, :w].sum(axis=1)
    assert ((block > 0) & (block < w)).mean() > 0.9


# ---- builder ---------------------------------------------------------------------------------------------
def test_builder_fixed_vector_and_clip():
    b = LayoutBuilder()
    b.fixed_vector("f", [3.0, -2.0], 1, integer=True)
    b.scalar("c", -1.0, 1.0, 5.0, clip=(-1.0, 1.0))
    b.mask("m", 3)
    lay = b.build()
    assert lay.size == 6 and lay.n_units == 4
    g = lay.random(np.random.default_rng(0), 500)
    assert (g[:, 0] == 3.0).all() and (g[:, 1] == -2.0).all()
    m = lay.mutate(np.random.default_rng(1), g, 1.0)
    assert set(np.unique(m[:, 0] - g[:, 0])) <= {-1.0, 0.0, 1.0}
    assert m[:, 2].min() >= -1.0 and m[:, 2].max() <= 1.0
    assert ((m[:, 3:] != g[:, 3:]).sum(axis=1) == 1).all()


def test_component_crossover_takes_whole_gene_components_from_one_parent():
    """crossover = "component" (the ppsn2012 code's unit): promoter (M and W), activation (alpha, theta) and
    protein output (L, beta, tau) each come whole from one parent."""
    from models.imro import IMROConfig
    layout = IMROConfig(n_inputs=2, n_outputs=1, component_crossover=True).layout()
    rng = np.random.default_rng(7)
    a = np.zeros((400, layout.size))
    b = np.ones((400, layout.size))
    child = layout.crossover(rng, a, b)
    names = layout.names
    groups = {"reg0.promoter": [i for i, n in enumerate(names) if n.startswith(("reg0.M", "reg0.W"))],
              "reg0.activation": [i for i, n in enumerate(names) if n in ("reg0.alpha", "reg0.theta")],
              "reg0.output": [i for i, n in enumerate(names) if n.startswith(("reg0.L", "reg0.beta", "reg0.tau"))]}
    for positions in groups.values():
        block = child[:, positions]
        assert (block.min(axis=1) == block.max(axis=1)).all()      # whole from one parent
        assert 0.4 < block[:, 0].mean() < 0.6                       # either parent with p = 0.5
    # different components are independent
    assert not np.array_equal(child[:, groups["reg0.promoter"][0]], child[:, groups["reg0.output"][0]])
