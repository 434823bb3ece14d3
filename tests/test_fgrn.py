"""The FGRN (models/fgrn.py): compiled rollouts against the plain-Python twin, chemistry on hand-computed cases,
stochastic activation and its seeding, and the variation operators (§3.1, Alg. 4.1, Table 3.1)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from coordinator.experiment import RunDriver, setup
from models import fgrn, proteins
from protocol.spec import parse_spec
from tests import reference as ref
from workers.evaluate import evaluate, trace


def _spec(plant: dict, **model):
    return parse_spec({"plant": plant, "model": {"name": "fgrn", **model}})


def _bitmap_fn(model):
    """The twin's protein builder: its own fractal rule; the compiled builder for the other encodings."""
    cfg_enc, portions = int(model.dims[fgrn.D_ENC]), int(model.dims[fgrn.D_PORTIONS])
    if cfg_enc == proteins.ENC_FRACTAL:
        return None
    return lambda q: [int(v) for v in proteins.bitmap(cfg_enc, np.asarray(q), portions)]


def _evolved(spec, n: int, rng, evaluations: int = 500) -> np.ndarray:
    """Genomes from a short ALPS run (livelier than random ones), half the fittest seen, half any."""
    spec = spec.model_copy(update={"budget": spec.budget.model_copy(update={"evaluations": evaluations,
                                                                             "stop_at_success": False})})
    driver = RunDriver(spec, 0)
    seen, fit = [], []
    while (req := driver.request()) is not None:
        f = evaluate(driver.task, driver.model, req.genomes, req.starts, req.seeds).fitness
        seen.append(req.genomes)
        fit.append(f)
        driver.deliver(f)
    seen, fit = np.concatenate(seen), np.concatenate(fit)
    best = np.argsort(-fit, kind="stable")[: n // 2]
    rest = rng.choice(len(seen), n - len(best), replace=False)
    return np.concatenate([seen[best], seen[rest]])


def _twin(plant: dict, model_opts: dict, n: int, seed: int, cap: int | None = None, diverse: int | None = None):
    if cap is not None and plant["name"] in ("single-pole", "double-pole"):
        plant = {**plant, "success_steps": cap}   # short episodes for the evolution and the twin alike
    spec = _spec(plant, **model_opts)
    task, model = setup(spec)
    rng = np.random.default_rng(seed)
    k = n // 3 if diverse is None else diverse
    genomes = _diverse(model, rng, k) if k == n else np.concatenate([_evolved(spec, n - k, rng),
                                                                     _diverse(model, rng, k)])
    starts = task.starts(0, 0, np.arange(n))
    seeds = np.arange(n, dtype=np.int64) * 7919 + seed
    rt = ref.task_from_spec(spec.plant)
    if cap is not None:
        rt.max_steps = min(rt.max_steps, cap)
        task = type(task)(**{**task.__dict__, "max_steps": rt.max_steps})
    ev = evaluate(task, model, genomes, starts, seeds)
    for i in range(n):
        ctrl = ref.FGRN(genomes[i], model.dims, int(seeds[i]), _bitmap_fn(model))
        r = ref.rollout(rt, ctrl, start=starts[i].tolist(), obs_rows=task.obs_spec.tolist())
        yield ev.fitness[i], ev.steps[i], r


def _diverse(model, rng, n: int) -> np.ndarray:
    """Random genomes made livelier: a few generations of variation (other gene counts, multi-typed genes),
    affinity thresholds shrunk towards the typical dP so that activation is often uncertain, and some
    regulatory genes also behavioural (several outputs for the pi series)."""
    genomes = model.random(rng, n)
    for _ in range(3):
        genomes = model.offspring(rng, genomes, np.arange(n), rng.permutation(n))
    f = int(model.dims[fgrn.D_F])
    for g in genomes:
        for k in range(int(g[0])):
            rec = 1 + k * f
            g[rec + fgrn.R_AT] = np.round(g[rec + fgrn.R_AT] * rng.uniform(0.0, 0.6))
            if int(g[rec]) & fgrn.T_REGULATORY and rng.random() < 0.5:
                g[rec] = float(int(g[rec]) | fgrn.T_BEHAVIOURAL)
    return genomes


@pytest.mark.parametrize("plant,opts", [
    ({"name": "single-pole"}, {}),
    ({"name": "single-pole"}, {"input_range": "symmetric", "behavioural_ct_check": True}),
    ({"name": "single-pole", "velocities": False}, {"input_range": "double"}),
    ({"name": "double-pole"}, {"input_range": "symmetric", "encoding": "landscape"}),
    ({"name": "acrobot", "max_steps": 300}, {"input_range": "symmetric", "encoding": "mondrian",
                                             "mondrian_portions": 2}),
    ({"name": "pattern", "pattern": 1}, {"behavioural_ct_check": True}),
    ({"name": "pattern", "pattern": 2}, {"encoding": "mondrian", "merge_order": "environment-first"}),
    ({"name": "pattern", "pattern": 2}, {"encoding": "landscape", "lone_protein": "ppsn2012",
                                         "input_range": "symmetric", "behavioural_ct_check": True}),
    ({"name": "single-pole", "velocities": False}, {"lone_protein": "ppsn2012"}),
    ({"name": "single-pole"}, {"encoding": "landscape", "merge_order": "environment-first"}),
    ({"name": "pi", "mode": "binary"}, {"behavioural_ct_check": True}),
])
def test_compiled_rollout_equals_plain_python_twin(plant, opts):
    for f, steps, r in _twin(plant, opts, 12, 3, cap=400):
        assert f == r.fitness and steps == r.steps


def test_pi_series_double_double_matches_exact_fractions():
    spec = {"name": "pi", "mode": "series"}
    nontrivial = 0
    for f, _, r in _twin(spec, {"regulatory_genes": 6}, 40, 5, diverse=40):
        assert f == pytest.approx(r.fitness, rel=1e-24, abs=1e-30)
        nontrivial += f != -math.pi
    assert nontrivial >= 5


@pytest.mark.parametrize("plant", [{"name": "single-pole"}, {"name": "double-pole"},
                                   {"name": "pattern", "pattern": 3}, {"name": "mountain-car"}])
def test_imro_landscape_rollout_equals_plain_python_twin(plant):
    """§7.1: the merge over 224 positions and the 8 portion means, against the twin on a wide IMRO."""
    if plant["name"] in ("single-pole", "double-pole"):
        plant = {**plant, "success_steps": 1000}
    spec = parse_spec({"plant": plant, "model": {"name": "imro", "protein": "landscape"}})
    task, model = setup(spec)
    rng = np.random.default_rng(11)
    genomes = _evolved(spec, 10, rng, 300)
    cap = 1000
    rt = ref.task_from_spec(spec.plant)
    rt.max_steps = min(rt.max_steps, cap)
    task = type(task)(**{**task.__dict__, "max_steps": rt.max_steps})
    starts = task.starts(0, 0, np.arange(len(genomes)))
    ev = evaluate(task, model, genomes, starts)
    build = lambda q: [int(v) for v in proteins.bitmap("landscape", np.asarray(q), 1, 224)]  # noqa: E731
    varied = set()
    for i, g in enumerate(genomes):
        r = ref.rollout(rt, ref.IMROLandscape(g, model.dims, build), start=starts[i].tolist(),
                        obs_rows=task.obs_spec.tolist())
        assert ev.fitness[i] == r.fitness and ev.steps[i] == r.steps
        varied.add(r.fitness)
    assert len(varied) > 1


@pytest.mark.parametrize("n_reg", [1, 2, 3])
def test_imro_landscape_winner_table_merge_is_bit_identical_to_comparing_levels(n_reg):
    """The table merge (n_reg <= 3) against the level-by-level merge, with many level ties forced in."""
    from models import imro_landscape as il
    spec = parse_spec({"plant": {"name": "double-pole"},
                       "model": {"name": "imro", "protein": "landscape", "regulatory_genes": n_reg}})
    _, model = setup(spec)
    rng = np.random.default_rng(n_reg)
    dims = model.dims
    n_in, n, width = int(dims[0]), int(dims[3]), int(dims[7])
    for genome in model.random(rng, 30):
        for i in range(n_in):  # input levels from {-1, 0, 1, 2}: ties among inputs and with regulatory levels
            genome[i * (n + 1): i * (n + 1) + n] = rng.integers(-1, 3, n)
        work = np.zeros(il._bound(genome, 0, dims) + 8)
        il._reset(genome, 0, dims, work, 0)
        t_cap = int(work[0])
        sum0 = il.HEADER + 2 * n_reg * t_cap
        cnt0, lv0 = sum0 + n_reg, sum0 + 2 * n_reg
        work[lv0: lv0 + n_reg * width] = rng.integers(-1, 3, n_reg * width)
        cell = int(work[1])
        for _ in range(8):
            work[sum0: sum0 + n_reg] = rng.normal(size=n_reg)
            work[cnt0: cnt0 + n_reg] = rng.integers(0, 3, n_reg)
            obs = rng.normal(size=n_in)
            il._merge_by_levels(genome, 0, dims, work, obs, 0, sum0, cnt0, lv0, cell)
            expected = work[cell: cell + n].copy()
            work[cell: cell + n] = np.nan
            il._merge_by_table(genome, 0, dims, work, obs, 0, sum0, cnt0, lv0, cell)
            assert work[cell: cell + n].tobytes() == expected.tobytes()


# ---- chemistry on hand-computed cases ----------------------------------------------------------------------
def test_activation_probability_eq_3_2():
    assert fgrn._probability(100.0, 100.0) == 0.5                        # dP = AT: a coin flip
    assert fgrn._probability(120.0, 100.0) == pytest.approx(0.5 + math.tanh(1.0) / 2)
    assert fgrn._probability(80.0, -100.0) == pytest.approx(0.5 - math.tanh(-1.0) / 2)  # AT < 0: dP + AT
    assert fgrn._probability(0.0, 5000.0) == 0.0 and fgrn._probability(9000.0, 5000.0) == 1.0  # saturated


def _block(length: int, n_env: int, n_reg: int, n_beh: int = 0):
    cyto, size = fgrn._sizes(n_env, n_reg, n_beh, length)
    return np.zeros(size), fgrn.B_HEAD + 3 * length, cyto


def test_merge_highest_wins_first_wins_ties_and_absent_proteins_take_no_part():
    """Regulatory proteins first in genome order, the environmental ones (merged among themselves) last; strict >
    (§3.1.4). Winner ids: regulatory r -> r, environmental e -> n_reg + e, none -> -1."""
    length = 4
    work, bs, cyto = _block(length, n_env=2, n_reg=2)
    base = fgrn.H
    env0, env1, reg0, reg1 = (base + k * bs for k in range(4))
    work[env0 + fgrn.B_CONC], work[env0 + fgrn.B_HEAD:env0 + fgrn.B_HEAD + 4] = 150.0, [0, 50, 90, 10]
    work[env1 + fgrn.B_CONC], work[env1 + fgrn.B_HEAD:env1 + fgrn.B_HEAD + 4] = -80.0, [0, 50, 95, 0]
    work[reg0 + fgrn.B_CONC], work[reg0 + fgrn.B_HEAD:reg0 + fgrn.B_HEAD + 4] = 20.0, [0, 50, 10, 0]
    work[reg1 + fgrn.B_CONC], work[reg1 + fgrn.B_HEAD:reg1 + fgrn.B_HEAD + 4] = 30.0, [0, 60, 95, 0]
    fgrn._tables(work, base, 2, 2, bs, length, cyto)

    def merged():
        fgrn._merge(work, base, 2, 2, bs, length, cyto)
        return list(work[cyto:cyto + 4]), list(work[cyto + 4:cyto + 8])

    # pixel 0 black everywhere; 1: reg1 (60) wins; 2: reg1 ties env1 at 95 and comes first; 3: env0
    assert merged() == ([0, 60, 95, 10], [-1, 1, 1, 2])
    work[reg1 + fgrn.B_CONC] = 0.0          # absent: pixel 1 goes to reg0 (ties env0 at 50), 2 to env1
    assert merged() == ([0, 50, 95, 10], [-1, 0, 3, 2])
    work[env1 + fgrn.B_CONC] = 0.0          # an input of exactly 0: its protein is absent too (the slow path)
    assert merged() == ([0, 50, 90, 10], [-1, 0, 2, 2])


def test_environment_first_merge_gives_ties_to_the_environmental_protein():
    """Alg. 3.2's order (the masked environmental protein, then the regulatory ones): a regulatory protein must
    beat the environmental value strictly; among regulatory proteins the first still wins ties."""
    length = 4
    work, bs, cyto = _block(length, n_env=1, n_reg=2)
    base = fgrn.H
    env0, reg0, reg1 = (base + k * bs for k in range(3))
    work[env0 + fgrn.B_CONC], work[env0 + fgrn.B_HEAD:env0 + fgrn.B_HEAD + 4] = 200.0, [0, 50, 90, 10]
    work[reg0 + fgrn.B_CONC], work[reg0 + fgrn.B_HEAD:reg0 + fgrn.B_HEAD + 4] = 20.0, [0, 50, 95, 10]
    work[reg1 + fgrn.B_CONC], work[reg1 + fgrn.B_HEAD:reg1 + fgrn.B_HEAD + 4] = 30.0, [0, 60, 95, 0]
    fgrn._tables(work, base, 1, 2, bs, length, cyto)
    for env_first, winners in ((False, [-1, 1, 0, 0]), (True, [-1, 1, 0, 2])):
        fgrn._merge(work, base, 1, 2, bs, length, cyto, env_first)
        assert list(work[cyto:cyto + 4]) == [0, 60, 95, 10]
        assert list(work[cyto + 4:cyto + 8]) == winners


def test_compare_dp_and_mean_concentration_over_the_promoters_non_black_pixels():
    length = 4
    work, bs, cyto = _block(length, n_env=1, n_reg=1)
    base = fgrn.H
    env0, reg0 = base, base + bs
    work[env0 + fgrn.B_CONC], work[reg0 + fgrn.B_CONC] = 50.0, 10.0
    work[reg0 + fgrn.B_HEAD + 2 * length:reg0 + fgrn.B_HEAD + 3 * length] = [0, 100, 20, 127]
    fgrn._promoter_pixels(work, reg0, length, reg0 + fgrn.B_HEAD + 2 * length)
    work[cyto:cyto + 4] = [127, 90, 40, 0]
    work[cyto + 4:cyto + 8] = [0, 0, 1, -1]           # won by reg0, reg0, env0, nobody
    fgrn._match(work, base, 1, 1, 0, bs, length, cyto)
    n_prot = 2
    cnt = cyto + 4 * length + length * 1 + n_prot
    dp = work[cnt + 1 * n_prot]
    assert dp == 10 + 20 + 127                        # pixel 0 (black in the promoter) is ignored
    conc = cnt + 1 * n_prot + 1
    work[conc:conc + 2] = [10.0, 50.0]                # the step's concentrations: reg0, env0
    cbar = fgrn._mean_concentration(work, cnt, conc, n_prot, work[reg0 + fgrn.B_NPROM])
    assert cbar == pytest.approx((10.0 + 50.0 + 0.0) / 3)


def _one_gene_genome(model, records: list[list[float]]) -> np.ndarray:
    f = int(model.dims[fgrn.D_F])
    g = np.zeros(model.layout.size)
    g[0] = len(records)
    for k, r in enumerate(records):
        g[1 + k * f:1 + k * f + len(r)] = r
    return g


def test_regulatory_update_eq_3_3_and_decay_eq_3_1_through_a_rollout():
    """One environmental gene (saturated, no inputs) and one regulatory gene that always activates: the
    concentration follows c1 = cbar tanh((cbar - CT)/30)/2, then c <- min(max(0.8 c - 0.2 + r, 0), 200)."""
    spec = _spec({"name": "pattern", "pattern": 3}, encoding="landscape", regulatory_genes=0)
    task, model = setup(spec)
    land = [0, 224, 100, 100, 0, 0]       # a flat protein at 100 with no valley
    at_always = -20000.0                   # AT < 0 with dP + AT << 0: p = 1
    ct = 50.0
    g = _one_gene_genome(model, [[fgrn.T_ENVIRONMENTAL, 0, 0] + land + land,
                                 [fgrn.T_REGULATORY | fgrn.T_BEHAVIOURAL, at_always, ct] + land + land])
    work = np.zeros(fgrn._bound(g, 0, model.dims))
    out = np.zeros(64)
    fgrn._reset(g, 0, model.dims, work, 0, 1)
    conc_at = fgrn.H + 1 * (fgrn.B_HEAD + 3 * 225) + fgrn.B_CONC
    c = 0.0
    for step in range(6):
        fgrn._step(g, 0, model.dims, work, 0, np.zeros(1), 0, out, 0)
        # the cytoplasm is all 100: the environmental protein at 200 until the regulatory one (tie: it is
        # merged first) takes over with its own concentration
        cbar = 200.0 if c <= fgrn.ZERO_DELTA else c
        if step:
            c = max(0.0, 0.8 * c - 0.2)
            cbar = 200.0 if c <= fgrn.ZERO_DELTA else c
        c = min(max(c + cbar * math.tanh((cbar - ct) / 30.0) / 2.0, 0.0), 200.0)
        assert work[conc_at] == pytest.approx(c, rel=1e-12)
        assert out[0] == 1.0   # the behavioural copy of the gene activates (no CT check)


@pytest.mark.parametrize("lone,cbar", [("black-zero", 200.0 * 112 / 225), ("ppsn2012", 200.0)])
def test_a_lone_protein_black_pixels_carry_zero_or_keep_its_concentration(lone, cbar):
    """The environmental protein alone in the cytoplasm, black on 113 of 225 pixels, read by a flat promoter:
    c = 200 x 112/225 when black pixels carry 0, 200 when the lone protein is copied (ppsn2012)."""
    spec = _spec({"name": "pi", "mode": "series"}, encoding="landscape", regulatory_genes=0, lone_protein=lone)
    task, model = setup(spec)
    land, valley = [0, 224, 100, 100, 0, 0], [0, 224, 100, 100, 112, 113]   # valley: pixels 56 .. 168
    g = _one_gene_genome(model, [[fgrn.T_ENVIRONMENTAL, 0, 0] + valley + land,
                                 [fgrn.T_BEHAVIOURAL, -20000.0, 0.0] + land + land])
    work, out = np.zeros(fgrn._bound(g, 0, model.dims)), np.zeros(64)
    fgrn._reset(g, 0, model.dims, work, 0, 1)
    fgrn._step(g, 0, model.dims, work, 0, np.zeros(1), 0, out, 0)
    assert out[0] == pytest.approx(-cbar, rel=1e-12)     # o = sgn(AT) (c - CT), CT = 0


@pytest.mark.parametrize("lone,cbar", [("black-zero", 100.0 * 112 / 225), ("ppsn2012", 100.0)])
def test_the_merged_environmental_protein_alone_keeps_its_winners_concentrations_under_the_mask(lone, cbar):
    """Two environmental proteins (100 and 50 everywhere, at concentrations 100 and 200) and no regulatory one;
    the receptor masks pixels 56 .. 168. The code merges them (the first wins every pixel), masks the result and,
    as it is alone, copies it: its masked pixels keep concentration 100."""
    spec = _spec({"name": "single-pole"}, encoding="landscape", regulatory_genes=0, lone_protein=lone)
    task, model = setup(spec)
    flat100, flat50, valley = [0, 224, 100, 100, 0, 0], [0, 224, 50, 50, 0, 0], [0, 224, 100, 100, 112, 113]
    g = _one_gene_genome(model, [[fgrn.T_ENVIRONMENTAL, 0, 0] + flat100 + flat100,
                                 [fgrn.T_ENVIRONMENTAL, 0, 0] + flat50 + flat50,
                                 [fgrn.T_RECEPTOR, 0, 0] + flat100 + valley,
                                 [fgrn.T_BEHAVIOURAL, -20000.0, 0.0] + flat100 + flat100])
    work, out = np.zeros(fgrn._bound(g, 0, model.dims)), np.zeros(64)
    fgrn._reset(g, 0, model.dims, work, 0, 1)
    fgrn._step(g, 0, model.dims, work, 0, np.array([0.0, 1.0, 0.0, 0.0]), 0, out, 0)   # [0, 1] inputs: 100, 200
    beh = fgrn.H + 2 * (fgrn.B_HEAD + 3 * 225)
    assert out[0] == 1.0 and work[beh + fgrn.B_OUT] == pytest.approx(-cbar, rel=1e-12)


def test_behavioural_output_eq_3_4_and_the_ct_check():
    spec = _spec({"name": "pi", "mode": "series"}, encoding="landscape", regulatory_genes=0,
                 behavioural_ct_check=True)
    task, model = setup(spec)
    land = [0, 224, 100, 100, 0, 0]
    g = _one_gene_genome(model, [[fgrn.T_ENVIRONMENTAL, 0, 0] + land + land,
                                 [fgrn.T_BEHAVIOURAL, -20000.0, 150.0] + land + land,     # cbar 200 >= 150
                                 [fgrn.T_BEHAVIOURAL, 20000.0, 250.0] + land + land])     # p = 0: never active
    work, out = np.zeros(fgrn._bound(g, 0, model.dims)), np.zeros(64)
    fgrn._reset(g, 0, model.dims, work, 0, 1)
    fgrn._step(g, 0, model.dims, work, 0, np.zeros(1), 0, out, 0)
    assert out[0] == -1.0 * (200.0 - 150.0) * 1.0 and out[1] == 0.0   # sgn(AT) (cbar - CT) x, x = 1 (landscape)
    g2 = g.copy()
    g2[1 + 2 * int(model.dims[fgrn.D_F]) + fgrn.R_AT] = -20000.0     # now active but cbar = 200 < CT = 250
    fgrn._reset(g2, 0, model.dims, work, 0, 1)
    fgrn._step(g2, 0, model.dims, work, 0, np.zeros(1), 0, out, 0)
    assert out[1] == 0.0


# ---- determinism and seeding -------------------------------------------------------------------------------
def test_stochastic_activation_same_seed_same_rollout_other_seed_other_rollout():
    spec = _spec({"name": "single-pole", "success_steps": 2000}, input_range="symmetric", behavioural_ct_check=True)
    task, model = setup(spec)
    g = _diverse(model, np.random.default_rng(4), 20)
    starts = task.starts(0, 0, np.arange(20))
    a = evaluate(task, model, g, starts, np.full(20, 5))
    b = evaluate(task, model, g, starts, np.full(20, 5))
    c = evaluate(task, model, g, starts, np.full(20, 6))
    np.testing.assert_array_equal(a.fitness, b.fitness)
    assert (a.fitness != c.fitness).any()
    # traces too, step for step
    t1, *_ = trace(task, model, g[0], seed=9)
    t2, *_ = trace(task, model, g[0], seed=9)
    np.testing.assert_array_equal(t1, t2)


def test_a_fully_deterministic_genome_ignores_the_seed():
    """Every activation probability 0 or 1 (|dP - AT| >> C_s): the same rollout whatever the stream."""
    spec = _spec({"name": "single-pole", "success_steps": 2000}, input_range="symmetric", behavioural_ct_check=True)
    task, model = setup(spec)
    g = _diverse(model, np.random.default_rng(8), 30)
    f = int(model.dims[fgrn.D_F])
    for row in g:
        for k in range(int(row[0])):
            at = row[1 + k * f + fgrn.R_AT]
            row[1 + k * f + fgrn.R_AT] = 1e6 if at >= 0 else -1e6
    starts = task.starts(0, 0, np.arange(30))
    fits = [evaluate(task, model, g, starts, np.full(30, s)).fitness for s in (0, 1, 12345)]
    np.testing.assert_array_equal(fits[0], fits[1])
    np.testing.assert_array_equal(fits[0], fits[2])


def test_evaluation_seeds_are_a_pure_function_of_seed_run_and_index():
    from plants.registry import evaluation_seeds
    a = evaluation_seeds(3, 1, np.arange(5))
    np.testing.assert_array_equal(a, evaluation_seeds(3, 1, np.arange(5)))
    assert len(set(a.tolist())) == 5 and (a >= 0).all()
    assert (a != evaluation_seeds(3, 2, np.arange(5))).all() and (a != evaluation_seeds(4, 1, np.arange(5))).all()


# ---- variation operators (§3.1.1, Table 3.1) ---------------------------------------------------------------
def test_initial_genome_composition_and_ranges():
    spec = _spec({"name": "double-pole"}, input_range="symmetric")
    task, model = setup(spec)
    g = model.random(np.random.default_rng(0), 200)
    f = int(model.dims[fgrn.D_F])
    assert (g[:, 0] == 6 + 1 + 4 + 1).all()                    # E x 6, C, R x 4, B (Fig. 3.2)
    recs = g[:, 1:1 + 12 * f].reshape(200, 12, f)
    types = recs[:, :, fgrn.R_TYPE]
    assert (types == [8] * 6 + [4] + [2] * 4 + [1]).all()
    at, ct = recs[:, :, fgrn.R_AT], recs[:, :, fgrn.R_CT]
    assert (np.abs(at) <= 10_000).all() and (at == np.round(at)).all() and np.abs(at).max() > 9000
    assert ct.min() < -150 and ct.max() > 150 and (np.abs(ct) <= 200).all()   # [-200, 200] (Table 4.7)
    seeds = {tuple(r) for r in recs[:, :, 3:6].reshape(-1, 3)}
    assert seeds == {tuple(s) for s in proteins.FRACTAL_SEEDS}   # every protein one of the ten (§3.1.3)
    unit = setup(_spec({"name": "double-pole"}))[1].random(np.random.default_rng(0), 50)
    assert unit[:, 1:].reshape(50, -1, f)[:, :12, fgrn.R_CT].min() >= 0.0   # [0, 200] with unit inputs


@pytest.mark.parametrize("ct_init_range, input_range, low, high", [
    ("table-4.7", "double", 0, 200), ("input-range", "double", 0, 400), ("input-range", "unit", 0, 200),
    ("input-range", "symmetric", -200, 200)])
def test_the_ct_initialisation_range(ct_init_range, input_range, low, high):
    model = setup(_spec({"name": "double-pole"}, input_range=input_range, ct_init_range=ct_init_range))[1]
    g = model.random(np.random.default_rng(1), 100)
    f = int(model.dims[fgrn.D_F])
    ct = g[:, 1:1 + 12 * f].reshape(100, 12, f)[:, :, fgrn.R_CT]
    assert ct.min() >= low and ct.max() <= high
    assert ct.min() < low + 0.05 * (high - low) and ct.max() > high - 0.05 * (high - low)


def test_crossover_takes_each_field_from_a_parent_and_a_parents_length():
    spec = _spec({"name": "single-pole"})
    task, model = setup(spec)
    gen = model.genetics
    rng = np.random.default_rng(2)
    a, b = model.random(rng, 2)
    b = gen.mutate_one(rng, b, 0.0)
    long_b = gen._pack(np.concatenate([gen._genes(b), gen._genes(b)[:3]]))
    lengths = set()
    for _ in range(200):
        c = gen.crossover_one(rng, a, long_b)
        n = int(c[0])
        lengths.add(n)
        ga, gb, gc = gen._genes(a), gen._genes(long_b), gen._genes(c)
        common = min(len(ga), len(gb))
        assert ((gc[:common] == ga[:common]) | (gc[:common] == gb[:common])).all()
        assert (gc[common:] == gb[common:n]).all()
    assert lengths == {int(a[0]), int(long_b[0])}


def test_mutation_ranges_duplication_deletion_and_the_gene_cap():
    rng = np.random.default_rng(5)
    fixed = setup(_spec({"name": "single-pole"}, mutation_scheme="per-field", genome_mutations=False))[1]
    g = fixed.random(rng, 1)[0]
    f = int(fixed.dims[fgrn.D_F])
    n = int(g[0])
    d_at, d_ct, d_xyz, types = [], [], [], set()
    for _ in range(400):
        m = fixed.genetics.mutate_one(rng, g, 0.5)
        assert int(m[0]) == n
        d = (m - g)[1:1 + n * f].reshape(n, f)
        d_at += list(d[:, fgrn.R_AT])
        d_ct += list(d[:, fgrn.R_CT])
        d_xyz += list(d[:, 3:].ravel())
        types |= {int(v) for v in np.abs(d[:, fgrn.R_TYPE])}
    assert types == {0, 1, 2, 4, 8}                                                    # one bit flipped
    spec = _spec({"name": "single-pole"}, max_genes=12, mutation_scheme="per-field")
    task, model = setup(spec)
    gen = model.genetics
    counts = {int(gen.mutate_one(rng, g, 0.5)[0]) for _ in range(200)}
    assert counts == {n - 1, n, n + 1}
    assert max(abs(x) for x in d_at) <= 5000 and max(abs(x) for x in d_at) > 4000     # Table 3.1
    assert max(abs(x) for x in d_ct) <= 100 and max(abs(x) for x in d_ct) > 90
    assert max(abs(x) for x in d_xyz) <= 0.5 + 1e-12                                   # §3.1.3
    full = gen._pack(np.concatenate([gen._genes(g)] * 2)[:12])
    assert all(int(gen.mutate_one(rng, full, 1.0)[0]) <= 12 for _ in range(50))      # no growth past the cap


@pytest.mark.parametrize("plant,opts", [
    ({"name": "single-pole"}, {"input_range": "symmetric"}),
    ({"name": "pattern", "pattern": 2}, {"encoding": "landscape"}),
    ({"name": "acrobot", "max_steps": 200}, {"encoding": "mondrian", "mondrian_portions": 2}),
    ({"name": "single-pole"}, {"encoding": "mondrian", "merge_order": "environment-first"}),
])
def test_incremental_merge_equals_the_full_merge_after_every_step(plant, opts):
    """When only regulatory proteins come and go, the step updates the cytoplasm, dP and the won-pixel counts
    incrementally; a twin controller forced to merge and compare in full every step (its presence cache
    cleared before each step) must hold exactly the same cache and give the same outputs."""
    spec = _spec(plant, **opts)
    task, model = setup(spec)
    rng = np.random.default_rng(5)
    genomes = _diverse(model, rng, 24)
    dims = model.dims
    incremental = 0
    for gi, g in enumerate(genomes):
        size = fgrn._bound(g, 0, dims)
        work, full = np.zeros(size), np.zeros(size)
        out, out_full = np.zeros(64), np.zeros(64)
        fgrn._reset(g, 0, dims, work, 0, 1000 + gi)
        fgrn._reset(g, 0, dims, full, 0, 1000 + gi)
        n_env, n_reg, n_beh = int(work[0]), int(work[1]), int(work[2])
        length = int(work[7])
        cyto = fgrn._sizes(n_env, n_reg, n_beh, length)[0]
        n_prot = n_reg + n_env
        flags, _, _, end, *_ = fgrn._cache(n_env, n_reg, n_beh, length, cyto)  # the counts and dP: flags .. end
        for t in range(150):
            obs = rng.uniform(-1.0, 1.0, size=max(1, task.n_inputs))
            before = work[flags:flags + n_prot].copy()
            full[flags:flags + n_prot] = -1.0               # no cache: a full merge and compare
            fgrn._step(g, 0, dims, work, 0, obs, 0, out, 0)
            fgrn._step(g, 0, dims, full, 0, obs, 0, out_full, 0)
            after = work[flags:flags + n_prot]
            if (before.min() >= 0 and (before[:n_reg] != after[:n_reg]).any()
                    and (before[n_reg:] == after[n_reg:]).all()):
                incremental += 1
            assert np.array_equal(work[cyto:cyto + 2 * length], full[cyto:cyto + 2 * length]), (gi, t)
            assert np.array_equal(work[flags + n_prot:end], full[flags + n_prot:end]), (gi, t)
            assert np.array_equal(out, out_full), (gi, t)
    assert incremental > 100    # the incremental path really ran


@pytest.mark.parametrize("opts", [{}, {"encoding": "landscape"}, {"encoding": "mondrian", "mondrian_portions": 4}])
def test_the_batch_protein_table_holds_each_distinct_definition_once(opts):
    """rollout_batch builds each distinct protein definition of a batch once (children share their parents'):
    every slot's row is the bitmap of its own definition, and there are as many rows as distinct definitions."""
    spec = _spec({"name": "pattern", "pattern": 3}, **opts)
    _, model = setup(spec)
    rng = np.random.default_rng(11)
    parents = _diverse(model, rng, 8)
    genomes = np.concatenate([parents, model.offspring(rng, parents, np.arange(8), np.arange(8)[::-1]), parents[:3]])
    dims = model.dims
    f, p, length, mx = (int(dims[k]) for k in (fgrn.D_F, fgrn.D_P, fgrn.D_LEN, fgrn.D_MAX))
    table, slots = fgrn.protein_table(genomes.reshape(-1), len(genomes), genomes.shape[1], dims)
    seen = set()
    for i, g in enumerate(genomes):
        for r in range(min(int(g[0]), mx)):
            for w in range(2):
                d = g[1 + r * f + fgrn.R_PROM + w * p: 1 + r * f + fgrn.R_PROM + (w + 1) * p]
                seen.add(d.tobytes())
                row = slots[(i * mx + r) * 2 + w]
                expect = proteins.bitmap(int(dims[fgrn.D_ENC]), d, int(dims[fgrn.D_PORTIONS]), length)
                assert np.array_equal(table[row * length:(row + 1) * length], expect), (i, r, w)
    assert len(table) == len(seen) * length < sum(min(int(g[0]), mx) for g in genomes) * 2 * length
