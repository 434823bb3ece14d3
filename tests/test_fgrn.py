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
        genomes = model.offspring(rng, genomes, genomes[rng.permutation(n)])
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
    ({"name": "pi", "mode": "binary"}, {"behavioural_ct_check": True}),
])
def test_compiled_rollout_equals_plain_python_twin(plant, opts):
    for f, steps, r in _twin(plant, opts, 12, 3, cap=400):
        assert f == r.fitness and steps == r.steps


def test_pi_series_double_double_matches_exact_fractions():
    spec = {"name": "pi", "mode": "series"}
    errors = []
    nontrivial = 0
    for f, _, r in _twin(spec, {"regulatory_genes": 6}, 40, 5, diverse=40):
        assert f == pytest.approx(r.fitness, rel=1e-24, abs=1e-30)
        nontrivial += f != -math.pi
    assert nontrivial >= 5


@pytest.mark.parametrize("plant", [{"name": "single-pole"}, {"name": "double-pole"},
                                   {"name": "pattern", "pattern": 3}, {"name": "mountain-car"}])
def test_imro_landscape_rollout_equals_plain_python_twin(plant):
    """§7.1: the merge over 224 positions and the 8 portion means, against the twin on a wide IMRO."""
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
