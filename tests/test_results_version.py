"""Results versions in the store: every run and checkpoint records its code's version; databases from before
versions read as version 0; --resume (run, sweep, reproduce, a coordinator), reproduce --stored and the reuse of
runs stored under another run count refuse other versions; compare warns; list shows them."""
from __future__ import annotations

import argparse
import json
import sqlite3
import time

import pytest

from coordinator.experiment import RunDriver
from coordinator.local import run_experiment, run_experiments
from coordinator.service import Coordinator
from coordinator.store import ResultsVersionError, Store, dumps_state, experiment_id
from grn.bus_batch import run_specs_on_bus, stored_elsewhere
from grn.cli import main
from grn.local_bus import free_port
from grn.reproduce import row_spec
from grn.thesis_tables import ROWS
from protocol.bus import BusOptions
from protocol.codec import encode
from protocol.messages import ErrorReply, SubmitReply, SubmitRequest
from protocol.results_version import RESULTS_VERSION, UNRECORDED
from protocol.spec import parse_spec
from workers.evaluate import evaluate

BASE = {"seed": 5, "plant": {"name": "pattern", "pattern": 1}, "model": {"name": "imro"},
        "budget": {"evaluations": 150}}
NEWER = RESULTS_VERSION + 1

# the store as code without results versions created it, and that code's insert of a run
OLD_SCHEMA = """
CREATE TABLE experiments (
    id TEXT PRIMARY KEY, spec TEXT NOT NULL, created REAL NOT NULL, status TEXT NOT NULL, finished REAL);
CREATE TABLE runs (
    experiment TEXT NOT NULL REFERENCES experiments(id), run INTEGER NOT NULL, solved INTEGER NOT NULL,
    evaluations_to_success INTEGER, evaluations INTEGER NOT NULL, best_fitness REAL NOT NULL,
    best_steps INTEGER NOT NULL, curve TEXT NOT NULL, final_genome TEXT NOT NULL, final_is_success INTEGER,
    generalisation TEXT, void_evaluations INTEGER NOT NULL DEFAULT 0, PRIMARY KEY (experiment, run));
CREATE TABLE checkpoints (
    experiment TEXT NOT NULL, run INTEGER NOT NULL, state TEXT NOT NULL, PRIMARY KEY (experiment, run));
"""
OLD_INSERT_RUN = "INSERT OR REPLACE INTO runs VALUES (?,?,?,?,?,?,?,?,?,?,?,?)"


def _spec(runs: int = 2, **over):
    return parse_spec({**BASE, "runs": runs, **over})


def _old_row(eid: str, run: int) -> tuple:
    return (eid, run, 0, None, 150, 7.0, 5, "[[1, 7.0]]", "[0.5]", 0, None, 0)


def _mark(db, eid: str, version: int) -> None:
    """Make ``eid``'s stored runs another results version's (0: no version row, as older code leaves them)."""
    con = sqlite3.connect(db)
    with con:
        if version == UNRECORDED:
            con.execute("DELETE FROM run_versions WHERE experiment = ?", (eid,))
        else:
            con.execute("UPDATE run_versions SET version = ? WHERE experiment = ?", (version, eid))
    con.close()


def _tables(db) -> set[str]:
    con = sqlite3.connect(db)
    try:
        return {r[0] for r in con.execute("SELECT name FROM sqlite_master")}
    finally:
        con.close()


# ---- the store ----------------------------------------------------------------------------------------------
def test_every_stored_run_and_checkpoint_records_this_codes_version(tmp_path):
    store = Store(tmp_path / "v.sqlite")
    spec = _spec()
    eid, runs = run_experiment(spec, store, jobs=1)
    assert store.run_versions(eid) == {0: RESULTS_VERSION, 1: RESULTS_VERSION}
    assert store.versions(eid) == [RESULTS_VERSION] and store.results_version(eid) == RESULTS_VERSION
    driver = RunDriver(spec, 1)
    driver.deliver(evaluate(driver.task, driver.model, *_request(driver)).fitness)
    store.save_checkpoint(eid, 1, driver.state())
    assert store.checkpoint_versions(eid) == {1: RESULTS_VERSION}
    state = store.checkpoints(eid)[1]
    assert "results_version" not in state and RunDriver.restore(spec, state).used == driver.used
    assert store.mixing(eid) is None
    store.check_resumable(eid)       # nothing of other code: no refusal


def _request(driver: RunDriver) -> tuple:
    req = driver.request()
    return req.genomes, req.starts, req.seeds


def test_a_database_from_before_versions_reads_as_version_0_and_gains_the_table_only_when_written(tmp_path):
    db = tmp_path / "old.sqlite"
    spec = _spec()
    eid = experiment_id(spec)
    con = sqlite3.connect(db)
    con.executescript(OLD_SCHEMA)
    with con:
        con.execute("INSERT INTO experiments VALUES (?, ?, ?, 'done', ?)", (eid, spec.model_dump_json(), 1.0, 2.0))
        con.execute(OLD_INSERT_RUN, _old_row(eid, 0))
        con.execute(OLD_INSERT_RUN, _old_row(eid, 1))
    con.close()
    reader = Store.open_existing(db)
    assert reader.run_versions(eid) == {0: UNRECORDED, 1: UNRECORDED} and reader.versions(eid) == [UNRECORDED]
    assert reader.overview()[0]["results_versions"] == [UNRECORDED]
    reader.close()
    assert "run_versions" not in _tables(db)                  # reading wrote nothing
    store = Store(db)                                          # a writer migrates: a table added, none altered
    assert {"run_versions", "run_stored_unversioned", "run_deleted"} <= _tables(db)
    assert store.run_versions(eid) == {0: UNRECORDED, 1: UNRECORDED}
    with pytest.raises(ResultsVersionError) as refused:
        store.check_resumable(eid)
    assert str(refused.value) == (f"{eid}: 2 runs stored by results version 0 (unrecorded), this code is version "
                                  f"{RESULTS_VERSION}; re-run without --resume (or with another --db)")


def test_code_without_versions_writing_after_the_migration_leaves_its_runs_unrecorded(tmp_path):
    """Older code still writes its runs (same column count); the run it replaces loses this code's version."""
    db = tmp_path / "both.sqlite"
    store = Store(db)
    eid, _ = run_experiment(_spec(), store, jobs=1)
    con = sqlite3.connect(db)
    with con:
        con.execute(OLD_INSERT_RUN, _old_row(eid, 1))           # older code replaces run 1
    con.close()
    assert store.run_versions(eid) == {0: RESULTS_VERSION, 1: UNRECORDED}
    assert store.results_version(eid) is None and store.versions(eid) == [UNRECORDED, RESULTS_VERSION]
    with store.db:
        store.db.execute("DELETE FROM runs WHERE experiment = ?", (eid,))
    assert store.db.execute("SELECT COUNT(*) FROM run_versions").fetchone()[0] == 0   # deleted with its runs


def test_a_checkpoint_without_a_version_mark_is_unrecorded_and_refuses_a_resume(tmp_path):
    store = Store(tmp_path / "c.sqlite")
    spec = _spec()
    eid = store.begin(spec)
    driver = RunDriver(spec, 0)
    driver.deliver(evaluate(driver.task, driver.model, *_request(driver)).fitness)
    with store.db:      # as older code writes a checkpoint: the state alone
        store.db.execute("INSERT INTO checkpoints VALUES (?, ?, ?)", (eid, 0, dumps_state(driver.state())))
    assert store.checkpoint_versions(eid) == {0: UNRECORDED}
    assert store.mixing(eid) == (f"{eid}: 1 run checkpoint stored by results version 0 (unrecorded), this code is "
                                 f"version {RESULTS_VERSION}; re-run without --resume (or with another --db)")


# ---- resuming locally -----------------------------------------------------------------------------------------
def test_resume_refuses_runs_of_another_version_and_leaves_them_stored(tmp_path):
    db = tmp_path / "r.sqlite"
    store = Store(db)
    spec = _spec(3)
    eid, first = run_experiment(spec, store, jobs=1)
    with store.db:
        store.db.execute("DELETE FROM runs WHERE experiment = ? AND run = 2", (eid,))
    _mark(db, eid, NEWER)
    ran: list[int] = []
    with pytest.raises(ResultsVersionError, match=rf"^{eid}: 2 runs stored by results version {NEWER}, this code "
                                                  rf"is version {RESULTS_VERSION}; re-run without --resume"):
        run_experiment(spec, store, jobs=1, on_run=lambda r: ran.append(r.run), resume=True)
    assert ran == [] and store.run_versions(eid) == {0: NEWER, 1: NEWER}
    _, again = run_experiment(spec, store, jobs=1, on_run=lambda r: ran.append(r.run))     # without --resume
    assert ran == [0, 1, 2] and store.versions(eid) == [RESULTS_VERSION]
    assert [r.summary() for r in again] == [r.summary() for r in first]


def test_several_experiments_are_all_checked_before_any_runs(tmp_path):
    db = tmp_path / "s.sqlite"
    store = Store(db)
    ok, other = _spec(), _spec(seed=6)
    eid, _ = run_experiment(other, store, jobs=1)
    _mark(db, eid, UNRECORDED)
    with pytest.raises(ResultsVersionError, match=eid):
        next(run_experiments([ok, other], store, jobs=1, resume=True))
    assert store.status_of(experiment_id(ok)) is None         # the first was not even registered


def test_runs_stored_under_another_run_count_are_reused_only_from_this_version(tmp_path):
    db = tmp_path / "g.sqlite"
    store = Store(db)
    small_eid, _ = run_experiment(_spec(2), store, jobs=1)
    ran: list[int] = []
    _mark(db, small_eid, UNRECORDED)
    run_experiment(_spec(3), store, jobs=1, on_run=lambda r: ran.append(r.run), resume=True)
    assert ran == [0, 1, 2]                                   # nothing of the other version taken
    ran.clear()
    run_experiment(_spec(4), store, jobs=1, on_run=lambda r: ran.append(r.run), resume=True)
    assert ran == [3]                                         # the 3-run experiment's runs are this version's


# ---- the command line -------------------------------------------------------------------------------------------
def _spec_file(tmp_path, runs: int = 2):
    path = tmp_path / "s.toml"
    path.write_text(f'runs = {runs}\nseed = 5\n[plant]\nname = "pattern"\npattern = 1\n[model]\nname = "imro"\n'
                    '[budget]\nevaluations = 150\n')
    return path


def test_grn_run_and_sweep_resume_refuse_in_one_line(tmp_path, capsys):
    db = str(tmp_path / "cli.sqlite")
    path = _spec_file(tmp_path)
    assert main(["--db", db, "run", str(path), "--workers", "0", "--jobs", "1", "--json"]) == 0
    eid = json.loads(capsys.readouterr().out)["experiment"]
    _mark(db, eid, UNRECORDED)
    assert main(["--db", db, "run", str(path), "--workers", "0", "--jobs", "1", "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"{eid}: 2 runs stored by results version 0 (unrecorded), this code is version "
                   f"{RESULTS_VERSION}; re-run without --resume (or with another --db)"]
    assert main(["--db", db, "sweep", str(path), "--vary", "model.mutation_rate=0.1,0.2", "--jobs", "1",
                 "--resume"]) == 2
    out = capsys.readouterr()
    assert out.out == "" and out.err.strip().splitlines() == err
    assert Store.open_existing(db).versions(eid) == [UNRECORDED]      # nothing replaced


def test_grn_list_shows_each_experiments_version_and_flags_other_code(tmp_path, capsys):
    db = str(tmp_path / "l.sqlite")
    store = Store(db)
    old, _ = run_experiment(_spec(), store, jobs=1)
    newer, _ = run_experiment(_spec(seed=6), store, jobs=1)
    mine, _ = run_experiment(_spec(seed=7), store, jobs=1)
    _mark(db, old, UNRECORDED)
    _mark(db, newer, NEWER)
    assert main(["--db", db, "list"]) == 0
    cells = {line.split("\t")[0]: line.split("\t")[4] for line in capsys.readouterr().out.splitlines()}
    assert cells == {old: "v0 (unrecorded)", newer: f"v{NEWER} (other code: this is v{RESULTS_VERSION})",
                     mine: f"v{RESULTS_VERSION}"}
    assert main(["--db", db, "list", "--json"]) == 0
    assert {r["experiment"]: r["results_versions"] for r in json.loads(capsys.readouterr().out)} == {
        old: [0], newer: [NEWER], mine: [RESULTS_VERSION]}


def test_grn_compare_of_two_versions_warns_in_one_line_and_compares(tmp_path, capsys):
    db = str(tmp_path / "c.sqlite")
    store = Store(db)
    a, _ = run_experiment(_spec(), store, jobs=1)
    b, _ = run_experiment(_spec(seed=6), store, jobs=1)
    assert main(["--db", db, "compare", a, b, "--json"]) == 0
    same = capsys.readouterr()
    assert same.err == "" and json.loads(same.out)["results_versions"] == {"baseline": [1], "variant": [1]}
    _mark(db, a, UNRECORDED)
    assert main(["--db", db, "compare", a, b]) == 0
    out = capsys.readouterr()
    assert out.err.splitlines() == [f"warning: {a} is results version 0 (unrecorded), {b} is results version "
                                    f"{RESULTS_VERSION}: the two came from different code"]
    assert out.out.startswith(f"baseline  {a}\nvariant   {b}\n")


def test_reproduce_stored_and_resume_refuse_a_row_of_another_version(tmp_path, capsys):
    db = str(tmp_path / "t.sqlite")
    rows = [r for r in ROWS if r.table == "7.1" and "imrol" in r.slug]
    specs = [row_spec(r, runs=1, assignments=["budget.evaluations=100"]) for r in rows]
    store = Store(db)
    for _ in run_experiments(specs, store, jobs=1):
        pass
    args = ["--db", db, "reproduce", "7.1", "--only", "imrol", "--runs", "1", "--set", "budget.evaluations=100"]
    assert main([*args, "--stored"]) == 0
    assert len([l for l in capsys.readouterr().out.splitlines() if l.startswith("| 7.1 ")]) == len(rows)
    eid = experiment_id(specs[1])
    _mark(db, eid, NEWER)
    assert main([*args, "--stored"]) == 2
    out = capsys.readouterr()
    assert out.out == "" and out.err.splitlines() == [
        f"{eid}: 1 run stored by results version {NEWER}, this code is version {RESULTS_VERSION}; run the rows again "
        f"without --stored (or pass the --db holding this version's runs)"]
    assert main([*args, "--resume"]) == 2
    out = capsys.readouterr()
    assert out.out == "" and out.err.splitlines() == [
        f"{eid}: 1 run stored by results version {NEWER}, this code is version {RESULTS_VERSION}; re-run without "
        f"--resume (or with another --db)"]


# ---- the coordinator ----------------------------------------------------------------------------------------------
def test_a_coordinator_refuses_to_resume_another_versions_experiment_when_asked(tmp_path):
    db = tmp_path / "co.sqlite"
    store = Store(db)
    spec = _spec()
    eid, _ = run_experiment(spec, store, jobs=1)
    coordinator = Coordinator(BusOptions(namespace="t"), str(db))       # never started: the callback alone
    assert isinstance(coordinator._on_submit(encode(SubmitRequest(spec=spec, resume=True)), "k"), SubmitReply)
    _mark(db, eid, NEWER)
    coordinator = Coordinator(BusOptions(namespace="t"), str(db))
    reply = coordinator._on_submit(encode(SubmitRequest(spec=spec, resume=True)), "k")
    assert isinstance(reply, ErrorReply) and reply.code == "results_version"
    assert reply.message == (f"{eid}: 2 runs stored by results version {NEWER}, this code is version "
                             f"{RESULTS_VERSION}; re-run without --resume (or with another --db)")
    assert coordinator._submitted.empty()                   # never admitted
    assert isinstance(coordinator._on_submit(encode(SubmitRequest(spec=spec)), "k"), SubmitReply)


def test_an_unasked_resume_of_another_versions_experiment_starts_afresh(tmp_path):
    db = tmp_path / "fresh.sqlite"
    store = Store(db)
    spec = _spec()
    eid, _ = run_experiment(spec, store, jobs=1)
    store.set_status(eid, "running")                       # left running by a coordinator of other code
    _mark(db, eid, UNRECORDED)
    coordinator = Coordinator(BusOptions(namespace="t"), str(db))
    coordinator._admit(store, eid, spec, resume=True, fresh_if_mixed=True)
    exp = coordinator.experiments[eid]
    assert exp.results == {} and sorted(exp.drivers) == [0, 1] and store.runs(eid) == []


def test_a_restarted_coordinator_does_not_resume_another_versions_experiment(tmp_path):
    """Left running by a coordinator of other code: this one marks it failed (its rows kept) and says why to
    anyone asking for its summary."""
    db = tmp_path / "restart.sqlite"
    store = Store(db)
    spec = _spec()
    eid, runs = run_experiment(spec, store, jobs=1)
    store.set_status(eid, "running")
    _mark(db, eid, NEWER)
    coordinator = Coordinator(BusOptions(listen=(f"tcp/127.0.0.1:{free_port()}",), namespace="rv"), str(db)).start()
    try:
        deadline = time.monotonic() + 20
        while store.status_of(eid) != "failed" and time.monotonic() < deadline:
            time.sleep(0.05)
        assert store.status_of(eid) == "failed" and eid not in coordinator.experiments
        reply = coordinator._on_summary(b"", f"grn/rv/experiments/{eid}/summary")
        assert isinstance(reply, ErrorReply) and reply.code == "experiment_failed"
        assert reply.message == (f"{eid}: 2 runs stored by results version {NEWER}, this code is version "
                                 f"{RESULTS_VERSION}; not resumed; submit it without resume to start it afresh")
    finally:
        coordinator.stop()
    assert store.run_versions(eid) == {0: NEWER, 1: NEWER} and len(store.runs(eid)) == len(runs)


def test_a_stored_summary_carries_its_runs_version(tmp_path):
    db = tmp_path / "sum.sqlite"
    store = Store(db)
    eid, _ = run_experiment(_spec(), store, jobs=1)
    coordinator = Coordinator(BusOptions(namespace="t"), str(db))
    key = f"grn/t/experiments/{eid}/summary"
    assert coordinator._on_summary(b"", key).data["results_version"] == RESULTS_VERSION
    _mark(db, eid, NEWER)
    assert coordinator._on_summary(b"", key).data["results_version"] == NEWER


def test_a_resumed_batch_on_the_bus_refuses_a_finished_summary_of_another_version(tmp_path, capsys):
    """``reproduce`` / ``sweep --connect --resume`` take a finished experiment's stored summary whole: not one of
    other code (and nothing is submitted instead)."""
    db = tmp_path / "bus.sqlite"
    store = Store(db)
    mine, other = _spec(), _spec(seed=6)
    eid_mine, _ = run_experiment(mine, store, jobs=1)
    eid_other, _ = run_experiment(other, store, jobs=1)
    _mark(db, eid_other, UNRECORDED)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    args = argparse.Namespace(connect=[endpoint], listen=[], mode=None, namespace="rvbus", zenoh_config=None,
                              timeout=20.0, resume=True, workers=None)
    emitted: list[tuple[int, str, str]] = []
    with Coordinator(BusOptions(listen=(endpoint,), namespace="rvbus"), str(db)):
        code = run_specs_on_bus(args, [mine, other], ["mine", "other"],
                                lambda i, eid, summary, note: emitted.append((i, eid, note)))
    assert code == 1 and emitted == [(0, eid_mine, ", stored")]
    assert capsys.readouterr().err.splitlines() == [
        f"other: {eid_other}: 2 runs stored by results version 0 (unrecorded), this code is version "
        f"{RESULTS_VERSION}; re-run without --resume (or with another --db)"]
    assert store.status_of(eid_other) == "done" and store.versions(eid_other) == [UNRECORDED]


def test_a_summary_from_a_coordinator_without_versions_counts_as_unrecorded():
    assert "results version 0 (unrecorded)" in stored_elsewhere("t-1", {"run_count": 3})
    assert "several results versions" in stored_elsewhere("t-1", {"results_version": None, "run_count": 3})
