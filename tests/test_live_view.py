"""The live view: totals from the coordinator's status (so it agrees with `grn status`), rows from Progress,
80 columns, plain lines when not on a terminal."""
from __future__ import annotations

import io

from rich.console import Console

from grn.live_view import ExperimentView, duration
from protocol.messages import Event, ExperimentStatus, Progress


def _status(**kw) -> ExperimentStatus:
    base = dict(experiment="exp-1", title="t", state="running", runs=50, runs_done=12, solved=7,
                evaluations=120_000, evaluations_left=380_000, budget=10_000, workers=2)
    return ExperimentStatus(**{**base, **kw})


def test_summary_line_takes_the_status_counts_and_bounds_the_eta_by_the_budgets_left():
    view = ExperimentView("exp-1", Console(file=io.StringIO()), plain=False)
    view.on_message(Progress(experiment="exp-1", run=3, generation=4, evaluations=900, best_fitness=12.0,
                             solved=True))   # a solved run in progress does not change the status's counts
    view.on_status(_status(evaluations=100_000))
    view._samples[0] = (view._samples[0][0] - 10.0, 100_000)   # ten seconds earlier
    view.on_status(_status(evaluations=120_000))
    assert abs(view.rate() - 2_000) < 10
    line = view.summary_line()
    assert line.startswith("runs 12/50 done, 7 solved | evals 120.0k/500.0k | 2.0k/s | ETA <= ")
    assert line.endswith(duration(380_000 / view.rate()))
    assert len(line) <= 80


def test_the_view_fits_80_columns_and_shows_budget_progress_per_run():
    out = io.StringIO()
    console = Console(file=out, width=80, force_terminal=True, color_system=None)
    view = ExperimentView("table-6-2-imro-double-pole-572af197", console, plain=False)
    view.on_status(_status())
    for run in range(15):
        view.on_message(Progress(experiment="exp-1", run=run, generation=run, evaluations=100 * run,
                                 best_fitness=-float("inf") if run == 0 else 1234.5678 * run, solved=run % 2 == 1))
    console.print(view.renderable())
    lines = out.getvalue().splitlines()
    assert all(len(line) <= 80 for line in lines)
    assert "1,400 / 10,000" in out.getvalue()           # the last run's evaluations against the budget
    assert sum("yes" in line for line in lines) == 5    # the 10 latest rows (5..14), the odd ones solved


def test_plain_mode_prints_a_line_per_finished_run_and_a_summary_at_most_every_period():
    out = io.StringIO()
    view = ExperimentView("exp-1", Console(file=out, width=200), plain=True, every_s=3600)
    view.on_message(Event(experiment="exp-1", kind="run_done", run=4,
                          data={"solved": True, "evaluations": 321, "best_fitness": 100000.0}))
    view.on_status(_status())
    # the best fitness printed as a local run prints it (100000, not the JSON float's 100000.0)
    assert out.getvalue().splitlines() == ["run 4 done: solved=True evaluations=321 best=100000"]
    view.every_s = 0.0
    view.on_status(_status(runs_done=13))
    assert out.getvalue().splitlines()[-1].startswith("runs 13/50 done, 7 solved")
