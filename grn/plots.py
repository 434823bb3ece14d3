"""Thesis-style figures of a stored experiment (``grn plot EXP``), drawn as PNG files with matplotlib's Agg.

- ``<eid>-curves.png``: every run's best-so-far against evaluations (thin blue steps), the median over runs
  at each evaluation (bold red) and, dashed, the value at which a run succeeds (the plant's success rule:
  balanced ``success_steps``, every pattern activation or pi bit matched, the goal within ``max_steps``), with a
  legend, as Figs. 4.4, 6.6-6.10 and 7.1-7.18. Pole balancing plots the fitness on a log axis (when every value
  is positive; the patterns' few activations on a linear one); the goal tasks (acrobot, mountain car: fitness
  -(steps - 1)) plot the trajectory length 1 - fitness, log axis, lower is better.
- ``<eid>-acrobot.png``: the best run's final controller swinging the acrobot up (Fig. 6.11): the links every
  k-th step coloured by time (top) and the torque applied at each step (bottom).
- ``<eid>-mc-success.png``, ``<eid>-mc-length.png``: mountain car generalisation maps (Figs. 7.21, 7.22):
  percentage of runs whose final controller solved each of the 10 x 10 (position, velocity) start states,
  and the mean trajectory length of the successful ones.
- ``<eid>-generalisation.png``: histogram of the final controllers' scores on Whitley's 625 pole states.

matplotlib is imported only when a figure is drawn (it is the optional ``[plot]`` extra); figures are built by
:func:`grn.figures.figure` on their own Agg canvas, so pyplot's global state and backend are untouched.
:func:`curves_figure` returns the learning-curve figure itself, for inspection.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from grn.figures import figure, save_png
from plants import mountain_car
from plants.kinds import STATUS_GOAL
from plants.registry import build_task
from workers.evaluate import trace
from workers.setup import setup

__all__ = ["plot_experiment", "curve_matrix", "curves_figure", "success_threshold"]

GOAL_PLANTS = ("acrobot", "mountain-car")
POLE_PLANTS = ("single-pole", "double-pole")
ACROBOT_FIGURES = 60  # stick figures drawn in the top panel of the acrobot plot


def _title(spec) -> str:
    return spec.title or f"{spec.model.name.upper()} on {spec.plant.name}"


def curve_matrix(runs, transform=None) -> tuple[np.ndarray, np.ndarray]:
    """(evaluations int64[E], values float64[R, E]): each run's best-so-far at every evaluation where any
    run's best-so-far changes, plus the last evaluation of any run. Before a run's first entry the value is
    NaN; a run that stopped keeps its last value to the end. ``transform`` maps fitness to the plotted value."""
    curves = [np.asarray(r.curve, dtype=np.float64).reshape(-1, 2) for r in runs]
    end = max([r.evaluations for r in runs] + [int(c[-1, 0]) for c in curves if len(c)] + [0])
    xs = np.unique(np.concatenate([c[:, 0] for c in curves] + [np.array([0.0, float(end)])])).astype(np.int64)
    values = np.full((len(curves), xs.size), np.nan)
    for i, c in enumerate(curves):
        if not len(c):
            continue
        y = c[:, 1] if transform is None else transform(c[:, 1])
        k = np.searchsorted(c[:, 0], xs, side="right") - 1
        values[i] = np.where(k >= 0, y[np.maximum(k, 0)], np.nan)
    return xs, values


def _nanmedian_columns(values: np.ndarray) -> np.ndarray:
    out = np.full(values.shape[1], np.nan)
    have = ~np.isnan(values).all(axis=0)
    if have.any():
        out[have] = np.nanmedian(values[:, have], axis=0)
    return out


def success_threshold(spec) -> tuple[float, str] | None:
    """The curve plot's value at which a run succeeds (the rule of :meth:`plants.registry.Task.solved`, in the
    plotted units) and its legend label; None for a plant without success (the pi series is minimised)."""
    task = build_task(spec.plant)
    plant = spec.plant.name
    if plant in POLE_PLANTS:
        return float(task.max_steps), f"success: balanced {task.max_steps:,} steps"
    if plant in GOAL_PLANTS:  # plotted 1 - fitness = k for the goal at step k; never reached: max_steps + 1
        return float(task.max_steps), f"success: goal within {task.max_steps:,} steps"
    if plant == "pattern":
        return float(task.target.size), f"success: all {task.target.size} activations matched"
    if plant == "pi" and task.target.size:
        return float(task.target.size), f"success: all {task.target.size} bits of pi"
    if plant == "gymnasium" and math.isfinite(task.success_return):
        return float(task.success_return), f"success: mean return >= {task.success_return:g}"
    return None


def _ylabel(spec) -> str:
    plant = spec.plant.name
    if plant in GOAL_PLANTS:
        return "Trajectory length (time steps, lower is better)"
    if plant in POLE_PLANTS:
        return "Fitness (time steps balanced)"
    if plant == "pi":
        return "Fitness (correct bits of pi)" if spec.plant.mode == "binary" else "Fitness (minus the error |p - pi|)"
    if plant == "gymnasium":
        return f"Fitness (mean return of {spec.plant.episodes} episode{'s' if spec.plant.episodes > 1 else ''})"
    return "Fitness (matching activations)"


def curves_figure(spec, runs):
    """The learning-curve figure of ``runs`` (see the module docstring), or None when no run has a curve."""
    plant = spec.plant.name
    transform = (lambda f: 1.0 - f) if plant in GOAL_PLANTS else None
    runs = [r for r in runs if r.curve]
    if not runs:
        return None
    xs, values = curve_matrix(runs, transform)
    median = _nanmedian_columns(values)
    fig = figure((8, 5))
    ax = fig.add_subplot()
    for k, row in enumerate(values):
        ok = ~np.isnan(row)
        ax.step(xs[ok], row[ok], where="post", color="tab:blue", linewidth=0.6, alpha=0.7,
                label="each run's best so far" if k == 0 else None)
    ok = ~np.isnan(median)
    ax.step(xs[ok], median[ok], where="post", color="red", linewidth=2.5, label=f"median of {len(runs)} runs")
    threshold = success_threshold(spec)
    if threshold is not None:
        ax.axhline(threshold[0], color="black", linestyle="--", linewidth=1.2, label=threshold[1])
    shown = values[np.isfinite(values)]
    shown = np.append(shown, threshold[0]) if threshold is not None else shown
    # log axis for the pole and goal tasks (Fig. 6.6); a pattern's few matching activations read better linearly
    if plant not in ("pattern", "pi") and shown.size and (shown > 0).all():
        ax.set_yscale("log")
        if shown.max() < 100 * shown.min():  # under two decades: label the ticks as plain numbers
            from matplotlib.ticker import FuncFormatter
            plain = FuncFormatter(lambda v, _: f"{v:g}")
            ax.yaxis.set_major_formatter(plain)
            ax.yaxis.set_minor_formatter(plain)
    ax.set_xlim(0, max(int(xs[-1]), 1))
    ax.set_xlabel("Evaluations")
    ax.set_ylabel(_ylabel(spec))
    ax.set_title(_title(spec))
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(loc="best")
    return fig


def _plot_curves(spec, runs, path: Path) -> Path | None:
    fig = curves_figure(spec, runs)
    return None if fig is None else save_png(fig, path)


def _best_run(runs):
    return sorted(runs, key=lambda r: (-r.best_fitness, r.run))[0]


def _plot_acrobot(spec, runs, path: Path) -> Path | None:
    import matplotlib
    from matplotlib import cm
    from matplotlib.collections import LineCollection
    from matplotlib.colors import Normalize

    runs = [r for r in runs if r.final_genome]
    if not runs:
        return None
    best = _best_run(runs)
    task, model = setup(spec)
    rows, fitness, steps, status = trace(task, model, np.asarray(best.final_genome, dtype=np.float64))
    # row t is the state after control step t + 1; prepend the start state (t = 0)
    states = np.vstack([task.fixed_start[None, :4], rows[:, :4]])
    torque = rows[:, task.fixed_start.shape[0] + task.obs_spec.shape[0]]
    n = states.shape[0]
    k = max(1, math.ceil(n / ACROBOT_FIGURES))
    shown = np.unique(np.append(np.arange(0, n, k), n - 1))
    t1, t2 = states[shown, 0], states[shown, 1]
    elbow = np.stack([np.sin(t1), -np.cos(t1)], axis=1)
    tip = elbow + np.stack([np.sin(t1 + t2), -np.cos(t1 + t2)], axis=1)
    norm = Normalize(0, max(n - 1, 1))
    cmap = matplotlib.colormaps["viridis"]

    fig = figure((8, 9))
    top, bottom = fig.subplots(2, 1, gridspec_kw={"height_ratios": [3, 1]})
    segs = np.concatenate([np.stack([np.zeros_like(elbow), elbow], axis=1),
                           np.stack([elbow, tip], axis=1)])
    colours = cmap(norm(np.concatenate([shown, shown])))
    top.add_collection(LineCollection(segs, colors=colours, linewidths=1.2, alpha=0.85))
    top.scatter(tip[:, 0], tip[:, 1], c=shown, cmap=cmap, norm=norm, s=8, zorder=3)
    top.axhline(1.0, color="grey", linestyle="--", linewidth=1, label="goal: tip 1 m above the bar")
    top.plot([-0.25, 0.25], [0, 0], color="black", linewidth=3)
    top.plot([0], [0], "ko", markersize=4)
    top.set_xlim(-2.2, 2.2)
    top.set_ylim(-2.2, 2.2)
    top.set_aspect("equal")
    top.set_xlabel("x (m)")
    top.set_ylabel("y (m)")
    outcome = f"goal after {steps} steps" if status == STATUS_GOAL else f"no swing-up in {steps} steps"
    top.set_title(f"{_title(spec)}\nrun {best.run} final controller: {outcome} (links every {k} steps)")
    top.legend(loc="lower right", fontsize=8)
    bar = fig.colorbar(cm.ScalarMappable(norm=norm, cmap=cmap), ax=top, fraction=0.046, pad=0.04)
    bar.set_label("time step")
    steps_axis = np.arange(1, torque.size + 1)
    bottom.step(steps_axis, torque, where="post", color="black", linewidth=1)
    bottom.set_xlim(0, max(torque.size, 1))
    bottom.set_ylim(-1.3, 1.3)
    bottom.set_yticks([-1, 0, 1])
    bottom.set_xlabel("Time step")
    bottom.set_ylabel("Torque (N m)")
    bottom.grid(True, alpha=0.3)
    return save_png(fig, path)


def _mc_axes(ax, xs, vs):
    ax.set_xticks(range(len(xs)))
    ax.set_xticklabels([f"{x:.3f}" for x in xs], rotation=45, ha="right")
    ax.set_yticks(range(len(vs)))
    ax.set_yticklabels([f"{v:.4f}" for v in vs])
    ax.set_xlabel("Start position")
    ax.set_ylabel("Start velocity")


def _mc_map(spec, matrix, xs, vs, title, label, cmap, fmt, path: Path, vmin=None, vmax=None) -> Path:
    import matplotlib
    fig = figure((8, 7))
    ax = fig.add_subplot()
    cm_ = matplotlib.colormaps[cmap].with_extremes(bad="tab:red")
    masked = np.ma.masked_invalid(matrix)
    # rows: velocity, increasing downwards (the thesis's bottom-right corner is near the goal, moving towards it)
    im = ax.imshow(masked, cmap=cm_, vmin=vmin, vmax=vmax, origin="upper", aspect="equal")
    lo, hi = im.norm.vmin, im.norm.vmax
    for j in range(matrix.shape[0]):
        for i in range(matrix.shape[1]):
            v = matrix[j, i]
            if np.isnan(v):
                ax.text(i, j, "-", ha="center", va="center", fontsize=7, color="white")
                continue
            level = (v - lo) / (hi - lo) if hi > lo else 0.5
            shade = cm_(level)
            luminance = 0.299 * shade[0] + 0.587 * shade[1] + 0.114 * shade[2]
            ax.text(i, j, fmt(v), ha="center", va="center", fontsize=7,
                    color="black" if luminance > 0.5 else "white")
    _mc_axes(ax, xs, vs)
    ax.set_title(f"{_title(spec)}\n{title}")
    bar = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    bar.set_label(label)
    return save_png(fig, path)


def _plot_mountain_car(spec, runs, eid: str, out_dir: Path) -> list[Path]:
    runs = [r for r in runs if r.generalisation and r.generalisation.get("solved")]
    if not runs:
        return []
    grid = mountain_car.grid_states()
    n = int(round(math.sqrt(grid.shape[0])))
    xs, vs = grid[::n, 0], grid[:n, 1]
    solved = np.array([r.generalisation["solved"] for r in runs], dtype=np.float64)      # [R, n*n]
    steps = np.array([r.generalisation["steps"] for r in runs], dtype=np.float64)
    # position-major grid: index i * n + j is (xs[i], vs[j]); the maps have velocity rows, position columns
    success = 100.0 * solved.mean(axis=0).reshape(n, n).T
    with np.errstate(invalid="ignore"):
        length = (np.where(solved > 0, steps, 0).sum(axis=0) / solved.sum(axis=0)).reshape(n, n).T
    out = [_mc_map(spec, success, xs, vs, f"runs whose final controller reaches the goal (% of {len(runs)})",
                   "runs solving the start state (%)", "gray", lambda v: f"{v:.0f}",
                   out_dir / f"{eid}-mc-success.png", vmin=0, vmax=100)]
    out.append(_mc_map(spec, length, xs, vs, "mean trajectory length of the successful final controllers",
                       "mean trajectory length (time steps; red: never solved)", "gray_r",
                       lambda v: f"{v:.0f}", out_dir / f"{eid}-mc-length.png"))
    return out


def _plot_generalisation(spec, runs, path: Path) -> Path | None:
    runs = [r for r in runs if r.generalisation]
    if not runs:
        return None
    scores = np.array([r.generalisation["score"] for r in runs], dtype=np.float64)
    states = int(runs[0].generalisation.get("states", 625))
    fig = figure((8, 5))
    ax = fig.add_subplot()
    ax.hist(scores, bins=np.linspace(0, states, 26), color="tab:blue", edgecolor="black")
    ax.axvline(float(np.mean(scores)), color="red", linewidth=2, label=f"mean {np.mean(scores):.1f}")
    ax.axvline(float(np.median(scores)), color="red", linestyle="--", linewidth=2,
               label=f"median {np.median(scores):.0f}")
    ax.set_xlim(0, states)
    ax.set_xlabel(f"Generalisation score (start states balanced for 1,000 steps, of {states})")
    ax.set_ylabel("Runs")
    ax.set_title(f"{_title(spec)}\nfinal controllers' generalisation scores ({len(runs)} runs)")
    ax.legend(loc="best")
    return save_png(fig, path)


def plot_experiment(store, eid: str, out_dir: Path) -> list[Path]:
    """Draw the stored experiment's figures into ``out_dir`` (created if needed); returns the files written.
    Raises KeyError for an unknown experiment, ImportError without matplotlib."""
    import matplotlib  # noqa: F401  (ImportError here: the [plot] extra is missing)

    spec = store.spec(eid)
    runs = store.runs(eid)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files: list[Path | None] = [_plot_curves(spec, runs, out_dir / f"{eid}-curves.png")]
    plant = spec.plant.name
    if plant == "acrobot":
        files.append(_plot_acrobot(spec, runs, out_dir / f"{eid}-acrobot.png"))
    elif plant == "mountain-car":
        files.extend(_plot_mountain_car(spec, runs, eid, out_dir))
    elif plant in POLE_PLANTS:
        files.append(_plot_generalisation(spec, runs, out_dir / f"{eid}-generalisation.png"))
    return [f for f in files if f is not None]
