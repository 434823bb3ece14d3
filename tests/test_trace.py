"""`grn trace`: one run generation by generation, the same run as `grn run`."""
import json
import tomllib

import pytest

from coordinator.experiment import run_one
from grn.cli import main
from grn.trace import trace_run
from protocol.spec import ExperimentSpec
from workers.evaluate import evaluate

SPEC = {"plant": {"name": "double-pole"}, "model": {"name": "imro"}, "search": {"name": "alps"},
        "budget": {"evaluations": 400}, "runs": 1, "seed": 1}


def test_trace_shows_alps_layers_and_matches_the_run():
    spec = ExperimentSpec.model_validate(SPEC)
    rows: list[dict] = []
    traced = trace_run(spec, 0, rows.append)
    gens = [r for r in rows if not r.get("finished")]
    # one layer of 25 for the first ten generations; at ALPS generation 10 the bottom layer moves up (not
    # evaluated again) and only the new random layer is evaluated; then both layers breed
    assert [r["evaluations"] for r in gens[:10]] == [25 * g for g in range(1, 11)]
    assert {len(r["layers"]) for r in gens[:10]} == {1}
    assert len(gens[10]["layers"]) == 2 and gens[10]["evaluations"] == 275
    assert gens[11]["evaluations"] == 325
    assert gens[10]["layers"][1]["mean_age"] > gens[10]["layers"][0]["mean_age"]
    last = rows[-1]
    assert last["finished"] and last["evaluations"] == 400
    res = run_one(spec, 0, evaluate)
    assert traced == res
    assert (last["best"], last["solved_at"], last["evaluations"]) == (res.best_fitness, res.evaluations_to_success,
                                                                      res.evaluations)


def test_trace_command_prints_every_kth_generation(tmp_path, capsys):
    toml = tmp_path / "s.toml"
    toml.write_text('runs = 1\nseed = 1\n[plant]\nname = "double-pole"\n[model]\nname = "imro"\n'
                    '[search]\nname = "alps"\n[budget]\nevaluations = 400\n')
    assert main(["trace", str(toml), "--every", "4", "--json"]) == 0
    rows = [json.loads(l) for l in capsys.readouterr().out.splitlines()]
    assert [r["generation"] for r in rows[:-1]] == [4, 8, 12]
    assert rows[-1]["finished"] and rows[-1]["evaluations"] == 400
    with pytest.raises(SystemExit) as refused:       # a usage error, as argparse makes it
        main(["trace", str(toml), "--every", "0"])
    assert refused.value.code == 2 and "--every must be >= 1, got 0" in capsys.readouterr().err


def test_trace_text_has_a_header_ends_with_an_end_line_and_refuses_a_run_the_spec_has_not(tmp_path, capsys):
    toml = tmp_path / "s.toml"
    toml.write_text('runs = 2\nseed = 1\n[plant]\nname = "single-pole"\n[model]\nname = "imro"\n'
                    '[budget]\nevaluations = 200\n')
    assert main(["trace", str(toml), "--run", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("generation  evaluations  best fitness")
    generations = [int(line.split()[0]) for line in lines[1:-1]]
    assert generations == sorted(set(generations)) and lines[-1].startswith("end ")   # no generation twice
    res = run_one(ExperimentSpec.model_validate(tomllib.loads(toml.read_text())), 1, evaluate)
    assert int(lines[-1].split()[1]) == res.evaluations
    assert lines[-1].endswith(f"solved at {res.evaluations_to_success}" if res.solved else "not solved")
    assert main(["trace", str(toml), "--run", "2"]) == 2
    assert capsys.readouterr().err.strip() == "--run 2: the spec has runs 0-1 (runs = 2)"
