"""``grn simulate``: replay a plant under a fixed action sequence or an evolved controller, one JSON line a step."""
from __future__ import annotations

import json
from typing import Iterator

import numpy as np

from plants import acrobot, cartpole, mountain_car
from plants.kinds import PLANT_ACROBOT, PLANT_CARTPOLE, PLANT_MOUNTAIN_CAR, STATUS_FAILED, STATUS_GOAL
from plants.registry import Task, build_task
from protocol.spec import parse_spec

PLANT_NAMES = ("single-pole", "double-pole", "acrobot", "mountain-car", "pattern-1", "pattern-2", "pattern-3")


def plant_spec(name: str, options: dict[str, str]) -> tuple[dict, np.ndarray | None]:
    """Plant spec dict from a CLI name and KEY=VALUE options; returns (spec, explicit start or None)."""
    if name not in PLANT_NAMES:
        raise ValueError(f"unknown plant {name!r}; expected one of {', '.join(PLANT_NAMES)}")
    start = None
    opts = dict(options)
    if "start" in opts and "," in opts["start"]:
        start = np.array([float(v) for v in opts.pop("start").split(",")])
    if name.startswith("pattern-"):
        spec = {"name": "pattern", "pattern": int(name[-1])}
    else:
        spec = {"name": name}
    for key, raw in opts.items():
        spec[key] = _value(raw)
    return spec, start


def _value(raw: str):
    low = raw.lower()
    if low in ("true", "false"):
        return low == "true"
    for cast in (int, float):
        try:
            return cast(raw)
        except ValueError:
            pass
    return raw


def task_for(spec: dict) -> Task:
    return build_task(parse_spec({"plant": spec, "model": {"name": "rnn"}}).plant)


def replay_actions(task: Task, actions: list[float], start: np.ndarray | None = None) -> Iterator[dict]:
    """Step the plant with raw actions (force in N for poles, torque / push in {-1, 0, 1} otherwise)."""
    if task.plant not in (PLANT_CARTPOLE, PLANT_ACROBOT, PLANT_MOUNTAIN_CAR):
        raise ValueError("pattern tasks have no plant to drive; use --controller")
    state = (task.fixed_start if start is None else start).astype(np.float64).copy()
    if state.shape != task.fixed_start.shape:
        raise ValueError(f"start must have {task.fixed_start.shape[0]} values, got {state.shape[0]}")
    work = np.zeros((5, state.shape[0]))
    obs = np.zeros(task.obs_spec.shape[0])
    from workers.rollout import observe
    for t, a in enumerate(actions):
        observe(state, task.obs_spec, obs)
        o = obs.tolist()
        if task.plant == PLANT_CARTPOLE:
            cartpole.step(state, task.params, float(a), work)
            done = bool(cartpole.failed(state, task.params))
            reward = 0.0 if done else 1.0
        elif task.plant == PLANT_ACROBOT:
            acrobot.step(state, task.params, float(a), work)
            done = bool(acrobot.goal_reached(state))
            reward = 0.0 if done else -1.0
        else:
            mountain_car.step(state, float(a))
            done = bool(mountain_car.goal_reached(state))
            reward = 0.0 if done else -1.0
        if not np.isfinite(state).all():
            yield {"step": t + 1, "state": state.tolist(), "observation": o, "action": float(a), "reward": None,
                   "done": True, "error": "non-finite plant state"}
            return
        yield {"step": t + 1, "state": state.tolist(), "observation": o, "action": float(a), "reward": reward,
               "done": done}
        if done:
            return


def replay_controller(task: Task, genome_file: str, start: np.ndarray | None = None,
                      max_steps: int | None = None) -> Iterator[dict]:
    """Run a stored controller (``grn genome EXP`` output) and yield its steps."""
    from models.registry import build_model
    from protocol.spec import ExperimentSpec
    from workers.evaluate import trace
    with open(genome_file) as fh:
        data = json.load(fh)
    model_spec = ExperimentSpec.model_validate({"plant": {"name": "acrobot"}, "model": data["model"]}).model
    model = build_model(model_spec, task.n_inputs, task.n_outputs, task.real_outputs)
    genome = np.asarray(data["genome"], dtype=np.float64)
    if genome.shape != (model.layout.size,):
        raise ValueError(f"genome has {genome.size} values; this model on this plant needs {model.layout.size}")
    rows, _, steps, status = trace(task, model, genome, start, max_steps)
    dim = task.fixed_start.shape[0]
    n_obs = task.obs_spec.shape[0]
    for t, row in enumerate(rows):
        last = t == len(rows) - 1
        yield {"step": t + 1, "state": row[:dim].tolist(), "observation": row[dim:dim + n_obs].tolist(),
               "action": float(row[dim + n_obs]), "reward": float(row[dim + n_obs + 1]),
               "done": bool(last and status in (STATUS_FAILED, STATUS_GOAL))}
