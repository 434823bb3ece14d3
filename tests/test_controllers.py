"""The compiled controllers and rollout loop (models/imro.py, models/rnn.py, workers/rollout.py) against the
plain-Python reference (tests/reference.py), plus hand-computed IMRO and RNN cases.

Cross-check: random genomes from models.registry.build_model on tasks from plants.registry.build_task; the
compiled trajectory (workers.evaluate.trace) and the reference rollout take the same actions at every step
and end with the same fitness, steps and status. Discrete actions (bang-bang, bang-zero-bang) must be equal;
real-valued forces may differ in the last bits (the two implementations sum in different orders) and are
compared to 1e-12. States and observations agree to 1e-9 relative.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import reference as ref

from models import imro, rnn
from models.imro import AGEING_PPSN2012, BOOLEAN_ACTIVE, BOOLEAN_GAMMA, IMROConfig
from models.registry import MODEL_IMRO, MODEL_RNN, build_model
from models.rnn import RNNConfig
from plants import kinds
from plants.registry import build_task
from protocol.spec import parse_spec
from workers.evaluate import evaluate, trace
from workers.rollout import rollout_batch

PLANTS = {
    "spb": {"name": "single-pole"},
    "spb-0.5-nv-real-unit": {"name": "single-pole", "pole_length": 0.5, "velocities": False, "output": "real",
                             "input_range": "unit"},
    "spb-2.0-random": {"name": "single-pole", "pole_length": 2.0, "start": "random"},
    "dpb": {"name": "double-pole"},
    "dpb-nv-real": {"name": "double-pole", "velocities": False, "output": "real"},
    "acrobot": {"name": "acrobot"},
    # beyond the thesis: Gruau's damping fitness; the handstand (a wide, short one: random genomes complete it)
    "dpb-nv-real-damping": {"name": "double-pole", "velocities": False, "output": "real", "fitness": "damping"},
    "spb-damping": {"name": "single-pole", "fitness": "damping"},
    "acrobot-handstand": {"name": "acrobot", "task": "handstand"},
    "acrobot-handstand-wide": {"name": "acrobot", "task": "handstand", "handstand_tolerance": 1.2,
                               "handstand_steps": 5, "torque": 2.0},
    "mountain-car": {"name": "mountain-car"},
    "pattern-1": {"name": "pattern", "pattern": 1},
    "pattern-2": {"name": "pattern", "pattern": 2},
    "pattern-3": {"name": "pattern", "pattern": 3},
}
MODELS = {"imro": {"name": "imro"}, "rnn": {"name": "rnn"},
          "imro-ppsn2012": {"name": "imro", "protein_ageing": "ppsn2012", "boolean_output": "active"}}
# §8.2's several iterations per control step: the last outputs, or their mean (boolean, real and argmax plants)
ITERATION_MODELS = {"imro-2-iterations-last": {"name": "imro", "iterations": 2},
                    "imro-3-iterations-mean": {"name": "imro", "iterations": 3, "iteration_output": "mean"},
                    # with the early stop on an evolved threshold
                    "imro-3-iterations-stop": {"name": "imro", "iterations": 3, "iteration_stop": True},
                    "imro-4-iterations-mean-stop": {"name": "imro", "iterations": 4, "iteration_output": "mean",
                                                    "iteration_stop": True}}
ITERATION_PLANTS = ["spb", "dpb-nv-real", "acrobot", "pattern-3"]
# §8.2: sigma-pi promoters (alone, with two iterations) and the receptor (alone, with sigma-pi), same plants
EXTENSION_MODELS = {"imro-sigma-pi": {"name": "imro", "promoter": "sigma-pi"},
                   "imro-sigma-pi-2-iterations": {"name": "imro", "promoter": "sigma-pi", "iterations": 2},
                   "imro-receptor": {"name": "imro", "receptor": True},
                   "imro-receptor-sigma-pi": {"name": "imro", "receptor": True, "promoter": "sigma-pi"}}

# Step caps for the cross-check (the reference runs ~30-60 us per step): pole genomes that balance this long
# end as timeouts, which covers that status too.
CAPS = {"spb": 1500, "spb-0.5-nv-real-unit": 1500, "spb-2.0-random": 1500, "dpb": 1500, "dpb-nv-real": 1500,
        "acrobot": 4000, "mountain-car": 1000, "dpb-nv-real-damping": 1500, "spb-damping": 1500,
        "acrobot-handstand": 4000, "acrobot-handstand-wide": 4000}
POOL = 300          # random genomes screened with the compiled code
PER_STATUS = 2      # cross-checked per status seen in the pool
# The pools are drawn from fixed seeds, so the statuses they reach are a fixed fact of this code. A harmless
# change to how random genomes are drawn re-draws them; measured over 3,000 random genomes per case, a cart-pole
# genome fails in over 99.5 % of starts, an acrobot one reaches the goal within 4,000 steps in 2.8-4.3 % (IMRO,
# RNN) and a mountain-car one within 1,000 steps in 30-36 %. So a re-drawn pool of 300 misses a required status
# with probability about 2e-4 per acrobot case: the test fails about 4 in 10,000 such harmless changes.



def _seeds(starts) -> np.ndarray:
    """Evaluation random-stream seeds (only stochastic models use them)."""
    return np.zeros(len(starts), dtype=np.int64)

def setup(plant_key: str, model_key: str):
    models = {**MODELS, **ITERATION_MODELS, **EXTENSION_MODELS}
    spec = parse_spec({"plant": PLANTS[plant_key], "model": models[model_key]})
    task = build_task(spec.plant)
    model = build_model(spec.model, task.n_inputs, task.n_outputs, task.real_outputs)
    return spec, task, model


def pick_genomes(task, model, seed: int, cap: int, receptor_bits: bool = False):
    """Screen POOL random genomes with the compiled batch rollout; keep the longest PER_STATUS of each status.
    With ``receptor_bits`` the receptor mask (which starts clear) gets random bits too."""
    rng = np.random.default_rng(seed)
    genomes = model.random(rng, POOL)
    if receptor_bits:
        cols = [i for i, name in enumerate(model.layout.names) if name.startswith("receptor.R")]
        genomes[:, cols] = rng.integers(0, 2, size=(POOL, len(cols)))
    starts = task.starts(seed, 0, np.arange(POOL))
    fitness, steps, status = rollout_batch(model.kind, genomes, model.dims, task.plant, task.params,
                                           task.obs_spec, task.action_mode, starts, cap, task.target, _seeds(starts))
    chosen = []
    for st in np.unique(status):
        idx = np.nonzero(status == st)[0]
        chosen += list(idx[np.lexsort((-fitness[idx], -steps[idx]))][:PER_STATUS])   # longest, then fittest
    return [(genomes[i], starts[i], fitness[i], steps[i], status[i]) for i in chosen]


def check_against_reference(spec, task, model, genome, start, cap):
    rows, fitness, steps, status = trace(task, model, genome, start, cap)
    rt = ref.task_from_spec(spec.plant)
    ctrl = ref.controller("imro" if model.kind == MODEL_IMRO else "rnn", genome.tolist(), model.dims.tolist())
    r = ref.rollout(rt, ctrl, start=start.tolist(), max_steps=cap, obs_rows=task.obs_spec.tolist())
    assert (steps, status) == (r.steps, r.status)
    if rt.damping or rt.handstand is not None:     # a function of the states, which agree to 1e-9
        assert fitness == pytest.approx(r.fitness, rel=1e-9, abs=1e-12)
    else:
        assert fitness == r.fitness
    assert rows.shape[0] == len(r.rows)
    dim = task.fixed_start.shape[0]
    phys = len(r.rows[0][0]) if r.rows else dim   # the plant's own state entries (the task's may carry more)
    n_obs = task.obs_spec.shape[0]
    actions = rows[:, dim + n_obs]
    if task.action_mode == kinds.ACTION_REAL:
        np.testing.assert_allclose(actions, r.actions, rtol=1e-12, atol=1e-12)
    else:
        np.testing.assert_array_equal(actions, r.actions)
    np.testing.assert_array_equal(rows[:, dim + n_obs + 1], [row[3] for row in r.rows])    # rewards
    np.testing.assert_allclose(rows[:, :phys], [row[0] for row in r.rows], rtol=1e-9, atol=1e-13)
    if n_obs:
        np.testing.assert_allclose(rows[:, dim:dim + n_obs], [row[1] for row in r.rows], rtol=1e-9, atol=1e-13)
    return status


@pytest.mark.parametrize("model_key", list(MODELS))
@pytest.mark.parametrize("plant_key", list(PLANTS))
def test_random_genomes_compiled_rollout_equals_reference(plant_key, model_key):
    cross_check_random_genomes(plant_key, model_key)


@pytest.mark.parametrize("model_key", list(ITERATION_MODELS))
@pytest.mark.parametrize("plant_key", ITERATION_PLANTS)
def test_imro_iterations_per_step_equal_reference(plant_key, model_key):
    cross_check_random_genomes(plant_key, model_key)


@pytest.mark.parametrize("model_key", list(EXTENSION_MODELS))
@pytest.mark.parametrize("plant_key", ITERATION_PLANTS)
def test_imro_sigma_pi_promoters_and_receptor_equal_reference(plant_key, model_key):
    cross_check_random_genomes(plant_key, model_key, receptor_bits="receptor" in model_key)


def test_receptor_keeps_input_proteins_out_of_reserved_positions():
    """N = 3, input i at position i (beta 1); the output gene reads position 1 only. Reserving position 1 leaves
    it empty (S_1 = 0), so the same genome's output changes from a(0.7) to a(0)."""
    cfg = IMROConfig(n_inputs=2, n_outputs=1, n_regulatory=0, state_size=3, output_mode=imro.OUTPUT_REAL,
                     receptor=True)
    layout = cfg.layout()
    names = {n: i for i, n in enumerate(layout.names)}
    g = np.zeros(layout.size)
    assert (layout.random(np.random.default_rng(0), 50)[:, [names[f"receptor.R[{j}]"] for j in range(3)]] == 0).all()
    for i in range(2):
        g[names[f"in{i}.L[{i}]"]] = 128.0
        g[names[f"in{i}.beta"]] = 1.0
    g[names["out0.M[1]"]] = 1.0
    g[names["out0.W[1]"]] = 1.0
    g[names["out0.alpha"]] = 1.0
    dims = cfg.dims()
    outputs = []
    for reserved in (0.0, 1.0):
        g[names["receptor.R[1]"]] = reserved
        work = np.zeros(imro.work_size(g, dims))
        imro.reset(g, dims, work)
        out = np.zeros(1)
        imro.step(g, dims, work, np.array([0.2, 0.7]), out)
        outputs.append(out[0])
        assert work[-3:].tolist() == ([0.2, 0.7, 0.0] if reserved == 0.0 else [0.2, 0.0, 0.0])
    assert outputs == [(math.tanh(0.7) + 1.0) / 2.0, 0.5]


def test_sigma_pi_hand_built_products():
    """One output gene on N = 3 with no linear terms and only the pair (0, 2) masked in: m = V_02 S_0 S_2. The
    input protein values beta x land at positions 0 and 2 (input i's level L_max at position i)."""
    cfg = IMROConfig(n_inputs=3, n_outputs=1, n_regulatory=0, state_size=3, output_mode=imro.OUTPUT_REAL,
                     sigma_pi=True)
    layout = cfg.layout()
    g = np.zeros(layout.size)
    names = {n: i for i, n in enumerate(layout.names)}
    for i in range(3):
        g[names[f"in{i}.L[{i}]"]] = 128.0
        g[names[f"in{i}.beta"]] = 1.0
    g[names["out0.P[1]"]] = 1.0            # pairs in order (0, 1), (0, 2), (1, 2)
    g[names["out0.V[1]"]] = 0.5
    g[names["out0.alpha"]] = 1.0
    dims = cfg.dims()
    work = np.zeros(imro.work_size(g, dims))
    imro.reset(g, dims, work)
    out = np.zeros(1)
    imro.step(g, dims, work, np.array([0.6, -5.0, 0.8]), out)
    # theta = 0, gamma = 0: a = (tanh(alpha m) + 1) / 2 and the real output is a
    assert out[0] == (math.tanh(0.5 * 0.6 * 0.8) + 1.0) / 2.0
    assert work[-3:].tolist() == [0.6, -5.0, 0.8]


def test_more_iterations_change_the_controller():
    """Iterating is not a no-op: on the same genomes and starts, 1, 2 and 3 iterations per step give different
    step counts on the single pole (a regression of the iteration loop to one pass would make them equal)."""
    steps = []
    for model_key in ("imro", "imro-2-iterations-last", "imro-3-iterations-mean"):
        _, task, model = setup("spb", model_key)
        genomes = model.random(np.random.default_rng(3), 200)
        starts = task.starts(3, 0, np.arange(200))
        steps.append(rollout_batch(model.kind, genomes, model.dims, task.plant, task.params, task.obs_spec,
                                   task.action_mode, starts, 1500, task.target, _seeds(starts))[1])
    assert not np.array_equal(steps[0], steps[1]) and not np.array_equal(steps[1], steps[2])


def test_iteration_stop_at_eta_one_is_the_full_count_and_below_it_stops_early():
    """§8.2's early stop: eta = 1 never stops (no output value exceeds 1), so those genomes, without their last
    value, behave as with iteration_stop off; eta = 0 stops whenever output 0 is positive, which changes the
    rollouts; and the stop is counted: a mean over the iterations run, not over k."""
    rng = np.random.default_rng(5)
    results = {}
    for eta in (1.0, 0.0):
        for key in ("imro-4-iterations-mean-stop", "imro-3-iterations-stop"):
            _, task, model = setup("dpb-nv-real", key)
            genomes = model.random(np.random.default_rng(8), 200)
            genomes[:, -1] = eta
            plain = {**ITERATION_MODELS[key], "iteration_stop": False}
            spec = parse_spec({"plant": PLANTS["dpb-nv-real"], "model": plain})
            off = build_model(spec.model, task.n_inputs, task.n_outputs, task.real_outputs)
            starts = task.starts(3, 0, np.arange(200))
            run = [rollout_batch(m.kind, g, m.dims, task.plant, task.params, task.obs_spec, task.action_mode,
                                 starts, 1500, task.target, _seeds(starts))
                   for m, g in ((model, genomes), (off, genomes[:, :-1]))]
            results[eta, key] = (run[0][0], run[1][0])
    for key in ("imro-4-iterations-mean-stop", "imro-3-iterations-stop"):
        stop, full = results[1.0, key]
        np.testing.assert_array_equal(stop, full)
        stop, full = results[0.0, key]
        assert not np.array_equal(stop, full)
    # the passes run: up to the first whose output 0 exceeds eta = 0, at most four; the mean is over them
    _, task, model = setup("dpb-nv-real", "imro-4-iterations-mean-stop")
    seen = set()
    for genome in model.random(rng, 40):
        genome[-1] = 0.0
        ctrl = ref.controller("imro", genome.tolist(), model.dims.tolist())
        ctrl.reset()
        inner, passes = ctrl._iterate, []
        ctrl._iterate = lambda x: passes.append(1) or inner(x)
        out = ctrl.step([0.3, -0.2, 0.1])
        alone = ref.controller("imro", genome.tolist(), model.dims.tolist())
        alone.reset()
        expected = []                      # passes one by one until output 0 exceeds eta = 0, at most four
        while len(expected) < 4 and not (expected and expected[-1][0] > 0.0):
            expected.append(alone._iterate([0.3, -0.2, 0.1]))
        assert len(passes) == len(expected)
        sums = [sum(p[k] for p in expected[1:]) for k in range(len(out))]
        assert out == pytest.approx([(expected[0][k] + sums[k]) / len(expected) for k in range(len(out))])
        seen.add(len(expected))
    assert {1, 4} <= seen                  # stopped at once, and never


def cross_check_random_genomes(plant_key: str, model_key: str, receptor_bits: bool = False) -> None:
    spec, task, model = setup(plant_key, model_key)
    cap = CAPS.get(plant_key, task.max_steps)
    picked = pick_genomes(task, model, seed=11 + len(plant_key), cap=cap, receptor_bits=receptor_bits)
    assert picked
    seen = set()
    for genome, start, _fitness, _steps, status in picked:
        st = check_against_reference(spec, task, model, genome, start, cap)
        assert st == status                      # the batch rollout agrees with the traced one
        seen.add(int(st))
    # the screening found the interesting outcomes, so the cross-check covered them
    if task.plant == kinds.PLANT_CARTPOLE:
        assert kinds.STATUS_FAILED in seen
    elif plant_key == "acrobot-handstand":       # no random genome holds the real handstand
        assert seen == {kinds.STATUS_TIMEOUT}
    elif task.plant in (kinds.PLANT_ACROBOT, kinds.PLANT_MOUNTAIN_CAR):
        assert seen == {kinds.STATUS_TIMEOUT, kinds.STATUS_GOAL}


@pytest.mark.parametrize("model_key", list(MODELS))
@pytest.mark.parametrize("plant_key", ["mountain-car", "pattern-3", "spb-2.0-random"])
def test_evaluate_batch_equals_reference_fitness(plant_key, model_key):
    """workers.evaluate.evaluate with the task's own budget against the reference, genome by genome."""
    spec, task, model = setup(plant_key, model_key)
    rng = np.random.default_rng(7)
    genomes = model.random(rng, 8)
    starts = task.starts(5, 2, np.arange(8))
    ev = evaluate(task, model, genomes, starts)
    rt = ref.task_from_spec(spec.plant)
    cap = min(task.max_steps, 1500)
    for i in range(8):
        ctrl = ref.controller("imro" if model.kind == MODEL_IMRO else "rnn", genomes[i], model.dims)
        r = ref.rollout(rt, ctrl, start=starts[i], max_steps=cap, obs_rows=task.obs_spec.tolist())
        if r.steps < cap or cap == task.max_steps:
            assert (ev.fitness[i], ev.steps[i], ev.status[i]) == (r.fitness, r.steps, r.status)
        else:
            assert ev.steps[i] >= cap
        assert ev.success[i] == task.solved(np.array([ev.fitness[i]]))[0]


# ---- activation and scalar output (§6.3.2, §6.3.4) -----------------------------------------------------------
TANH1 = 0.7615941559557649          # tanh(1)
V1 = (TANH1 + 1) / 2                # 0.8807970779778823 = v for alpha * m = 1


@pytest.mark.parametrize("m, alpha, theta, expected", [
    # theta >= 0: (max(v, theta) - theta) / (1 - theta)
    (0.5, 2.0, 0.25, (0.8807970779778823 - 0.25) / 0.75),      # 0.84106277...
    (1.0, 1.0, 0.5, 0.7615941559557646),                       # 2 v - 1 = tanh(1)
    (-1.0, 1.0, 0.5, 0.0),                                      # v = 0.119 below the threshold
    (0.0, 3.0, 0.0, 0.5),                                       # theta = 0: a = v
    # theta < 0: min(v, |theta|) / |theta|
    (0.5, 2.0, -0.9, 0.8807970779778823 / 0.9),                # 0.97866342...
    (0.5, 2.0, -0.5, 1.0),                                      # v above |theta|: saturated
    (-2.0, 1.0, -0.5, (1.0 - 0.9640275800758169) / 2 / 0.5),   # v = (1 - tanh 2) / 2 = 0.0179862
    # edge case theta >= 0.999999: a step at the threshold
    (100.0, 1.0, 1.0, 1.0),                                     # tanh saturates: v = 1 >= theta
    (1.0, 1.0, 1.0, 0.0),                                       # v = 0.88 < theta
    (100.0, 1.0, 0.9999995, 1.0),
    (0.5, 1.0, 0.9999995, 0.0),
    # edge case |theta| <= 1e-7 on the negative side: 0
    (1.0, 1.0, -5e-8, 0.0),
    (-1.0, 1.0, -1e-7, 0.0),
])
def test_activation_hand_computed(m, alpha, theta, expected):
    assert imro.activation(m, alpha, theta) == pytest.approx(expected, rel=1e-14, abs=1e-15)
    assert ref.activation(m, alpha, theta) == pytest.approx(expected, rel=1e-14, abs=1e-15)


def test_activation_just_past_the_negative_edge_case_is_the_smooth_branch():
    theta = -2e-7
    v = (math.tanh(1.0) + 1) / 2
    assert imro.activation(1.0, 1.0, theta) == min(v, 2e-7) / 2e-7 == 1.0


@pytest.mark.parametrize("a, gamma, mode, expected", [
    # boolean, gamma >= 0: a >= gamma
    (0.6, 0.5, imro.OUTPUT_BOOLEAN, 1.0), (0.4, 0.5, imro.OUTPUT_BOOLEAN, 0.0), (0.5, 0.5, imro.OUTPUT_BOOLEAN, 1.0),
    (0.0, 0.0, imro.OUTPUT_BOOLEAN, 1.0),
    # boolean, gamma < 0: a <= -gamma
    (0.3, -0.5, imro.OUTPUT_BOOLEAN, 1.0), (0.7, -0.5, imro.OUTPUT_BOOLEAN, 0.0), (0.5, -0.5, imro.OUTPUT_BOOLEAN, 1.0),
    # real, gamma >= 0: max(a - gamma, 0)
    (0.8, 0.3, imro.OUTPUT_REAL, 0.5), (0.2, 0.3, imro.OUTPUT_REAL, 0.0), (0.9, 0.0, imro.OUTPUT_REAL, 0.9),
    # real, gamma < 0: -(min(a, -gamma) + gamma) = |gamma| - min(a, |gamma|)
    (0.2, -0.5, imro.OUTPUT_REAL, 0.3), (0.8, -0.5, imro.OUTPUT_REAL, 0.0), (0.0, -0.25, imro.OUTPUT_REAL, 0.25),
])
def test_scalar_output_hand_computed(a, gamma, mode, expected):
    assert imro.scalar_output(a, gamma, mode) == pytest.approx(expected, abs=1e-15)
    assert ref.scalar_output(a, gamma, mode == imro.OUTPUT_REAL) == pytest.approx(expected, abs=1e-15)


# ---- hand-built IMRO genomes -------------------------------------------------------------------------------
def build_genome(cfg: IMROConfig, values: dict) -> np.ndarray:
    """A genome from named parameters (vectors as lists); unnamed positions are 0."""
    layout = cfg.layout()
    names = layout.names
    g = np.zeros(layout.size)
    for key, v in values.items():
        if isinstance(v, (list, tuple)):
            for j, x in enumerate(v):
                g[names.index(f"{key}[{j}]")] = x
        else:
            g[names.index(key)] = v
    return g


def run_compiled(genome, dims, inputs_seq, n):
    """(cell states, outputs) per step of the compiled IMRO; the cell state is the last N work entries."""
    work = np.zeros(imro.work_size(genome, dims))
    imro.reset(genome, dims, work)
    out = np.zeros(int(dims[2]))
    states, outs = [], []
    for x in inputs_seq:
        imro.step(genome, dims, work, np.array(x, dtype=np.float64), out)
        states.append(work[-n:].copy())
        outs.append(out.copy())
    return np.array(states), np.array(outs)


def run_reference(genome, dims, inputs_seq):
    c = ref.IMRO(genome.tolist(), dims.tolist())
    c.reset()
    states, outs = [], []
    for x in inputs_seq:
        outs.append(c.step(x))
        states.append(c.state)
    return np.array(states), np.array(outs)


T1, TH = math.tanh(1.0), math.tanh(0.5)
MERGE_CFG = dict(n_inputs=1, n_outputs=1, n_regulatory=2, state_size=3, output_mode=imro.OUTPUT_REAL)
MERGE_GENOME = {
    # input protein: level 10 at position 0, value x
    "in0.L": [10, 0, 0], "in0.beta": 1.0,
    # reg0 reads S_0 = x: a = 2 v - 1 = tanh(x) for x > 0, 0 for x <= 0; emits value 2 a, lifespan 2,
    # levels 7 at position 1 and -3 at position 2
    "reg0.M": [1, 0, 0], "reg0.W": [1, 0, 0], "reg0.alpha": 1.0, "reg0.theta": 0.5,
    "reg0.L": [0, 7, -3], "reg0.beta": 2.0, "reg0.tau": 2,
    # reg1 reads nothing: v = 0.5, theta = -0.25 -> a = 1 every step; emits value 3, lifespan 1, level 7 at
    # position 1 (a tie with reg0) and 0 at position 2 (ignored)
    "reg1.M": [0, 0, 0], "reg1.W": [0, 0, 0], "reg1.alpha": 1.0, "reg1.theta": -0.25,
    "reg1.L": [0, 7, 0], "reg1.beta": 3.0, "reg1.tau": 1,
    # the output reads S_1: a = v = (tanh(S_1) + 1) / 2, real output max(a - 0, 0)
    "out0.M": [0, 1, 0], "out0.W": [0, 1, 0], "out0.alpha": 1.0, "out0.theta": 0.0, "out0.gamma": 0.0,
}
MERGE_INPUTS = [[1.0], [0.0], [0.0], [0.5], [1.0], [0.0], [0.0], [0.0]]


def test_hand_built_imro_merge_ties_levels_and_lifespans():
    """Step by step (Alg. 6.1: inputs, merge, age, regulate):
    t0 x=1   no stored protein                 S_1 = 0;     reg0 emits 2 tanh 1 (ttl 2), reg1 emits 3 (ttl 1)
    t1 x=0   reg0(t0) ties reg1(t0) at level 7 S_1 = (2 tanh 1 + 3) / 2;   reg0 silent (a = 0)
    t2 x=0   reg0(t0) (its 2nd and last merge) S_1 = (2 tanh 1 + 3) / 2
    t3 x=.5  reg0(t0) expired: reg1 only        S_1 = 3;     reg0 emits 2 tanh .5
    t4 x=1                                      S_1 = (2 tanh .5 + 3) / 2; reg0 emits 2 tanh 1
    t5 x=0   two reg0 proteins and reg1 tie     S_1 = (2 tanh .5 + 2 tanh 1 + 3) / 3
    t6 x=0                                      S_1 = (2 tanh 1 + 3) / 2
    t7 x=0                                      S_1 = 3
    S_0 = x always (level 10 beats 0); S_2 = 0 always (levels -3 and 0 are ignored although the values are not 0).
    """
    cfg = IMROConfig(**MERGE_CFG)
    genome = build_genome(cfg, MERGE_GENOME)
    dims = cfg.dims()
    s1 = [0.0, (2 * T1 + 3) / 2, (2 * T1 + 3) / 2, 3.0, (2 * TH + 3) / 2, (2 * TH + 2 * T1 + 3) / 3,
          (2 * T1 + 3) / 2, 3.0]
    expected = np.array([[x[0], v, 0.0] for x, v in zip(MERGE_INPUTS, s1)])
    expected_out = np.array([[(math.tanh(v) + 1) / 2] for v in s1])
    for states, outs in (run_compiled(genome, dims, MERGE_INPUTS, 3), run_reference(genome, dims, MERGE_INPUTS)):
        np.testing.assert_allclose(states, expected, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(outs, expected_out, rtol=1e-14)
    # the store is as deep as the longest lifespan
    assert imro.max_lifespan(genome, dims) == 2


def test_hand_built_imro_ppsn2012_ageing_merges_a_protein_tau_minus_1_times():
    """Age before merging: reg1's lifespan-1 proteins are never merged; reg0's lifespan-2 ones once."""
    cfg = IMROConfig(**MERGE_CFG, ageing=AGEING_PPSN2012)
    genome = build_genome(cfg, MERGE_GENOME)
    dims = cfg.dims()
    s1 = [0.0, 2 * T1, 0.0, 0.0, 2 * TH, 2 * T1, 0.0, 0.0]
    expected = np.array([[x[0], v, 0.0] for x, v in zip(MERGE_INPUTS, s1)])
    for states, _ in (run_compiled(genome, dims, MERGE_INPUTS, 3), run_reference(genome, dims, MERGE_INPUTS)):
        np.testing.assert_allclose(states, expected, rtol=1e-14, atol=1e-15)


def test_boolean_active_rule_outputs_true_whenever_the_gene_is_active():
    """gamma = 0.99 would make the §6.3.4 rule false for a = 0.5; the ppsn2012 rule only needs a > 0."""
    base = dict(MERGE_GENOME, **{"out0.M": [0, 0, 0], "out0.gamma": 0.99})     # a = v(0) = 0.5
    for rule, want in ((BOOLEAN_GAMMA, 0.0), (BOOLEAN_ACTIVE, 1.0)):
        cfg = IMROConfig(**dict(MERGE_CFG, output_mode=imro.OUTPUT_BOOLEAN), boolean_rule=rule)
        genome = build_genome(cfg, base)
        for _, outs in (run_compiled(genome, cfg.dims(), MERGE_INPUTS, 3),
                        run_reference(genome, cfg.dims(), MERGE_INPUTS)):
            np.testing.assert_array_equal(outs, want)


def test_deactivated_output_gene_outputs_zero_even_if_the_rule_would_say_true():
    """Boolean gamma < 0 means a <= -gamma, true for a = 0; a deactivated gene (a = 0) still outputs 0."""
    cfg = IMROConfig(**dict(MERGE_CFG, output_mode=imro.OUTPUT_BOOLEAN))
    # out0 reads S_0 = x with theta = 0.5: a = tanh(x) for x > 0, else 0
    genome = build_genome(cfg, dict(MERGE_GENOME, **{"out0.M": [1, 0, 0], "out0.W": [1, 0, 0],
                                                     "out0.theta": 0.5, "out0.gamma": -0.9}))
    seq = [[0.0], [-1.0], [0.5], [1.0], [5.0]]
    want = [[0.0], [0.0], [1.0], [1.0], [0.0]]     # tanh(5) = 0.9999 > 0.9 -> false
    for _, outs in (run_compiled(genome, cfg.dims(), seq, 3), run_reference(genome, cfg.dims(), seq)):
        np.testing.assert_array_equal(outs, want)


def test_emission_threshold_and_zero_lifespan():
    """A regulatory gene emits only when a > 1e-9 and tau >= 1; what it emits shows up in the next state."""
    cfg = IMROConfig(n_inputs=1, n_outputs=1, n_regulatory=2, state_size=3, output_mode=imro.OUTPUT_REAL)
    genome = build_genome(cfg, {
        "in0.L": [10, 0, 0], "in0.beta": 1.0,
        # reg0: a = min(v, 0.5) / 0.5 with v = (tanh(x) + 1) / 2, so a = tanh(x) + 1 for small a
        "reg0.M": [1, 0, 0], "reg0.W": [1, 0, 0], "reg0.alpha": 1.0, "reg0.theta": -0.5,
        "reg0.L": [0, 5, 0], "reg0.beta": 1.0, "reg0.tau": 1,
        # reg1: always fully active, but lifespan 0: never emits
        "reg1.M": [0, 0, 0], "reg1.theta": -0.25, "reg1.L": [0, 0, 9], "reg1.beta": 4.0, "reg1.tau": 0,
    })
    a_small, a_big = 2e-10, 2e-8
    x_small, x_big = math.atanh(a_small - 1.0), math.atanh(a_big - 1.0)
    seq = [[x_small], [0.0], [x_big], [0.0]]
    for states, _ in (run_compiled(genome, cfg.dims(), seq, 3), run_reference(genome, cfg.dims(), seq)):
        assert states[1, 1] == 0.0                                   # a ~ 2e-10: nothing emitted
        assert states[3, 1] == pytest.approx(a_big, rel=1e-6)        # a ~ 2e-8: emitted, value beta * a
        np.testing.assert_array_equal(states[:, 2], 0.0)            # reg1 (tau = 0) never emitted


# ---- RNN ----------------------------------------------------------------------------------------------------
def test_rnn_hand_computed():
    """One input, two neurons; neuron k's weights are [input, y_0(t-1), y_1(t-1), bias]."""
    w = [[1.0, 0.5, -1.0, 0.1],
         [-2.0, 0.0, 0.3, 0.0]]
    genome = np.array(w[0] + w[1])
    xs = [0.2, -0.4, 0.0]
    y = [0.0, 0.0]
    expected = []
    for x in xs:
        y = [math.tanh(w[0][0] * x + w[0][1] * y[0] + w[0][2] * y[1] + w[0][3]),
             math.tanh(w[1][0] * x + w[1][1] * y[0] + w[1][2] * y[1] + w[1][3])]
        expected.append(y)
    # by hand: step 0 gives (tanh 0.3, tanh -0.4); step 1 gives y_0 = tanh(-0.4 + 0.5 tanh 0.3 - tanh -0.4 + 0.1)
    assert expected[0] == [math.tanh(0.3), math.tanh(-0.4)]
    assert expected[1][0] == pytest.approx(math.tanh(-0.3 + 0.5 * math.tanh(0.3) - math.tanh(-0.4)), rel=1e-15)
    for mode in (0, 1):
        dims = RNNConfig(n_inputs=1, n_outputs=1, n_neurons=2, output_mode=mode).dims()
        work = np.zeros(rnn.work_size(genome, dims))
        rnn.reset(genome, dims, work)
        out = np.zeros(1)
        c = ref.RNN(genome.tolist(), dims.tolist())
        c.reset()
        for x, yy in zip(xs, expected):
            rnn.step(genome, dims, work, np.array([x]), out)
            np.testing.assert_allclose(work[:2], yy, rtol=1e-15)
            want = (yy[0] + 1) / 2 if mode == 1 else float(yy[0] > 0)
            assert out[0] == pytest.approx(want, rel=1e-15)
            assert c.step([x])[0] == pytest.approx(want, rel=1e-15)
    assert [e[0] > 0 for e in expected] == [True, True, False]   # the boolean output really switches


def test_model_kinds_dispatch_to_the_right_controller():
    """The same genome interpreted by the compiled rollout as IMRO vs RNN differs, as the reference says."""
    spec, task, model = setup("pattern-3", "rnn")
    g = model.random(np.random.default_rng(2), 1)[0]
    f, steps, status = rollout_batch(MODEL_RNN, g[None, :], model.dims, task.plant, task.params, task.obs_spec,
                                     task.action_mode, task.fixed_start[None, :], task.max_steps, task.target,
                                     _seeds(task.fixed_start[None, :]))
    r = ref.rollout(ref.task_from_spec(spec.plant), ref.RNN(g.tolist(), model.dims.tolist()))
    assert f[0] == r.fitness and status[0] == r.status
