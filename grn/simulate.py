"""``grn simulate``: replay a plant under a fixed action sequence or an evolved controller, one JSON line a step."""
from __future__ import annotations

import difflib
import json
import math
from collections.abc import Iterator

import numpy as np
from pydantic import ValidationError

from grn.policy import parse_genome
from models.registry import build_model
from plants import dispatch
from plants.kinds import ACTION_PATTERN, ACTION_PI_BITS, ACTION_PI_SERIES, STATUS_FAILED, STATUS_GOAL, STATUS_TIMEOUT
from plants.registry import Task, build_task
from protocol.spec import parse_spec
from protocol.spec_errors import format_errors
from workers.evaluate import trace
from workers.rollout import observe

PLANT_NAMES = ("single-pole", "double-pole", "acrobot", "mountain-car", "pendulum", "pattern-1", "pattern-2",
               "pattern-3")


def plant_spec(name: str, options: dict[str, str]) -> tuple[dict, np.ndarray | None]:
    """Plant spec dict from a CLI name and KEY=VALUE options; returns (spec, explicit start or None)."""
    if name not in PLANT_NAMES:
        match = difflib.get_close_matches(name, PLANT_NAMES, n=1)
        raise ValueError(f"unknown plant {name!r}{f' (did you mean {match[0]}?)' if match else ''}; expected one of "
                         f"{', '.join(PLANT_NAMES)}")
    start = None
    opts = dict(options)
    if "start" in opts and "," in opts["start"]:
        start = np.array(numbers(opts.pop("start"), "--option start"))
    if name.startswith("pattern-"):
        spec = {"name": "pattern", "pattern": int(name[-1])}
    else:
        spec = {"name": name}
    for key, raw in opts.items():
        spec[key] = _value(raw)
    return spec, start


def numbers(text: str, what: str) -> list[float]:
    """Comma-separated finite numbers (``10,-10,10``); ValueError naming ``what`` and the bad item."""
    out = []
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        try:
            value = float(item)
        except ValueError:
            raise ValueError(f"{what}: {item!r} is not a number (expected comma-separated numbers such as "
                             f"10,-10,10)") from None
        if not math.isfinite(value):
            raise ValueError(f"{what}: {item!r} is not a finite number")
        out.append(value)
    if not out:
        raise ValueError(f"{what}: no numbers given (expected comma-separated numbers such as 10,-10,10)")
    return out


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
    """Step the plant with raw actions (force in N for poles, torque / push otherwise) through the compiled
    plant's own step and check (plants/dispatch.py), as the rollout does."""
    if task.action_mode in (ACTION_PATTERN, ACTION_PI_BITS, ACTION_PI_SERIES):
        raise ValueError("developmental tasks have no plant to drive; use --controller")
    state = (task.fixed_start if start is None else start).astype(np.float64).copy()
    if state.shape != task.fixed_start.shape:
        raise ValueError(f"start must have {task.fixed_start.shape[0]} values, got {state.shape[0]}")
    dim = state.shape[0]
    scratch = np.zeros((5, dim))
    obs = np.zeros(task.obs_spec.shape[0])
    kernel = dispatch.kernel_for(task.plant, task.params, dim)
    consts = dispatch.consts(kernel, task.params)
    for t, a in enumerate(actions):
        observe(state, task.obs_spec, obs)
        o = obs.tolist()
        dispatch.step(kernel, state, 0, float(a), consts, task.params, scratch)
        if not np.isfinite(state).all():
            yield {"step": t + 1, "state": state.tolist(), "observation": o, "action": float(a), "reward": None,
                   "done": True, "error": "non-finite plant state"}
            return
        status, reward = dispatch.check(task.plant, state, 0, dim, task.params)
        done = status != STATUS_TIMEOUT
        yield {"step": t + 1, "state": state.tolist(), "observation": o, "action": float(a), "reward": float(reward),
               "done": done}
        if done:
            return


def replay_controller(task: Task, genome_file: str, start: np.ndarray | None = None,
                      max_steps: int | None = None) -> Iterator[dict]:
    """Run a stored controller (``grn genome EXP`` output) and yield its steps."""
    model_spec, genome = load_controller(genome_file)
    model = build_model(model_spec, task.n_inputs, task.n_outputs, task.real_outputs)
    if genome.shape != (model.layout.size,):
        raise ValueError(f"--controller {genome_file}: the genome has {genome.size} values; this model on this "
                         f"plant needs {model.layout.size} (was it evolved on another plant?)")
    rows, _, steps, status = trace(task, model, genome, start, max_steps)
    dim = task.fixed_start.shape[0]
    n_obs = task.obs_spec.shape[0]
    for t, row in enumerate(rows):
        last = t == len(rows) - 1
        yield {"step": t + 1, "state": row[:dim].tolist(), "observation": row[dim:dim + n_obs].tolist(),
               "action": float(row[dim + n_obs]), "reward": float(row[dim + n_obs + 1]),
               "done": bool(last and status in (STATUS_FAILED, STATUS_GOAL))}


def load_controller(path: str):
    """(model spec, genome array) of a ``grn genome`` file; ValueError (or OSError) in one line naming the file."""
    what = f"--controller {path}"
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except FileNotFoundError:
        raise ValueError(f"{what}: no such file (write one with `grn genome EXPERIMENT > {path}`)") from None
    except IsADirectoryError:
        raise ValueError(f"{what}: is a directory, not a genome file") from None
    except UnicodeDecodeError:
        raise ValueError(f"{what}: not a text file (expected the JSON that `grn genome` prints)") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{what}: not JSON (line {exc.lineno}, column {exc.colno}: {exc.msg}); expected the "
                         f"output of `grn genome`") from None
    if not isinstance(data, dict) or not {"model", "genome"} <= data.keys():
        raise ValueError(f"{what}: expected a JSON object with \"model\" and \"genome\" (the output of `grn genome`)")
    try:
        model = parse_spec({"plant": {"name": "acrobot"}, "model": data["model"]}).model
    except ValidationError as exc:
        raise ValueError(format_errors(exc, what)[0]) from None
    genome = parse_genome(data["genome"], what)
    return model, genome
