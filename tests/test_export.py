"""`grn export`: small real experiments are run and stored, exported as CSV, read back and held equal to the
store's runs and curves; a missing database is refused without being created."""
from __future__ import annotations

import csv
import io
import json

import pytest

from coordinator.store import Store
from grn.cli import main

POLE = """title = "export pole"
runs = 3
seed = 1
[plant]
name = "single-pole"
[model]
name = "imro"
[budget]
evaluations = 300
"""
MOUNTAIN_CAR = """title = "export mountain car"
runs = 2
seed = 1
[plant]
name = "mountain-car"
generalisation = true
[model]
name = "imro"
[budget]
evaluations = 40
stop_at_success = false
"""


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """(db, [pole id, mountain car id]): each run by `grn run --workers 0`, the mountain car one stored last."""
    tmp = tmp_path_factory.mktemp("export")
    db, ids = str(tmp / "e.sqlite"), []
    for name, text in (("pole", POLE), ("mc", MOUNTAIN_CAR)):
        (tmp / f"{name}.toml").write_text(text)
        out = io.StringIO()
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr("sys.stdout", out)
            assert main(["--db", db, "run", str(tmp / f"{name}.toml"), "--workers", "0", "--jobs", "1",
                         "--json"]) == 0
        ids.append(json.loads(out.getvalue())["experiment"])
    return db, ids


def _read(text: str) -> list[dict]:
    return list(csv.DictReader(io.StringIO(text)))


def _value(text: str):
    return None if text == "" else {"true": True, "false": False}.get(text, text)


def test_the_runs_table_holds_the_stored_runs(stored, capsys):
    db, (pole, mc) = stored
    assert main(["--db", db, "export", pole, mc, "--csv"]) == 0
    text = capsys.readouterr().out
    header = text.splitlines()[0].split(",")
    assert header == ["experiment", "run", "solved", "evaluations_to_success", "evaluations", "best_fitness",
                      "best_steps", "void_evaluations", "final_is_success", "generalisation_score",
                      "generalisation_states", "generalisation_mean_length"]
    rows = _read(text)
    store = Store.open_existing(db)
    expected = [(eid, r) for eid in (pole, mc) for r in store.runs(eid)]
    assert len(rows) == len(expected) == 5
    for row, (eid, r) in zip(rows, expected):
        assert row["experiment"] == eid and int(row["run"]) == r.run
        assert _value(row["solved"]) is r.solved and _value(row["final_is_success"]) is r.final_is_success
        ets = _value(row["evaluations_to_success"])
        assert (None if ets is None else int(ets)) == r.evaluations_to_success
        assert int(row["evaluations"]) == r.evaluations and int(row["best_steps"]) == r.best_steps
        assert float(row["best_fitness"]) == r.best_fitness            # exactly: floats are written as repr()
        assert int(row["void_evaluations"]) == r.void_evaluations
        gen = r.generalisation or {}
        assert _value(row["generalisation_score"]) == (str(gen["score"]) if gen else None)
        assert _value(row["generalisation_states"]) == (str(gen["states"]) if gen else None)
        mean_length = _value(row["generalisation_mean_length"])
        assert (None if mean_length is None else float(mean_length)) == gen.get("mean_length")
    assert all(r.generalisation["states"] == 100 for r in store.runs(mc))
    store.close()


def test_the_curves_table_holds_every_point_of_every_curve(stored, tmp_path, capsys):
    db, (pole, mc) = stored
    out = tmp_path / "curves.csv"
    assert main(["--db", db, "export", "--curves", "--out", str(out)]) == 0   # the latest: mountain car
    assert capsys.readouterr().out == ""
    rows = _read(out.read_text())
    assert list(rows[0]) == ["experiment", "run", "evaluation", "best_fitness"]
    store = Store.open_existing(db)
    points = [(mc, r.run, e, f) for r in store.runs(mc) for e, f in r.curve]
    store.close()
    assert len(points) > 2
    assert [(r["experiment"], int(r["run"]), int(r["evaluation"]), float(r["best_fitness"])) for r in rows] == points


def test_a_missing_database_is_refused_and_not_created(tmp_path, capsys):
    db = tmp_path / "sub" / "none.sqlite"
    assert main(["--db", str(db), "export"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"no results database at {db} (run an experiment first") and err.count("\n") == 1
    assert not db.exists() and not db.parent.exists()


def test_an_unknown_experiment_is_named(stored, capsys):
    db, _ = stored
    assert main(["--db", db, "export", "no-such-experiment"]) == 2
    out = capsys.readouterr()
    assert out.out == "" and "no-such-experiment" in out.err and out.err.count("\n") == 1
