"""``grn report``, ``grn genome`` and ``grn simulate`` on a small stored experiment, and spec files that cannot
be read.

The experiment is made once by the real command (``grn run SPEC --workers 0 --db DB --json`` in a subprocess):
IMRO on single pole balancing with success at 1,000 steps and 30 evaluations a run, so some runs solve and some
do not. The commands under test then run in-process through ``grn.cli.main`` (the same code path, without a
second interpreter's start-up), and what they print is checked against the stored runs themselves.
"""
from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

import pytest

from coordinator.store import Store
from grn import policy
from grn.cli import main

REPO = Path(__file__).resolve().parents[1]
SUCCESS_STEPS = 1000
SPEC = f"""title = "cli commands"
runs = 3
seed = 1
[plant]
name = "single-pole"
success_steps = {SUCCESS_STEPS}
[model]
name = "imro"
[budget]
evaluations = 30
"""


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("GRN_")}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))
    return env


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """(db, experiment id, `grn run --json` summary, the stored RunResults). The run takes seconds; the timeout
    allows for compiling the kernels on a cold cache on a loaded machine."""
    d = tmp_path_factory.mktemp("cli-commands")
    (d / "spec.toml").write_text(SPEC)
    db = d / "results.sqlite"
    proc = subprocess.run([sys.executable, "-m", "grn.cli", "run", "spec.toml", "--workers", "0", "--db", str(db),
                           "--json"], cwd=d, env=_env(), capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.splitlines()[-1])
    store = Store(db, create=False)
    try:
        runs = store.runs(summary["experiment"])
    finally:
        store.close()
    assert [r.run for r in runs] == [0, 1, 2]
    return db, summary["experiment"], summary, runs


def _grn(capsys, *argv: str) -> tuple[int, str, str]:
    capsys.readouterr()
    try:
        rc = main(list(argv))
    except SystemExit as exc:          # the spec readers exit with their code
        rc = exc.code
    out = capsys.readouterr()
    return rc, out.out, out.err


# ---- grn report -----------------------------------------------------------------------------------------------
def test_report_json_is_the_stored_runs_and_their_statistics(stored, capsys):
    db, eid, summary, runs = stored
    rc, out, err = _grn(capsys, "--db", str(db), "report", eid, "--json")
    assert rc == 0, err
    report = json.loads(out)
    assert report["experiment"] == eid and report["runs"] == summary["runs"]
    assert report["runs"] == [json.loads(json.dumps(r.summary())) for r in runs]
    solved = [r for r in runs if r.solved]
    assert report["run_count"] == 3 and report["success_rate"] == len(solved) / 3
    fitness = [r.best_fitness for r in runs]
    final = report["final_fitness"]
    assert final["median"] == statistics.median(fitness) and final["mean"] == pytest.approx(statistics.mean(fitness))
    assert final["sd"] == pytest.approx(statistics.stdev(fitness))
    assert (final["best"], final["worst"], final["n"]) == (max(fitness), min(fitness), 3)
    ets = report["evaluations_to_success"]
    assert ets["n"] == len(solved)
    if solved:
        assert ets["mean"] == pytest.approx(statistics.mean(r.evaluations_to_success for r in solved))
        assert ets["best"] == min(r.evaluations_to_success for r in solved)


def test_report_table_prints_those_numbers_and_defaults_to_the_latest(stored, capsys):
    db, eid, _, runs = stored
    rc, out, err = _grn(capsys, "--db", str(db), "report")
    assert rc == 0, err
    lines = out.splitlines()
    assert lines[0] == f"{eid}  (cli commands)"
    solved = sum(r.solved for r in runs)
    assert f"  runs 3   success {100 * solved / 3:.0f}%" in lines
    fitness = [r.best_fitness for r in runs]
    assert (f"  final fitness          median {statistics.median(fitness):.0f}  mean {statistics.mean(fitness):.0f}"
            f"  SD {statistics.stdev(fitness):.0f}") in lines


def test_report_of_an_unknown_experiment_is_one_line(stored, capsys):
    db, *_ = stored
    rc, out, err = _grn(capsys, "--db", str(db), "report", "no-such-experiment")
    assert rc == 2 and not out and len(err.splitlines()) == 1 and "no-such-experiment" in err


# ---- grn genome, replayed by grn simulate ---------------------------------------------------------------------
def test_genome_prints_a_run_that_reloads_as_the_stored_controller(stored, capsys, tmp_path):
    db, eid, _, runs = stored
    best = sorted(runs, key=lambda r: (-r.best_fitness, r.run))[0]
    rc, out, err = _grn(capsys, "--db", str(db), "genome", eid)
    assert rc == 0, err
    record = json.loads(out)
    assert (record["experiment"], record["run"], record["seed"]) == (eid, best.run, 1)
    assert record["genome"] == list(best.final_genome)
    assert record["plant"]["success_steps"] == SUCCESS_STEPS and record["model"]["name"] == "imro"
    path = tmp_path / "best.json"
    path.write_text(out)
    loaded = policy.load(str(path))
    assert loaded.genome.tolist() == list(best.final_genome) and loaded.run == best.run
    rc, out, err = _grn(capsys, "--db", str(db), "genome", eid, "--run", "7")
    assert rc == 2 and not out and err.strip() == f"no run 7 in {eid}"


@pytest.mark.parametrize("run", [0, 1, 2])
def test_simulate_replays_a_stored_controllers_fitness(stored, capsys, tmp_path, run):
    """The replay's steps and rewards are the run's fitness: a controller that fails prints one line more than
    it balanced (the failing step, done), a solved one the success steps (not done: it timed out balanced)."""
    db, eid, _, runs = stored
    result = runs[run]
    rc, out, err = _grn(capsys, "--db", str(db), "genome", eid, "--run", str(run))
    assert rc == 0, err
    path = tmp_path / f"run{run}.json"
    path.write_text(out)
    rc, out, err = _grn(capsys, "simulate", "single-pole", "--controller", str(path),
                        "--option", f"success_steps={SUCCESS_STEPS}")
    assert rc == 0, err
    steps = [json.loads(line) for line in out.splitlines()]
    assert [s["step"] for s in steps] == list(range(1, len(steps) + 1))
    assert sum(s["reward"] for s in steps) == result.best_fitness
    if result.solved:
        assert len(steps) == SUCCESS_STEPS and not any(s["done"] for s in steps)
    else:
        assert len(steps) == result.best_steps + 1
        assert steps[-1]["done"] and not any(s["done"] for s in steps[:-1])
        assert abs(steps[-1]["state"][0]) > 2.4 or abs(steps[-1]["state"][2]) > 0.2094   # off the track or fallen


def test_simulate_with_actions_prints_one_line_per_action_until_failure(capsys):
    rc, out, err = _grn(capsys, "simulate", "single-pole", "--actions", ",".join(["10"] * 200))
    assert rc == 0, err
    steps = [json.loads(line) for line in out.splitlines()]
    assert 1 < len(steps) < 200 and steps[-1]["done"] and steps[-1]["reward"] == 0.0
    assert all(s["action"] == 10.0 for s in steps) and not any(s["done"] for s in steps[:-1])
    # pushed right all along: the cart moves right and the pole falls left (negative angle)
    assert steps[-1]["state"][0] > 0 and steps[-1]["state"][2] < -0.2


# ---- spec files that cannot be read --------------------------------------------------------------------------
@pytest.mark.parametrize("command", [["run", "{spec}", "--workers", "0"], ["trace", "{spec}"],
                                     ["sweep", "{spec}", "--vary", "runs=1,2"]])
def test_a_spec_that_is_a_directory_is_refused_in_one_line(tmp_path, capsys, command):
    spec = tmp_path / "spec.toml"
    spec.mkdir()
    rc, out, err = _grn(capsys, "--db", str(tmp_path / "r.sqlite"), *[a.format(spec=spec) for a in command])
    assert rc == 2 and not out and err.strip() == f"{spec}: is a directory, not a spec file"
    assert not (tmp_path / "r.sqlite").exists()


@pytest.mark.parametrize("where", ["under a file", "a symlink loop"])
def test_a_spec_path_that_cannot_be_opened_is_refused_in_one_line(tmp_path, capsys, where):
    if where == "under a file":
        (tmp_path / "file").write_text("x")
        spec, reason = tmp_path / "file" / "spec.toml", "Not a directory"
    else:
        spec, reason = tmp_path / "loop.toml", "Too many levels of symbolic links"
        spec.symlink_to(spec)
    rc, out, err = _grn(capsys, "--db", str(tmp_path / "r.sqlite"), "run", str(spec), "--workers", "0")
    assert rc == 2 and not out and err.strip() == f"{spec}: cannot read: {reason}"
    assert not (tmp_path / "r.sqlite").exists()


def test_grn_help_opens_with_what_grn_does_and_run_names_its_database_in_the_closing_hint(tmp_path):
    from grn.cli import DESCRIPTION
    out = subprocess.run([sys.executable, "-m", "grn.cli", "--help"], capture_output=True, text=True, cwd=REPO,
                         timeout=120).stdout
    assert out.split("\n\n")[1].replace("\n", " ") == DESCRIPTION.replace("\n", " ") and "``" not in out
    spec = tmp_path / "tiny.toml"
    spec.write_text('runs = 1\n[plant]\nname = "pattern"\n[model]\nname = "imro"\n[budget]\nevaluations = 50\n')
    db = tmp_path / "my results.sqlite"
    run = subprocess.run([sys.executable, "-m", "grn.cli", "run", str(spec), "--workers", "0", "--jobs", "1",
                          "--db", str(db)], capture_output=True, text=True, cwd=REPO, timeout=240)
    assert run.returncode == 0, run.stderr
    hint = run.stdout.strip().splitlines()[-1]
    eid = hint.split("`grn report ")[1].split(" ")[0]
    assert hint.endswith(f"`grn report {eid} --db '{db}'` prints it again")
