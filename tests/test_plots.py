"""grn.plots: small real experiments (single pole, acrobot, mountain car with its generalisation grid) are run,
stored and drawn; every figure is written as a PNG, `grn plot` prints the same files, and what each figure plots
(its lines' data, its images' arrays, its bars) is checked against the stored runs through matplotlib's objects."""
from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from coordinator.experiment import RunResult  # noqa: E402
from coordinator.local import run_experiment  # noqa: E402
from coordinator.store import Store  # noqa: E402
from grn import plots  # noqa: E402
from grn.figures import save_png  # noqa: E402
from grn.plots import curve_matrix, curves_figure, plot_experiment, success_threshold  # noqa: E402
from plants import mountain_car  # noqa: E402
from protocol.spec import parse_spec  # noqa: E402
from workers.evaluate import trace  # noqa: E402
from workers.setup import setup  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

SPECS = {
    "pole": {"title": "test IMRO single pole", "runs": 3, "seed": 1,
             "plant": {"name": "single-pole"}, "model": {"name": "imro"}, "search": {"name": "alps"},
             "budget": {"evaluations": 2000}},
    "acrobot": {"title": "test IMRO acrobot", "runs": 2, "seed": 1,
                "plant": {"name": "acrobot"}, "model": {"name": "imro"}, "search": {"name": "alps"},
                "budget": {"evaluations": 60, "stop_at_success": False}},
    "mc": {"title": "test IMRO mountain car", "runs": 2, "seed": 1,
           "plant": {"name": "mountain-car", "generalisation": True}, "model": {"name": "imro"},
           "search": {"name": "alps"}, "budget": {"evaluations": 50, "stop_at_success": False}},
}
EXPECTED = {"pole": ["curves"], "acrobot": ["curves", "acrobot"], "mc": ["curves", "mc-success", "mc-length"]}


@pytest.fixture(scope="module")
def experiments(tmp_path_factory):
    db = tmp_path_factory.mktemp("plots") / "db.sqlite"
    store = Store(db)
    ids = {}
    for key, data in SPECS.items():
        eid, runs = run_experiment(parse_spec(data), store, jobs=1)
        assert len(runs) == data["runs"]
        ids[key] = eid
    yield db, store, ids
    store.close()


def _check_png(path: Path) -> None:
    """A PNG file of a figure's size (what it shows is checked on the figure itself)."""
    import matplotlib.image as mpimg
    assert path.is_file(), path
    assert path.read_bytes()[:8] == PNG_SIGNATURE, path
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100, (path, img.shape)


@pytest.fixture
def drawn(monkeypatch) -> dict:
    """The figures grn.plots saves, by file name (each still written by the real save_png)."""
    figures = {}

    def record(fig, path):
        figures[Path(path).name] = fig
        return save_png(fig, path)
    monkeypatch.setattr(plots, "save_png", record)
    return figures


def _check_curves(fig, spec, runs) -> None:
    """One step line per run through its stored curve, ending at its best; the median line over them."""
    goal = spec.plant.name in plots.GOAL_PLANTS
    plotted = (lambda f: 1.0 - f) if goal else (lambda f: f)
    steps = [line for line in fig.axes[0].get_lines() if line.get_drawstyle() == "steps-post"]
    assert len(steps) == len(runs) + 1
    xs, values = curve_matrix(runs, (lambda f: 1.0 - f) if goal else None)
    for line, run in zip(steps, runs):
        x, y = np.asarray(line.get_xdata()), np.asarray(line.get_ydata())
        for evaluation, fitness in run.curve:       # the line passes through every stored improvement
            assert y[np.searchsorted(x, evaluation)] == plotted(fitness), (run.run, evaluation)
        assert y[-1] == plotted(run.best_fitness) and x[-1] == xs[-1]
        assert (np.diff(y) <= 0).all() if goal else (np.diff(y) >= 0).all()
    median = steps[-1]
    have = ~np.isnan(values).all(axis=0)
    np.testing.assert_array_equal(median.get_xdata(), xs[have])
    np.testing.assert_array_equal(median.get_ydata(), np.nanmedian(values[:, have], axis=0))


def _check_acrobot(fig, spec, runs) -> None:
    """The best final controller's torques (bottom) and tip positions (top) are those of its replay."""
    best = sorted(runs, key=lambda r: (-r.best_fitness, r.run))[0]
    task, model = setup(spec)
    rows, _, steps, _ = trace(task, model, np.asarray(best.final_genome, dtype=np.float64))
    torque = rows[:, task.fixed_start.shape[0] + task.obs_spec.shape[0]]
    top, bottom = fig.axes[0], fig.axes[1]
    (line,) = bottom.get_lines()
    np.testing.assert_array_equal(line.get_ydata(), torque)
    np.testing.assert_array_equal(line.get_xdata(), np.arange(1, steps + 1))
    t1, t2 = rows[-1, 0], rows[-1, 1]
    tips = top.collections[1].get_offsets()
    np.testing.assert_allclose(tips[0], [0.0, -2.0], atol=1e-12)        # hanging down at the start
    np.testing.assert_allclose(tips[-1], [math.sin(t1) + math.sin(t1 + t2), -math.cos(t1) - math.cos(t1 + t2)],
                               rtol=1e-12, atol=1e-12)


def _check_mountain_car(figures: dict, eid: str, runs) -> None:
    """The maps' cells, computed here cell by cell from the stored grids: velocity rows, position columns."""
    grid = mountain_car.grid_states()
    n = int(round(math.sqrt(grid.shape[0])))
    solved = [r.generalisation["solved"] for r in runs]
    steps = [r.generalisation["steps"] for r in runs]
    success = figures[f"{eid}-mc-success.png"].axes[0].images[0].get_array()
    length = figures[f"{eid}-mc-length.png"].axes[0].images[0].get_array()
    assert success.shape == length.shape == (n, n)
    for i in range(n):              # position
        for j in range(n):          # velocity
            k = i * n + j
            assert grid[k, 0] == grid[i * n, 0] and grid[k, 1] == grid[j, 1]
            assert success[j, i] == pytest.approx(100.0 * sum(s[k] for s in solved) / len(runs))
            solvers = [st[k] for s, st in zip(solved, steps) if s[k]]
            if solvers:
                assert length[j, i] == pytest.approx(sum(solvers) / len(solvers))
            else:
                assert np.ma.is_masked(length[j, i])


@pytest.mark.parametrize("key", list(SPECS))
def test_plot_experiment_draws_the_stored_runs(experiments, tmp_path, drawn, key):
    _, store, ids = experiments
    eid = ids[key]
    files = plot_experiment(store, eid, tmp_path / "figs")
    assert [Path(f).name for f in files] == [f"{eid}-{suffix}.png" for suffix in EXPECTED[key]]
    for f in files:
        _check_png(Path(f))
    spec, runs = store.spec(eid), store.runs(eid)
    _check_curves(drawn[f"{eid}-curves.png"], spec, runs)
    if key == "acrobot":
        _check_acrobot(drawn[f"{eid}-acrobot.png"], spec, runs)
    if key == "mc":
        _check_mountain_car(drawn, eid, runs)


THRESHOLDS = {"pole": (100_000.0, "success: balanced 100,000 steps"),
              "acrobot": (4000.0, "success: goal within 4,000 steps"),
              "mc": (1000.0, "success: goal within 1,000 steps")}


def _threshold_lines(ax) -> list[float]:
    """The y of every horizontal line spanning the axes (axhline: x from 0 to 1 in axes coordinates)."""
    return [float(line.get_ydata()[0]) for line in ax.get_lines()
            if list(line.get_xdata()) == [0, 1] and len(set(line.get_ydata())) == 1
            and line.get_transform() == ax.get_yaxis_transform()]


@pytest.mark.parametrize("key", list(SPECS))
def test_the_curves_have_a_legend_and_the_success_line(experiments, key):
    _, store, ids = experiments
    spec, runs = store.spec(ids[key]), store.runs(ids[key])
    ax = curves_figure(spec, runs).axes[0]
    value, label = THRESHOLDS[key]
    assert success_threshold(spec) == (value, label)
    assert _threshold_lines(ax) == [value]
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert legend == ["each run's best so far", f"median of {len(runs)} runs", label]
    low, high = ax.get_ylim()
    assert low < value < high or value == high      # the line is inside the drawn range


def _hand_made(plant: dict) -> tuple:
    spec = parse_spec({"title": "hand-made", "runs": 2, "plant": plant, "model": {"name": "fgrn"},
                       "search": {"name": "fga"}})
    runs = [RunResult(run=k, solved=False, evaluations_to_success=None, evaluations=50, best_fitness=-0.5,
                      best_steps=0, curve=[(1, -3.0 + k), (20, -0.5)]) for k in range(2)]
    return spec, runs


def test_a_pattern_succeeds_at_all_its_activations_and_the_pi_series_never():
    from plants.patterns import target
    spec, runs = _hand_made({"name": "pattern", "pattern": 2})
    ax = curves_figure(spec, runs).axes[0]
    assert _threshold_lines(ax) == [float(target(2).size)]
    spec, runs = _hand_made({"name": "pi", "mode": "series"})
    assert success_threshold(spec) is None
    ax = curves_figure(spec, runs).axes[0]
    assert _threshold_lines(ax) == [] and len(ax.get_legend().get_texts()) == 2
    spec, _ = _hand_made({"name": "pi", "mode": "binary"})
    assert success_threshold(spec) == (float(spec.plant.iterations), f"success: all {spec.plant.iterations} bits of pi")


def test_pole_generalisation_histogram(tmp_path, drawn):
    """A pole experiment with Whitley's grid gets the score histogram (runs built by hand: a random-start
    run to success takes too long for a unit test)."""
    spec = parse_spec({"title": "hand-made SPB generalisation", "runs": 3,
                       "plant": {"name": "single-pole", "start": "random", "generalisation": True},
                       "model": {"name": "imro"}})
    store = Store(tmp_path / "db.sqlite")
    eid = store.begin(spec)
    for run, score in enumerate((120, 300, 611)):
        store.add_run(eid, RunResult(run=run, solved=True, evaluations_to_success=40 + run, evaluations=40 + run,
                                     best_fitness=120_000.0, best_steps=120_000,
                                     curve=[(1, 5.0), (10 + run, 800.0), (40 + run, 120_000.0)],
                                     final_genome=[0.0], final_is_success=True,
                                     generalisation={"score": score, "states": 625, "solved": [], "steps": []}))
    store.finish(eid)
    files = plot_experiment(store, eid, tmp_path / "figs")
    assert [f.name for f in files] == [f"{eid}-curves.png", f"{eid}-generalisation.png"]
    for f in files:
        _check_png(f)
    ax = drawn[f"{eid}-generalisation.png"].axes[0]
    heights = [p.get_height() for p in ax.patches]
    lefts = [p.get_x() for p in ax.patches]
    assert len(heights) == 25 and sum(heights) == 3      # 25 bins of 25 states; scores 120, 300, 611
    assert [lefts[k] for k, h in enumerate(heights) if h] == [100.0, 300.0, 600.0]
    mean, median = (line.get_xdata()[0] for line in ax.get_lines())
    assert mean == pytest.approx((120 + 300 + 611) / 3) and median == 300
    store.close()


def test_curve_matrix_holds_the_last_value_and_median():
    runs = [RunResult(run=0, solved=False, evaluations_to_success=None, evaluations=5, best_fitness=3.0,
                      best_steps=3, curve=[(1, 1.0), (3, 3.0)]),
            RunResult(run=1, solved=False, evaluations_to_success=None, evaluations=8, best_fitness=9.0,
                      best_steps=9, curve=[(2, 2.0), (8, 9.0)])]
    xs, values = curve_matrix(runs)
    assert xs.tolist() == [0, 1, 2, 3, 8]
    assert np.isnan(values[0, 0]) and values[0].tolist()[1:] == [1.0, 1.0, 3.0, 3.0]  # kept to the end
    assert np.isnan(values[1, :2]).all() and values[1, 2:].tolist() == [2.0, 2.0, 9.0]
    xs, values = curve_matrix(runs, lambda f: 1 - f)
    assert values[1, -1] == -8.0


def test_cli_plot_prints_the_files(experiments, tmp_path):
    db, _, ids = experiments
    out = tmp_path / "cli"
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, "-m", "grn.cli", "--db", str(db), "plot", ids["mc"], "--out", str(out)],
                          capture_output=True, text=True, cwd=ROOT, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    printed = [Path(line) for line in proc.stdout.splitlines() if line.strip()]
    assert [p.name for p in printed] == [f"{ids['mc']}-{s}.png" for s in EXPECTED["mc"]]
    for p in printed:
        _check_png(p)


def test_cli_plot_draws_the_latest_experiment_by_default(experiments, tmp_path, capsys):
    from grn.cli import main
    db, store, ids = experiments
    latest = store.latest()
    assert latest == ids["mc"]                       # the fixture stores mountain car last
    assert main(["--db", str(db), "plot", "--out", str(tmp_path)]) == 0
    assert [Path(line).name for line in capsys.readouterr().out.split()] == [
        f"{latest}-{s}.png" for s in EXPECTED["mc"]]


def test_cli_plot_without_a_database_creates_none(tmp_path, capsys):
    from grn.cli import main
    assert main(["--db", str(tmp_path / "none.sqlite"), "plot", "--out", str(tmp_path / "figs")]) == 2
    assert capsys.readouterr().err.startswith(f"no results database at {tmp_path / 'none.sqlite'}")
    assert not (tmp_path / "none.sqlite").exists() and not (tmp_path / "figs").exists()


def test_cli_plot_unknown_experiment_fails(experiments, tmp_path):
    db, _, _ = experiments
    proc = subprocess.run([sys.executable, "-m", "grn.cli", "--db", str(db), "plot", "no-such-exp",
                           "--out", str(tmp_path)], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 2
    assert "no-such-exp" in proc.stderr


def test_a_gymnasium_plant_succeeds_at_its_success_return():
    spec, runs = _hand_made({"name": "gymnasium", "id": "CartPole-v1", "episodes": 3,
                             "obs_scale": [0, 3, 0, 3]})
    assert success_threshold(spec) == (475.0, "success: mean return >= 475")   # CartPole-v1's reward_threshold
    ax = curves_figure(spec, runs).axes[0]
    assert _threshold_lines(ax) == [475.0] and ax.get_ylabel() == "Fitness (mean return of 3 episodes)"
    spec, _ = _hand_made({"name": "gymnasium", "id": "CartPole-v1", "obs_scale": [0, 3, 0, 3],
                          "success_return": 200})
    assert success_threshold(spec) == (200.0, "success: mean return >= 200")
