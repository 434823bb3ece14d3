"""`grn compare`, `grn sweep` and `grn list`: stored experiments side by side (Fisher, Welch, Mann-Whitney tests)."""
from __future__ import annotations

import json

import pytest
from scipy import stats

from coordinator.experiment import RunResult
from coordinator.report import compare, format_comparison, spec_differences
from protocol.spec import parse_spec

BASE = {"plant": {"name": "pattern", "pattern": 1}, "model": {"name": "imro"}, "runs": 10, "seed": 3,
        "budget": {"evaluations": 300}}


def _runs(evals: list[int | None], fitness_unsolved: float = 7.0) -> list[RunResult]:
    return [RunResult(run=i, solved=e is not None, evaluations_to_success=e, evaluations=e or 300,
                      best_fitness=10.0 if e is not None else fitness_unsolved, best_steps=5)
            for i, e in enumerate(evals)]


def test_compare_gives_the_scipy_tests_on_the_runs():
    a_evals = [40, 80, 120, 160, 200, 240, 280, 320, 360, 400]
    b_evals = [150, 210, 260, 290, 300]
    spec_a = parse_spec(BASE)
    spec_b = parse_spec({**BASE, "model": {"name": "imro", "mutation_rate": 0.05}})
    c = compare(("a", spec_a, _runs(a_evals)), ("b", spec_b, _runs(b_evals + [None] * 5, 6.0)))
    assert c["differences"] == [{"key": "model.mutation_rate", "baseline": 0.1, "variant": 0.05}]
    assert c["success"] == {"baseline": [10, 10], "variant": [5, 10],
                            "fisher_p": pytest.approx(stats.fisher_exact([[10, 0], [5, 5]])[1])}
    e = c["evaluations_to_success"]
    assert e["baseline"]["mean"] == 220 and e["variant"]["n"] == 5 and e["variant"]["median"] == 260
    assert e["welch_p"] == pytest.approx(stats.ttest_ind(a_evals, b_evals, equal_var=False).pvalue)
    assert e["mann_whitney_p"] == pytest.approx(stats.mannwhitneyu(a_evals, b_evals).pvalue)
    f = c["final_fitness"]
    assert f["variant"]["mean"] == 8.0 and f["variant"]["worst"] == 6.0
    text = format_comparison(c)
    assert "model.mutation_rate: 0.1 -> 0.05" in text and "10/10 (100%)" in text and "5/10 (50%)" in text
    assert f"Fisher {c['success']['fisher_p']:.3f}" in text


def test_compare_of_identical_experiments_finds_no_difference():
    spec = parse_spec(BASE)
    runs = _runs([50, 60, 70])
    c = compare(("a", spec, runs), ("a", spec, runs))
    assert c["differences"] == [] and c["success"]["fisher_p"] == 1.0
    assert c["evaluations_to_success"]["welch_p"] == 1.0
    assert "differs   nothing" in format_comparison(c)


def test_spec_differences_name_the_changed_search_and_plant_values():
    a = parse_spec(BASE)
    b = parse_spec({**BASE, "title": "other", "plant": {"name": "pattern", "pattern": 2},
                    "search": {"name": "alps", "layer_size": 40}})
    assert spec_differences(a, b) == [("plant.pattern", 1, 2), ("search.layer_size", 25, 40)]


def test_grn_compare_reads_two_stored_experiments(tmp_path, capsys):
    from coordinator.local import run_experiment
    from coordinator.store import Store
    from grn.cli import main
    db = str(tmp_path / "c.sqlite")
    store = Store(db)
    small = {**BASE, "runs": 3}
    ea, ra = run_experiment(parse_spec(small), store, jobs=1)
    eb, rb = run_experiment(parse_spec({**small, "model": {"name": "imro", "mutation_rate": 0.2}}), store, jobs=1)
    assert main(["--db", db, "compare", ea, eb, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["baseline"] == ea and out["variant"] == eb
    assert out["success"]["baseline"] == [sum(r.solved for r in ra), 3]
    assert out["evaluations_to_success"]["variant"]["n"] == sum(r.solved for r in rb)
    assert main(["--db", db, "compare", ea, "no-such-experiment"]) == 2
    assert "no-such-experiment" in capsys.readouterr().err


def test_sweep_values_split_at_top_level_commas_only():
    from grn.sweep import split_values, variants
    assert split_values('1, 2,[3, 4],"a,b"') == ["1", "2", "[3, 4]", '"a,b"']
    assert variants(["a=1,2", "b.c=x,y"]) == [["a=1", "b.c=x"], ["a=1", "b.c=y"], ["a=2", "b.c=x"], ["a=2", "b.c=y"]]
    for bad in (["a"], ["=1"], ["a=1,,2"]):
        with pytest.raises(ValueError):
            variants(bad)


def test_grn_sweep_runs_every_combination_and_compares_with_the_first(tmp_path, capsys):
    from coordinator.store import Store, experiment_id
    from grn.cli import main
    spec = tmp_path / "s.toml"
    spec.write_text('runs = 3\nseed = 2\n[plant]\nname = "pattern"\npattern = 1\n[model]\nname = "imro"\n'
                    '[budget]\nevaluations = 200\n')
    db = str(tmp_path / "s.sqlite")
    assert main(["--db", db, "sweep", str(spec), "--vary", "model.mutation_rate=0.1,0.3",
                 "--vary", "plant.pattern=1,2", "--jobs", "1", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert [r["set"] for r in rows] == [["model.mutation_rate=0.1", "plant.pattern=1"],
                                        ["model.mutation_rate=0.1", "plant.pattern=2"],
                                        ["model.mutation_rate=0.3", "plant.pattern=1"],
                                        ["model.mutation_rate=0.3", "plant.pattern=2"]]
    store = Store(db)
    base = parse_spec({"runs": 3, "seed": 2, "plant": {"name": "pattern", "pattern": 1}, "model": {"name": "imro"},
                       "budget": {"evaluations": 200}})
    assert rows[0]["comparison"]["baseline"] == rows[0]["comparison"]["variant"] == experiment_id(base)
    last = parse_spec({**base.model_dump(), "plant": {"name": "pattern", "pattern": 2},
                       "model": {"name": "imro", "mutation_rate": 0.3}})
    c = rows[3]["comparison"]
    assert c["variant"] == experiment_id(last)
    assert {d["key"] for d in c["differences"]} == {"model.mutation_rate", "plant.pattern"}
    stored = store.runs(c["variant"])
    assert c["success"]["variant"] == [sum(r.solved for r in stored), 3]
    with pytest.raises(SystemExit) as info:            # a misspelt key is refused, naming it
        main(["--db", db, "sweep", str(spec), "--vary", "model.mutation_rat=0.1,0.2", "--jobs", "1"])
    assert info.value.code == 2 and "mutation_rat" in capsys.readouterr().err


def test_grn_sweep_on_local_workers_over_zenoh_gives_the_pool_numbers(tmp_path):
    import subprocess
    import sys
    from pathlib import Path
    spec = tmp_path / "s.toml"
    spec.write_text('runs = 2\nseed = 6\n[plant]\nname = "pattern"\npattern = 2\n[model]\nname = "imro"\n'
                    '[budget]\nevaluations = 300\n')

    def sweep(db: str, *extra: str) -> list[dict]:
        out = subprocess.run([sys.executable, "-m", "grn.cli", "--db", db, "sweep", str(spec), "--vary",
                              "model.mutation_rate=0.1,0.2", "--json", *extra], capture_output=True, text=True,
                             cwd=Path(__file__).resolve().parents[1], timeout=600, check=True)
        return json.loads(out.stdout.strip().splitlines()[-1])

    pool = sweep(str(tmp_path / "p.sqlite"), "--jobs", "2")
    bus = sweep(str(tmp_path / "b.sqlite"), "--workers", "2")
    assert [r["set"] for r in bus] == [r["set"] for r in pool] and len(bus) == 2
    assert [r["comparison"] for r in bus] == [r["comparison"] for r in pool]


def test_grn_list_counts_stored_and_solved_runs(tmp_path, capsys):
    from coordinator.local import run_experiment
    from coordinator.store import Store
    from grn.cli import main
    from protocol.results_version import RESULTS_VERSION
    db = str(tmp_path / "l.sqlite")
    eid, runs = run_experiment(parse_spec({**BASE, "runs": 3}), Store(db), jobs=1)
    assert main(["--db", db, "list", "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert row == {"experiment": eid, "status": "done", "title": "", "runs": 3, "stored": 3,
                   "solved": sum(r.solved for r in runs), "results_versions": [RESULTS_VERSION],
                   "reason": None}
    assert main(["--db", db, "list"]) == 0
    assert capsys.readouterr().out.startswith(f"{eid}\tdone\t3/3 runs\t")
