"""``grn reproduce``: a table's rows run through one pool, print beside the thesis, and re-print from the store."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _reproduce(db: Path, *extra: str) -> list[str]:
    out = subprocess.run([sys.executable, "-m", "grn.cli", "--db", str(db), "reproduce", "7.1", "--only", "imrol",
                          "--runs", "2", *extra], capture_output=True, text=True, cwd=REPO, timeout=600, check=True)
    return [line for line in out.stdout.splitlines() if line.startswith("| 7.1 ")]


def test_reproduce_runs_a_table_and_reprints_it_from_the_store(tmp_path):
    md = tmp_path / "t.md"
    ran = _reproduce(tmp_path / "r.sqlite", "--jobs", "2", "--markdown", str(md))
    assert len(ran) == 3 and all("| 2 | 100% / 100% |" in line for line in ran)   # printed as rows finish
    stored = _reproduce(tmp_path / "r.sqlite", "--stored")                         # printed in table order
    same = lambda line: re.sub(r"\(`([^`]*)`[^)]*\)", r"\1", line)  # noqa: E731 - drop the timing note
    assert [l.split(" pattern ")[1][0] for l in stored] == ["1", "2", "3"]
    assert sorted(same(line) for line in ran) == sorted(same(line) for line in stored)
    assert [same(line) for line in md.read_text().splitlines()[2:]] == [same(line) for line in stored]


def test_reproduce_on_local_workers_over_zenoh_gives_the_pool_numbers(tmp_path):
    same = lambda line: re.sub(r"\(`([^`]*)`[^)]*\)", r"\1", line)  # noqa: E731
    pool = sorted(same(l) for l in _reproduce(tmp_path / "p.sqlite", "--jobs", "2"))
    bus = sorted(same(l) for l in _reproduce(tmp_path / "b.sqlite", "--workers", "2"))
    assert len(bus) == 3 and bus == pool
    # the runs landed in --db: the table reprints from it
    assert sorted(same(l) for l in _reproduce(tmp_path / "b.sqlite", "--stored")) == pool


def test_pooled_statistics_equal_those_of_the_union_of_the_groups():
    import numpy as np
    from coordinator.report import describe, pooled

    values = np.random.default_rng(3).gamma(2.0, 900.0, size=137)
    groups = [values[:20], values[20:21], values[21:90], values[90:]]
    union, pool = describe(values), pooled([describe(g) for g in groups] + [describe([])])
    assert pool.n == 137 and abs(pool.mean - union.mean) < 1e-9 and abs(pool.sd - union.sd) < 1e-9
    assert pooled([]).mean is None


def test_a_one_metre_row_is_compared_with_the_thesis_three_pole_rows_pooled():
    from scipy import stats
    from grn.reproduce import compare_pooled
    from grn.thesis_tables import ROWS, pole_length_siblings

    row = next(r for r in ROWS if r.table == "4.6" and r.label == "FGRN SPB(1.0m) NV")
    siblings = pole_length_siblings(row)
    assert [r.label for r in siblings] == ["FGRN SPB(0.5m) NV", "FGRN SPB(1.0m) NV", "FGRN SPB(2.0m) NV"]
    assert pole_length_siblings(siblings[0]) == [] and pole_length_siblings(ROWS[-1]) == []
    summary = {"run_count": 50, "success_rate": 0.38,
               "evaluations_to_success": {"mean": 7300.0, "sd": 1908.0, "median": 7839.0, "best": 4036.0,
                                          "worst": 9909.0, "n": 19},
               "final_fitness": {"mean": 41399.0, "sd": 48227.0, "median": 3286.0, "best": 100000.0,
                                 "worst": 40.0, "n": 50}}
    cells = [c.strip() for c in compare_pooled(row, siblings, summary).split("|")[1:-1]]
    # the thesis's 28%, 14% and 34% of 50 runs each: 14 + 7 + 17 = 38 of 150
    assert cells[3] == "38% / 25% (38/150)"
    assert cells[4] == f"{stats.fisher_exact([[19, 31], [38, 112]])[1]:.3f}"
    # solved runs' evaluations pooled with weights 14, 7, 17: (14 x 6145 + 7 x 7973 + 17 x 5551) / 38 = 6216
    assert cells[5].startswith("7300(1908) / 6216(")


def test_a_chapter_4_table_ends_with_its_pooled_pole_length_rows(tmp_path):
    md = tmp_path / "t.md"
    out = subprocess.run([sys.executable, "-m", "grn.cli", "--db", str(tmp_path / "r.sqlite"), "reproduce", "4.11",
                          "--only", "rnn-spb10m", "--runs", "2", "--jobs", "2", "--markdown", str(md)],
                         capture_output=True, text=True, cwd=REPO, timeout=600, check=True).stdout
    is_pooled = re.compile(r"^\| 4\.11 \| RNN SPB\(1\.0m\)( NV)? \|").match   # the main rows carry an id
    pooled = [line for line in out.splitlines() if is_pooled(line)]
    assert pooled == [line for line in md.read_text().splitlines() if is_pooled(line)]
    assert len(pooled) == 2 and all("| 2 | 100% / 100% (150/150) | 1.000 |" in line for line in pooled)
    assert "thesis's 0.5, 1.0, 2.0 m rows pooled" in md.read_text()
