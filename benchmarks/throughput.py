#!/usr/bin/env python
"""Compiled control+plant steps per second for every (model, plant) pair, beside the plain-Python reference.

    python benchmarks/throughput.py            # a readable table, notes and (for missed targets) a profile
    python benchmarks/throughput.py --json     # a JSON list of {"model", "plant", "steps_per_s",
                                               #   "python_steps_per_s", "ratio", "compile_s"} on stdout
                                               # (notes and profiles go to stderr)
    python benchmarks/throughput.py --gym      # grn.policy act per step beside gymnasium's CartPole-v1 step

Method, on one core (everything runs in this single-threaded process):

- genomes: ``POOL`` random genomes per pair (no evolution) are screened with the compiled batch rollout at the
  pair's step budget and the ``KEEP`` longest rollouts are kept (for pole balancing the budget is the full
  100,000 steps, so the few random genomes that balance give long rollouts; the double pole's best random
  genomes still fail within a few hundred steps, whose steps count all the same);
- compiled: ``workers.rollout.rollout_batch`` over those (genome, start) pairs, the batch repeated until one
  call runs >= ``--min-time`` s; best of ``--repeats`` calls; steps/s = total control steps (the failing step
  of a pole rollout included) / CPU seconds of this single-threaded process, i.e. per core (the wall-clock
  rate is shown too);
- Python: ``tests/reference.py`` rollouts of the same (genome, start) pairs in turn, each capped at
  ``PY_CAP`` steps, until ``--py-time`` CPU seconds have passed; the ratio is compiled / Python steps/s;
- compile_s: the first ``workers.evaluate.evaluate`` call of the pair in a fresh subprocess whose
  NUMBA_CACHE_DIR is a new empty directory (cold: numba compiles and writes its cache); a second fresh
  subprocess on the now-filled directory gives the warm (cache-load) time, shown in the table. The rollout is
  one numba specialisation for every pair (model and plant are runtime integers), so by default one process
  per model times the first call of each plant in turn: the first pays the compile, the others show ~0 s, and
  the model's cold/warm time is reported for each of its pairs (``--compile-per-pair``: one process per pair,
  ~10 compiles). Two subprocesses run at a time, after the throughput measurements.

Targets: IMRO on the double pole >= 2,000,000 steps/s; every pair >= 100x its Python twin. For a pair that
misses, the component profile splits the per-step time into plant, controller and the rest (the plant and the
controller each replayed alone in a compiled loop over the recorded trajectory); for the RK4 plants it gives
the time per derivative evaluation beside the latency of a dependent sin+cos pair, the unit the serial RK4
chain waits on.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import numpy as np  # noqa: E402
import reference as ref  # noqa: E402
from numba import njit  # noqa: E402

from models import fgrn, imro, imro_landscape, proteins, rnn  # noqa: E402
from models.registry import MODEL_FGRN, MODEL_IMRO, MODEL_IMRO_LANDSCAPE, build_model  # noqa: E402
from plants import acrobot, cartpole, dispatch  # noqa: E402
from plants.kinds import PLANT_ACROBOT, PLANT_CARTPOLE, PLANT_PATTERN, STATUS_FAILED  # noqa: E402
from plants.registry import build_task  # noqa: E402
from protocol.spec import parse_spec  # noqa: E402
from workers.evaluate import trace  # noqa: E402
from workers.rollout import _work_bound, rollout_batch  # noqa: E402

MODELS = ("imro", "rnn", "fgrn", "imro-landscape")
# the model spec of each benchmarked model: the FGRN as in §4.5 (negative inputs, behavioural CT check)
MODEL_SPECS = {"imro": {"name": "imro"}, "rnn": {"name": "rnn"},
               "fgrn": {"name": "fgrn", "input_range": "symmetric", "behavioural_ct_check": True},
               "imro-landscape": {"name": "imro", "protein": "landscape"}}
ORIGINAL_BUILD_S = 2.7e-3  # the ppsn2012 code's FGRN controller construction, measured on this kind of machine
PLANTS = {
    "single-pole": {"name": "single-pole"},
    "double-pole": {"name": "double-pole"},
    "acrobot": {"name": "acrobot"},
    "mountain-car": {"name": "mountain-car"},
    "pattern-3": {"name": "pattern", "pattern": 3},
}
POOL = {"single-pole": 1500, "double-pole": 4000, "acrobot": 200, "mountain-car": 1000, "pattern-3": 500}
KEEP = 32                 # (genome, start) pairs kept per pair of the benchmark
PY_CAP = 4000             # steps per Python rollout
TARGET_DPB_IMRO = 2_000_000
TARGET_RATIO = 100.0



def _seeds(starts) -> np.ndarray:
    """Evaluation random-stream seeds (only stochastic models use them): one per row."""
    return np.arange(len(starts), dtype=np.int64)


def build(model_name: str, plant_name: str):
    spec = parse_spec({"plant": PLANTS[plant_name], "model": MODEL_SPECS[model_name]})
    task = build_task(spec.plant)
    model = build_model(spec.model, task.n_inputs, task.n_outputs, task.real_outputs)
    return spec, task, model


def batch(task, model, genomes, starts, max_steps):
    return rollout_batch(model.kind, genomes, model.dims, task.plant, task.params, task.obs_spec,
                         task.action_mode, starts, max_steps, task.target, _seeds(starts))


def select(task, model, plant_name: str, seed: int = 0):
    """The KEEP longest rollouts among POOL random genomes (and, for random-start tasks, their starts)."""
    n = POOL[plant_name]
    genomes = model.random(np.random.default_rng(seed), n)
    starts = task.starts(seed, 0, np.arange(n))
    _, steps, status = batch(task, model, genomes, starts, task.max_steps)
    steps = steps + (status == STATUS_FAILED)            # control steps run (the failing one included)
    keep = np.argsort(-steps, kind="stable")[:KEEP]
    return np.ascontiguousarray(genomes[keep]), np.ascontiguousarray(starts[keep]), steps[keep]


def clock():
    """(CPU seconds of this thread, wall seconds): the CPU clock is what one core spent, whatever else runs."""
    return time.thread_time(), time.perf_counter()


def measure_compiled(task, model, genomes, starts, min_time: float, repeats: int):
    """(total control steps, best CPU seconds, wall seconds of that call)."""
    batch(task, model, genomes[:1], starts[:1], task.max_steps)          # loaded / compiled already: warm-up
    c0, _ = clock()
    batch(task, model, genomes, starts, task.max_steps)
    once = clock()[0] - c0
    reps = max(1, int(math.ceil(min_time / max(once, 1e-6))))
    g = np.ascontiguousarray(np.tile(genomes, (reps, 1)))
    s = np.ascontiguousarray(np.tile(starts, (reps, 1)))
    best = (math.inf, math.inf)
    total = 0
    for _ in range(repeats):
        c0, w0 = clock()
        _, steps, status = batch(task, model, g, s, task.max_steps)
        c1, w1 = clock()
        best = min(best, (c1 - c0, w1 - w0))
        total = int(steps.sum() + (status == STATUS_FAILED).sum())   # control steps run
    return total, best[0], best[1]


def measure_python(spec, task, model, genomes, starts, budget: float):
    rt = ref.task_from_spec(spec.plant)
    rows = task.obs_spec.tolist()
    dims = model.dims.tolist()
    pairs = [(g.tolist(), s.tolist()) for g, s in zip(genomes, starts)]
    steps = 0
    c0, w0 = clock()
    i = 0
    while True:
        g, s = pairs[i % len(pairs)]
        r = ref.rollout(rt, _twin(model, g, dims, i % len(pairs)), start=s, max_steps=min(task.max_steps, PY_CAP),
                        obs_rows=rows)
        steps += len(r.rows)                              # control steps run
        i += 1
        c1, w1 = clock()
        if c1 - c0 >= budget:
            return steps, c1 - c0, w1 - w0


def _twin(model, genome, dims, seed: int):
    """The plain-Python controller of a genome (the landscape IMRO's proteins come from models.proteins)."""
    if model.kind == MODEL_IMRO_LANDSCAPE:
        build = lambda q: [int(v) for v in proteins.bitmap("landscape", np.asarray(q), 1, 224)]  # noqa: E731
        return ref.IMROLandscape(genome, dims, build)
    return ref.controller({MODEL_IMRO: "imro", MODEL_FGRN: "fgrn"}.get(model.kind, "rnn"), genome, dims, seed)


def build_cost(model, genomes, min_time: float = 0.3) -> tuple[float, float]:
    """(compiled, plain-Python) seconds to build one FGRN controller (split genes, build every bitmap, §3.1.5)
    from a genome, over the benchmark's genomes."""
    work = np.zeros(max(fgrn._bound(g, 0, model.dims) for g in genomes))
    flat = np.ascontiguousarray(genomes)
    _reset_loop(flat, model.dims, work, 1)
    reps = 1
    while True:
        t0 = time.thread_time()
        _reset_loop(flat, model.dims, work, reps)
        dt = time.thread_time() - t0
        if dt >= min_time:
            break
        reps *= 2
    compiled = dt / (reps * len(genomes))
    dims = model.dims.tolist()
    t0, n = time.thread_time(), 0
    while time.thread_time() - t0 < min_time:
        ref.FGRN(genomes[n % len(genomes)].tolist(), dims, 0).reset()
        n += 1
    return compiled, (time.thread_time() - t0) / n


@njit(cache=True)
def _reset_loop(genomes, dims, work, reps):
    for _ in range(reps):
        for i in range(genomes.shape[0]):
            fgrn._reset(genomes[i], 0, dims, work, 0, i)


# ---- compile time in fresh subprocesses ---------------------------------------------------------------------
_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
sys.path.insert(0, {root!r})
import numpy as np
from models.registry import build_model
from plants.registry import build_task
from protocol.spec import parse_spec
from workers.evaluate import evaluate
out = {{"import_s": time.perf_counter() - t0, "first_call_s": {{}}}}
for plant in {plants!r}:
    spec = parse_spec({{"plant": plant[1], "model": {model_spec!r}}})
    task = build_task(spec.plant)
    model = build_model(spec.model, task.n_inputs, task.n_outputs, task.real_outputs)
    g = model.random(np.random.default_rng(0), 2)
    t = time.perf_counter()
    evaluate(task, model, g, task.starts(0, 0, np.arange(2)))
    out["first_call_s"][plant[0]] = time.perf_counter() - t
print(json.dumps(out))
"""


def _spawn(model_name: str, plants: list[str], cache_dir: str) -> subprocess.Popen:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    code = _CHILD.format(root=str(ROOT), plants=[(p, PLANTS[p]) for p in plants], model_spec=MODEL_SPECS[model_name])
    return subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _run_all(jobs, parallel: int) -> list[dict]:
    out = [None] * len(jobs)
    running = []
    pending = list(enumerate(jobs))
    while pending or running:
        while pending and len(running) < parallel:
            i, (m, plants, d) = pending.pop(0)
            running.append((i, _spawn(m, plants, d)))
        i, proc = running.pop(0)
        stdout, stderr = proc.communicate(timeout=600)
        if proc.returncode != 0:
            raise RuntimeError(f"compile-time subprocess failed:\n{stderr}")
        out[i] = json.loads(stdout.strip().splitlines()[-1])
    return out


def compile_times(pairs, parallel: int, per_pair: bool) -> dict:
    """{(model, plant): (cold_s, warm_s, later_s)}. Each job is a fresh process on its own cache directory: cold
    = empty directory, warm = the same directory again. Per model (default) one process times the first call
    of every plant in turn: the first pays for the compile (or the cache load), and ``later_s`` (the largest
    first call of the other plants in that process) shows that the one specialisation serves them all; the
    first plant's cold/warm time is reported for every plant of the model. ``per_pair`` runs one process per
    pair instead (10 compiles)."""
    if per_pair:
        groups = [(m, [p]) for m, p in pairs]
    else:
        groups = [(m, [p for mm, p in pairs if mm == m]) for m in dict.fromkeys(m for m, _ in pairs)]
    with tempfile.TemporaryDirectory(prefix="numba-cold-") as tmp:
        dirs = []
        for k, _ in enumerate(groups):
            d = os.path.join(tmp, f"cache{k}")
            os.makedirs(d)
            dirs.append(d)
        jobs = [(m, plants, d) for (m, plants), d in zip(groups, dirs)]
        cold = _run_all(jobs, parallel)
        warm = _run_all(jobs, parallel)
    out = {}
    for (m, plants), c, w in zip(groups, cold, warm):
        first = plants[0]
        later = max([c["first_call_s"][p] for p in plants[1:]], default=float("nan"))
        for p in plants:
            out[(m, p)] = (c["first_call_s"][first], w["first_call_s"][first], later, c["import_s"])
    return out


# ---- component profile --------------------------------------------------------------------------------------
@njit(cache=True)
def _plant_replay(plant, params, start, actions, reps):
    """Plant steps alone, replaying a recorded action sequence from its start ``reps`` times, through the
    rollout's own plant kernels."""
    dim = start.shape[0]
    state = start.copy()
    scratch = np.zeros((5, max(dim, 1)))
    kernel = dispatch.kernel_for(plant, params, dim)
    c = dispatch.consts(kernel, params)
    return _plant_loop(kernel, params, c, start, state, actions, reps, scratch)


@njit(cache=True, error_model="numpy", _nrt=False)
def _plant_loop(kernel, params, c, start, state, actions, reps, scratch):
    for _ in range(reps):
        for j in range(start.shape[0]):
            state[j] = start[j]
        for t in range(actions.shape[0]):
            dispatch.step(kernel, state, 0, actions[t], c, params, scratch)
    return state[0]


@njit(cache=True)
def _controller_replay(model, genome, dims, observations, reps):
    """Controller steps alone, replaying the recorded observations ``reps`` times (as the rollout runs them:
    flat buffers, no array views)."""
    work = np.zeros(_work_bound(model, genome, 0, dims))
    outputs = np.zeros(max(dims[2], 3, dims[fgrn.D_MAX] if model == MODEL_FGRN else 0))
    flat = np.ascontiguousarray(observations).reshape(-1)
    return _controller_loop(model, genome, dims, work, flat, observations.shape[1], observations.shape[0], reps,
                            outputs)


@njit(cache=True, error_model="numpy", _nrt=False)
def _controller_loop(model, genome, dims, work, obs, n_obs, n, reps, outputs):
    acc = 0.0
    for _ in range(reps):
        if model == MODEL_IMRO:
            imro._reset(genome, 0, dims, work, 0)
        elif model == MODEL_FGRN:
            fgrn._reset(genome, 0, dims, work, 0, 0)
        elif model == MODEL_IMRO_LANDSCAPE:
            imro_landscape._reset(genome, 0, dims, work, 0)
        else:
            rnn._reset(genome, 0, dims, work, 0)
        for t in range(n):
            if model == MODEL_IMRO:
                imro._step(genome, 0, dims, work, 0, obs, t * n_obs, outputs, 0)
            elif model == MODEL_FGRN:
                fgrn._step(genome, 0, dims, work, 0, obs, t * n_obs, outputs, 0)
            elif model == MODEL_IMRO_LANDSCAPE:
                imro_landscape._step(genome, 0, dims, work, 0, obs, t * n_obs, outputs, 0)
            else:
                rnn._step(genome, 0, dims, work, 0, obs, t * n_obs, outputs, 0)
            acc += outputs[0]
    return acc


@njit(cache=True)
def _sincos_latency(x0, n):
    """One dependent sin + cos per iteration: the latency of the pair the RK4 chain waits on."""
    x = x0
    for _ in range(n):
        x = 0.3 * (math.sin(x) + math.cos(x)) - 0.2
    return x


def _best(fn, repeats=3):
    """Best CPU seconds of ``repeats`` calls."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.thread_time()
        fn()
        best = min(best, time.thread_time() - t0)
    return best


def profile(task, model, genomes, starts) -> dict:
    """ns per step of the whole rollout, the plant alone, the controller alone and the rest (observation,
    action mapping, checks, per-rollout set-up), all on the longest kept rollout."""
    rows, _, steps, _ = trace(task, model, genomes[0], starts[0])
    dim = task.fixed_start.shape[0]
    n_obs = task.obs_spec.shape[0]
    actions = np.ascontiguousarray(rows[:, dim + n_obs])
    observations = np.ascontiguousarray(rows[:, dim:dim + n_obs]) if n_obs else np.zeros((rows.shape[0], 0))
    # observations recorded in a row are those seen *before* the row's step: that is what the trace stores
    n = rows.shape[0]
    reps = max(1, 400_000 // max(n, 1))
    _plant_replay(task.plant, task.params, starts[0], actions[:2], 1)
    _controller_replay(model.kind, genomes[0], model.dims, observations[:2], 1)
    g = np.ascontiguousarray(np.repeat(genomes[:1], reps, axis=0))
    s0 = np.ascontiguousarray(np.repeat(starts[:1], reps, axis=0))
    t = _best(lambda: batch(task, model, g, s0, task.max_steps))
    out = {"rollout_ns": t / (reps * n) * 1e9, "trace_steps": int(n)}
    if task.plant != PLANT_PATTERN:
        t = _best(lambda: _plant_replay(task.plant, task.params, starts[0], actions, reps))
        out["plant_ns"] = t / (reps * n) * 1e9
    else:
        out["plant_ns"] = 0.0
    t = _best(lambda: _controller_replay(model.kind, genomes[0], model.dims, observations, reps))
    out["controller_ns"] = t / (reps * n) * 1e9
    out["other_ns"] = out["rollout_ns"] - out["plant_ns"] - out["controller_ns"]
    if task.plant in (PLANT_CARTPOLE, PLANT_ACROBOT):
        substeps = task.params[cartpole.P_SUBSTEPS] if task.plant == PLANT_CARTPOLE else \
            task.params[acrobot.P_SUBSTEPS]
        out["derivative_calls"] = 4 * int(substeps)          # RK4: 4 evaluations per sub-step, all serial
        out["derivative_ns"] = out["plant_ns"] / out["derivative_calls"]
        _sincos_latency(0.1, 10)
        k = 2_000_000
        out["sincos_latency_ns"] = _best(lambda: _sincos_latency(0.1, k)) / k * 1e9
    return out


# ---- Gymnasium: the controller stepped from Python ------------------------------------------------------------
GYM_ID = "CartPole-v1"
GYM_PLANT = {"name": "gymnasium", "id": GYM_ID, "obs_scale": [0, 3, 0, 3]}
TARGET_ACT_US = 5.0


def _per_call(fn, items, min_time: float, repeats: int) -> float:
    """Best over ``repeats`` of CPU seconds per call of ``fn(item)`` over ``items``, repeated >= ``min_time``."""
    best = math.inf
    for _ in range(repeats):
        n, t0 = 0, time.thread_time()
        while True:
            for item in items:
                fn(item)
            n += len(items)
            if time.thread_time() - t0 >= min_time:
                break
        best = min(best, (time.thread_time() - t0) / n)
    return best


def gym_section(args) -> int:
    """``--gym``: per-step cost of ``grn.policy`` act (each model, random genomes) beside gymnasium's own step
    of CartPole-v1, and the whole evaluation loop of workers/gym_rollout.py per step."""
    import gymnasium as gym

    from grn.policy import Policy
    from workers.evaluate import evaluate
    from workers.setup import setup

    note = (lambda *a: print(*a, file=sys.stderr)) if args.json else print
    env = gym.make(GYM_ID)
    rng = np.random.default_rng(0)
    observations, actions, seeds = [], [], []
    for episode in range(40):                       # observations and actions of 40 random-action episodes
        obs, _ = env.reset(seed=episode)
        seeds.append(episode)
        while True:
            a = int(rng.integers(2))
            observations.append(obs)
            actions.append(a)
            obs, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                break

    def replay(target):
        def run(_):
            k = 0
            for s in seeds:
                target.reset(seed=s)
                while True:
                    _, _, terminated, truncated, _ = target.step(actions[k])
                    k += 1
                    if terminated or truncated:
                        break
        return run

    step_s = _per_call(replay(env), [0], args.min_time, args.repeats) / len(actions)
    raw_s = _per_call(replay(env.unwrapped), [0], args.min_time, args.repeats) / len(actions)
    results = [{"part": "env", "what": f"gymnasium {GYM_ID} env.step (gym.make's wrappers)",
                "us_per_step": 1e6 * step_s},
               {"part": "env", "what": f"gymnasium {GYM_ID} env.step (env.unwrapped)", "us_per_step": 1e6 * raw_s}]
    for name in args.models:
        spec = parse_spec({"plant": GYM_PLANT, "model": MODEL_SPECS[name]})
        task, model = setup(spec)
        genomes = model.random(rng, 8)
        pols = [Policy(spec.plant, spec.model, g) for g in genomes]
        for p in pols:
            p.act(observations[0])   # compiled (or loaded) before timing
        act_s = np.median([_per_call(p.act, observations, args.min_time / 4, args.repeats) for p in pols])
        n = 64
        batch_genomes = model.random(rng, n)
        starts = task.starts(0, 0, np.arange(n))
        t0 = time.thread_time()
        ev = evaluate(task, model, batch_genomes, starts, np.arange(n, dtype=np.int64))
        loop_s = (time.thread_time() - t0) / max(int(ev.steps.sum()), 1)
        results.append({"part": "act", "what": f"{name}: grn.policy act", "model": name, "us_per_step": 1e6 * act_s})
        results.append({"part": "loop", "what": f"{name}: evaluation loop (act, env.step, resets)", "model": name,
                        "us_per_step": 1e6 * loop_s, "steps": int(ev.steps.sum())})
    if args.json:
        print(json.dumps(results, indent=1))
    else:
        print(f"{'per step':52} {'CPU us':>7}")
        print("-" * 60)
        for r in results:
            print(f"{r['what']:52} {r['us_per_step']:7.2f}")
    imro = [r for r in results if r.get("model") == "imro" and r["part"] == "act"]
    note("")
    note(f"notes: act = grn.policy.Policy.act (scale the observation, one compiled controller step, decode the "
         f"action) over {len(observations)} observations of {len(seeds)} random-action {GYM_ID} episodes, median "
         f"over 8 random genomes of the best of {args.repeats} passes; the env steps replay those episodes' "
         f"actions (resets included); the evaluation loop = workers.evaluate.evaluate over 64 random genomes, CPU "
         f"seconds / steps.")
    if imro:
        ok = imro[0]["us_per_step"] <= TARGET_ACT_US
        note(f"target act <= {TARGET_ACT_US:.0f} us per step for IMRO: {'met' if ok else 'missed'} "
             f"({imro[0]['us_per_step']:.2f} us)")
    return 0


# ---- main ---------------------------------------------------------------------------------------------------
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true", help="print a JSON list on stdout")
    ap.add_argument("--min-time", type=float, default=0.4, help="seconds per compiled measurement call")
    ap.add_argument("--repeats", type=int, default=3, help="compiled calls per pair (the best is kept)")
    ap.add_argument("--py-time", type=float, default=0.8, help="seconds of Python reference per pair")
    ap.add_argument("--no-compile", action="store_true", help="skip the cold/warm compile subprocesses")
    ap.add_argument("--compile-parallel", type=int, default=2, help="compile subprocesses at a time")
    ap.add_argument("--compile-per-pair", action="store_true",
                    help="one cold-compile process per (model, plant) pair instead of one per model (slower)")
    ap.add_argument("--profile", choices=("missed", "all", "none"), default="missed",
                    help="component profile for pairs missing a target (default), all pairs or none")
    ap.add_argument("--models", nargs="+", choices=MODELS, default=list(MODELS), help="models to measure")
    ap.add_argument("--gym", action="store_true",
                    help="only the Gymnasium section: grn.policy act per step beside gymnasium's CartPole-v1 step")
    args = ap.parse_args(argv)
    if args.gym:
        return gym_section(args)
    note = (lambda *a: print(*a, file=sys.stderr)) if args.json else print
    t_start = time.perf_counter()

    pairs = [(m, p) for m in args.models for p in PLANTS]
    results = []
    details = {}
    for m, p in pairs:
        spec, task, model = build(m, p)
        genomes, starts, kept = select(task, model, p)
        total, cpu, wall = measure_compiled(task, model, genomes, starts, args.min_time, args.repeats)
        py_steps, py_cpu, py_wall = measure_python(spec, task, model, genomes, starts, args.py_time)
        sps, py_sps = total / cpu, py_steps / py_cpu
        results.append({"model": m, "plant": p, "steps_per_s": sps, "python_steps_per_s": py_sps,
                        "ratio": sps / py_sps, "compile_s": None})
        if model.kind == MODEL_FGRN:
            built, py_built = build_cost(model, genomes)
            results[-1].update(build_s=built, python_build_s=py_built, build_ratio_vs_original=ORIGINAL_BUILD_S / built)
        details[(m, p)] = dict(task=task, model=model, genomes=genomes, starts=starts, total=total,
                               wall_sps=total / wall, py_wall_sps=py_steps / py_wall,
                               mean_len=float(kept.mean()), max_len=int(kept.max()), py_steps=py_steps)

    compile_info = {}
    if not args.no_compile:
        compile_info = compile_times(pairs, args.compile_parallel, args.compile_per_pair)
        for r in results:
            r["compile_s"] = compile_info[(r["model"], r["plant"])][0]

    missed = []
    for r in results:
        why = []
        if r["model"] == "imro" and r["plant"] == "double-pole" and r["steps_per_s"] < TARGET_DPB_IMRO:
            why.append(f"< {TARGET_DPB_IMRO:,} steps/s")
        if r["ratio"] < TARGET_RATIO:
            why.append(f"< {TARGET_RATIO:.0f}x Python")
        if why:
            missed.append(((r["model"], r["plant"]), why))
    to_profile = {"missed": [k for k, _ in missed], "all": pairs, "none": []}[args.profile]
    profiles = {}
    for key in to_profile:
        d = details[key]
        profiles[key] = profile(d["task"], d["model"], d["genomes"], d["starts"])

    if args.json:
        print(json.dumps(results, indent=1))
    else:
        hdr = (f"{'model':5} {'plant':13} {'steps/s':>12} {'python/s':>10} {'ratio':>7} {'compile_s':>9} "
               f"{'warm_s':>7} {'ns/step':>8} {'wall st/s':>12} {'mean len':>9} {'steps':>11}")
        print(hdr)
        print("-" * len(hdr))
        for r in results:
            key = (r["model"], r["plant"])
            d = details[key]
            warm = compile_info[key][1] if compile_info else float("nan")
            cold = r["compile_s"] if r["compile_s"] is not None else float("nan")
            print(f"{r['model']:5} {r['plant']:13} {r['steps_per_s']:12,.0f} {r['python_steps_per_s']:10,.0f} "
                  f"{r['ratio']:7.0f} {cold:9.2f} {warm:7.2f} {1e9 / r['steps_per_s']:8.0f} "
                  f"{d['wall_sps']:12,.0f} {d['mean_len']:9.0f} {d['total']:11,}")
    builds = [r for r in results if "build_s" in r]
    if builds:
        note("")
        for r in builds:
            note(f"FGRN controller build on {r['plant']}: {1e6 * r['build_s']:.1f} us compiled, "
                 f"{1e6 * r['python_build_s']:.0f} us plain Python ({r['python_build_s'] / r['build_s']:.0f}x), "
                 f"{r['build_ratio_vs_original']:.0f}x faster than the original's {1e3 * ORIGINAL_BUILD_S} ms")
    note("")
    note("notes: steps/s are control+plant steps per CPU-second of this (single-threaded) process, i.e. per "
         "core, so that other load on the machine does not count ('wall st/s' is the same per wall-clock "
         "second). Compiled = workers.rollout.rollout_batch, best of "
         f"{args.repeats} calls of >= {args.min_time} CPU-s over the {KEEP} longest rollouts of POOL random "
         f"genomes ('mean len'); Python = tests/reference.py on the same genomes and starts, each rollout capped "
         f"at {PY_CAP} steps, {args.py_time} CPU-s; ratio = compiled / Python.")
    if compile_info:
        imp = np.mean([c[3] for c in compile_info.values()])
        later = np.nanmax([c[2] for c in compile_info.values()]) if not args.compile_per_pair else float("nan")
        note("compile_s = first evaluate() call in a fresh process with an empty NUMBA_CACHE_DIR (cold: compile "
             "+ cache write); warm_s = the same in a fresh process on the filled cache (cache load); imports "
             f"take {imp:.2f} s more. One numba specialisation of the rollout serves every pair (model and "
             "plant are runtime integers), so a process compiles once whichever pair comes first"
             + ("." if args.compile_per_pair else
                f": measured once per model, the other plants' first calls in that process took <= {later:.3f} s "
                "(--compile-per-pair measures each pair in its own process)."))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    note(f"load average at the end: {load:.2f} on {os.cpu_count()} cores (CPU-time rates exclude time lost to "
         "other processes, not their cache and memory traffic); "
         f"whole benchmark {time.perf_counter() - t_start:.0f} s.")
    for key, why in missed:
        note(f"target missed: {key[0]} on {key[1]}: " + ", ".join(why))
    if profiles:
        note("profile: plant and controller are each replayed alone (compiled) over the trace of the longest kept "
             "rollout; 'rest' = rollout - plant - controller: observation, action mapping, failure/finite "
             "checks, per-rollout set-up, and the overlap of successive steps that the isolated replays get "
             "but the rollout's controller -> plant -> observation chain forbids (so it can be negative).")
    for key, pr in profiles.items():
        parts = [f"rollout {pr['rollout_ns']:.0f} ns/step = plant {pr['plant_ns']:.0f} + controller "
                 f"{pr['controller_ns']:.0f} + rest {pr['other_ns']:.0f}"]
        if "derivative_ns" in pr:
            parts.append(f"plant = {pr['derivative_calls']} serial RK4 derivative evaluations x "
                         f"{pr['derivative_ns']:.0f} ns (a dependent sin+cos pair alone takes "
                         f"{pr['sincos_latency_ns']:.0f} ns)")
        note(f"profile {key[0]} on {key[1]} (trace of {pr['trace_steps']} steps): " + "; ".join(parts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
