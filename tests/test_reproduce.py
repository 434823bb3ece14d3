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


def test_the_example_spec_files_are_the_rows_of_thesis_tables():
    """examples/thesis holds exactly what `python -m grn.thesis_tables --write` builds, with the same ids."""
    from coordinator.store import experiment_id
    from grn.reproduce import row_spec
    from grn.thesis_tables import ROWS, spec_file_differences
    from protocol.spec import load_spec

    directory = REPO / "examples" / "thesis"
    assert spec_file_differences(directory) == []
    for row in ROWS:
        assert experiment_id(load_spec(directory / f"{row.slug}.toml")) == experiment_id(row_spec(row)), row.slug


def test_the_maintainer_command_writes_and_checks_the_spec_files(tmp_path, capsys):
    from grn.thesis_tables import ROWS, main

    assert main(["--write", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(f"{r.slug}.toml" for r in ROWS)
    assert main(["--check", str(tmp_path)]) == 0
    edited = tmp_path / f"{ROWS[0].slug}.toml"
    edited.write_text(edited.read_text().replace("runs = 50", "runs = 7"))
    (tmp_path / f"{ROWS[1].slug}.toml").unlink()
    capsys.readouterr()
    assert main(["--check", str(tmp_path)]) == 1
    assert capsys.readouterr().out.splitlines() == [f"missing {tmp_path / ROWS[1].slug}.toml",
                                                    f"differs from its row: {edited}"]


def _snapshot(tree: Path) -> dict[str, tuple[int, bytes]]:
    """Every file of ``tree`` but git's, caches and results: (mtime, content), so a rewrite with the same text
    counts as a change too."""
    skip = {".git", "__pycache__", ".pytest_cache", "results"}
    return {str(p.relative_to(tree)): (p.stat().st_mtime_ns, p.read_bytes()) for p in sorted(tree.rglob("*"))
            if p.is_file() and not skip & set(p.relative_to(tree).parts) and ".egg-info" not in str(p)}


# Runs `grn ARGS...` in this process with an audit hook that records every path opened for writing, created,
# renamed, removed or connected to as a database (Python's own bytecode caches aside); prints them as JSON.
AUDITED_CLI = """
import json, os, sys
WRITE = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_APPEND
PATHS = {"os.rename": (0, 1), "os.replace": (0, 1), "os.remove": (0,), "os.mkdir": (0,), "os.rmdir": (0,),
         "os.truncate": (0,), "os.utime": (0,), "os.symlink": (0, 1), "os.link": (0, 1), "os.chmod": (0,),
         "shutil.copyfile": (0, 1), "shutil.rmtree": (0,), "sqlite3.connect": (0,)}
written = []
def hook(event, args):
    if event == "open":
        paths = [args[0]] if (args[2] or 0) & WRITE or any(c in (args[1] or "") for c in "wax+") else []
    else:
        paths = [args[i] for i in PATHS.get(event, ())]
    for path in paths:
        if isinstance(path, (str, bytes, os.PathLike)) and "__pycache__" not in os.fsdecode(path):
            written.append(os.path.realpath(os.fsdecode(path)))
sys.addaudithook(hook)
from grn.cli import main
for argv in json.loads(sys.argv[1]):
    assert main(argv) == 0, argv
print(json.dumps(sorted(set(written))))
"""


def test_reproduce_writes_nothing_into_the_source_tree(tmp_path):
    """`grn reproduce --list` and a one-run row write the database and the markdown file, nothing else: no
    file of the source tree is opened for writing, created, renamed or removed (a rewrite with the same text
    would count)."""
    import json

    db, md = str(tmp_path / "r.sqlite"), str(tmp_path / "t.md")
    calls = [["--db", db, "reproduce", "--list"],
             ["--db", db, "reproduce", "7.1", "--only", "imrol-pattern-1", "--runs", "1", "--jobs", "1",
              "--markdown", md]]
    out = subprocess.run([sys.executable, "-c", AUDITED_CLI, json.dumps(calls)], capture_output=True, text=True,
                         cwd=REPO, timeout=300, env={**__import__("os").environ, "PYTHONDONTWRITEBYTECODE": "1"})
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert "| 7.1 | IMRO(Landscape) pattern 1 (`table-7-1-imro-landscape-pattern-1-" in out.stdout
    written = json.loads(lines[-1])
    assert [p for p in written if Path(p).is_relative_to(REPO.resolve())] == []   # not a prefix: /repo-cache
    assert {str(Path(db).resolve()), str(Path(md).resolve())} <= set(written)   # the hook sees writes


def test_reproduce_keeps_a_users_edit_of_an_example_file(tmp_path):
    """From a copy of the source tree (a git repository) with one example file edited: after `grn reproduce
    --list` git sees that edit and nothing else, and no file was rewritten."""
    import os
    import shutil

    tree = tmp_path / "src"
    shutil.copytree(REPO, tree, ignore=shutil.ignore_patterns(".git", "results", "__pycache__", "*.egg-info",
                                                              ".pytest_cache", "*.sqlite*"))
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t", "-c", "core.hooksPath=/dev/null"]
    for step in (["init", "-q"], ["add", "-A"], ["commit", "-q", "-m", "copy"]):
        subprocess.run(git + step, cwd=tree, check=True)
    edited = tree / "examples" / "thesis" / "t7.1-imrol-pattern-1.toml"
    edited.write_text(edited.read_text().replace("evaluations = 10000", "evaluations = 500  # my edit"))
    before = _snapshot(tree)
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    listed = subprocess.run([sys.executable, "-m", "grn.cli", "--db", str(tmp_path / "r.sqlite"), "reproduce",
                             "--list"], capture_output=True, text=True, cwd=tree, env=env, timeout=120, check=True)
    assert "t7.1-imrol-pattern-1" in listed.stdout
    assert _snapshot(tree) == before and "# my edit" in edited.read_text()
    status = subprocess.run(["git", "status", "--porcelain"], cwd=tree, capture_output=True, text=True, check=True)
    assert status.stdout == " M examples/thesis/t7.1-imrol-pattern-1.toml\n"


def test_a_refused_set_names_the_row_and_the_field(tmp_path, capsys):
    from grn.cli import main

    assert main(["--db", str(tmp_path / "r.sqlite"), "reproduce", "6.2", "--set", "model.bogus=1", "--list"]) == 2
    out = capsys.readouterr()
    assert out.out == "" and out.err.startswith("row t6.2-imro-spb: model.bogus: unknown field")
    assert out.err.rstrip().endswith("(set by model.bogus=1)") and len(out.err.splitlines()) == 1
    assert main(["--db", str(tmp_path / "r.sqlite"), "reproduce", "6.2", "--only", "nothing", "--list"]) == 2
    assert capsys.readouterr().err == ("no thesis rows in tables 6.2 with --only nothing "
                                       "(`grn reproduce --list` names them)\n")
    assert main(["--db", str(tmp_path / "r.sqlite"), "reproduce", "6.2", "--stored"]) == 2   # reads: creates none
    assert capsys.readouterr().err.startswith(f"no results database at {tmp_path / 'r.sqlite'}")
    assert not (tmp_path / "r.sqlite").exists()


def test_list_is_in_table_order(capsys):
    from grn.cli import main
    from grn.reproduce import table_order
    assert main(["reproduce", "--list"]) == 0
    tables = [line.split("\t")[0] for line in capsys.readouterr().out.splitlines()]
    assert tables == sorted(tables, key=table_order) and tables.index("4.11") > tables.index("4.5")
    assert table_order("4.11") > table_order("4.10") > table_order("4.9")
