"""Bad invocations of ``grn`` end with a one-line error a person can act on: real subprocesses, each asserted to
exit non-zero with at most two lines on stderr, no traceback, the expected wording, and nothing written (the
working directory's files and the repository's ``git status`` are unchanged). Also the help texts."""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import socket
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from importlib.metadata import version
from pathlib import Path

import pytest

from coordinator.store import SQLITE_HEADER, Store, StoreError
from grn.cli import build_parser

REPO = Path(__file__).resolve().parents[1]

OK_SPEC = """title = "tiny"
runs = 1
[plant]
name = "pattern"
[model]
name = "rnn"
[budget]
evaluations = 50
"""

FILES = {
    "ok.toml": OK_SPEC,
    "imro-typo.toml": OK_SPEC.replace('name = "rnn"', 'name = "imro"\nmutaton_rate = 0.1'),
    "negative-runs.toml": OK_SPEC.replace("runs = 1", "runs = -3"),
    "syntax.toml": "runs = 2\n[plant\nname = 'pattern'\n",
    "wrong-type.toml": OK_SPEC.replace("evaluations = 50", 'evaluations = "many"'),
    "unknown-plant.toml": OK_SPEC.replace('name = "pattern"', 'name = "single-pol"'),
    "unknown-model.toml": OK_SPEC.replace('name = "rnn"', 'name = "grnn"'),
    "unknown-search.toml": OK_SPEC + '[search]\nname = "alsp"\n',
    "no-plant.toml": "[model]\nname = 'rnn'\n",
    "bad-literal.toml": OK_SPEC.replace('name = "pattern"', 'name = "single-pole"\noutput = "rel"'),
    "elitism.toml": OK_SPEC + "[search]\nname = 'alps'\nelitism = 30\n",
    "top-typo.toml": OK_SPEC + "[budjet]\nevaluations = 5\n",
    "two-problems.toml": OK_SPEC.replace("runs = 1", "runs = 0\nseed = -1"),
    "empty.sqlite": "",
    "text.sqlite": "not a database\n",
    "not-json.json": "{model: rnn",
    "bad-model.json": json.dumps({"model": {"name": "rnn", "nuerons": 3}, "genome": [0.0]}),
    "short-genome.json": json.dumps({"model": {"name": "rnn"}, "genome": [0.0, 1.0]}),
}
BINARY_FILES = {"binary.toml": b"\xff\xfe\x00 not text", "corrupt.sqlite": SQLITE_HEADER + b"\x07" * 300}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


PORT = _free_port()   # nobody listens there
NOBODY = f"tcp/127.0.0.1:{PORT}"

# (arguments, text the one line must contain)
CASES: list[tuple[list[str], str]] = [
    # specs
    (["run", "imro-typo.toml"], "imro-typo.toml: model.mutaton_rate: unknown field (did you mean mutation_rate?)"),
    (["run", "negative-runs.toml"], "negative-runs.toml: runs: must be >= 1, got -3"),
    (["run", "syntax.toml"], "syntax.toml: line 2, column 7: invalid TOML"),
    (["run", "wrong-type.toml"], 'wrong-type.toml: budget.evaluations: expected an integer, got "many"'),
    (["run", "unknown-plant.toml"], 'plant.name: unknown plant "single-pol" (did you mean single-pole?); expected one '
                                    "of: single-pole, double-pole, acrobot, mountain-car, pattern, pi"),
    (["run", "unknown-model.toml"], 'model.name: unknown model "grnn"'),
    (["submit", "unknown-search.toml", "--timeout", "1"], 'search.name: unknown search "alsp" (did you mean alps?)'),
    (["run", "no-plant.toml"], "no-plant.toml: plant: required"),
    (["run", "bad-literal.toml"], 'plant.output: expected "bang-bang" or "real", got "rel" (did you mean real?)'),
    (["run", "elitism.toml"], "elitism.toml: search: elitism must be smaller than layer_size"),
    (["trace", "top-typo.toml"], "top-typo.toml: budjet: unknown field (did you mean budget?)"),
    (["run", "two-problems.toml"], "two-problems.toml: runs: must be >= 1, got 0"),
    (["run", "binary.toml"], "binary.toml: not a text file"),
    (["run", "missing.toml"], "missing.toml: no such file"),
    (["run", "ok.toml", "--set", "model.nuerons=3"], "model.nuerons: unknown field (did you mean neurons?) "
                                                     "(set by model.nuerons=3)"),
    # options
    (["run", "ok.toml", "--workers", "-1"], "grn run: error: --workers must be >= 0, got -1"),
    (["run", "ok.toml", "--jobs", "-2"], "grn run: error: --jobs must be >= 0, got -2"),
    (["run", "ok.toml", "--runs", "0"], "grn run: error: --runs must be >= 1, got 0"),
    (["run", "ok.toml", "--workers", "many"], "--workers: expected an integer, got 'many'"),
    (["run", "ok.toml", "--set", "model"], "--set: expected KEY=VALUE"),
    (["run"], "the following arguments are required: spec"),
    (["rnu", "ok.toml"], "unknown command 'rnu' (did you mean run?)"),
    (["sweep", "ok.toml", "--vary", "runs"], "expected KEY=V1,V2"),
    (["reproduce", "99.9"], "no thesis rows"),
    (["worker", "--jobs", "0"], "--jobs must be >= 1, got 0"),
    # simulate
    (["simulate", "single-pole", "--actions", "10,x,10"], "--actions: 'x' is not a number"),
    (["simulate", "single-pole", "--actions", "1", "--max-steps", "-1"], "--max-steps must be >= 1, got -1"),
    (["simulate", "single-pol", "--actions", "1"], "unknown plant 'single-pol' (did you mean single-pole?)"),
    (["simulate", "single-pole", "--actions", "1", "--option", "pole_length=-1"],
     "--option pole_length: must be > 0.0, got -1"),
    (["simulate", "single-pole", "--controller", "missing.json"], "--controller missing.json: no such file"),
    (["simulate", "single-pole", "--controller", "not-json.json"], "--controller not-json.json: not JSON (line 1"),
    (["simulate", "single-pole", "--controller", "bad-model.json"],
     "bad-model.json: model.nuerons: unknown field (did you mean neurons?)"),
    (["simulate", "single-pole", "--controller", "short-genome.json"], "the genome has 2 values"),
    # results databases: read-only commands create nothing; a file that is not SQLite is never touched
    (["list"], "no results database at {db} (run an experiment first, or pass --db / set GRN_DB)"),
    (["plot"], "no results database at {db}"),
    (["export"], "no results database at {db}"),
    (["--db", "empty.sqlite", "list"], "empty.sqlite is an empty file; refusing to use it"),
    (["run", "ok.toml", "--workers", "0", "--db", "empty.sqlite"], "empty.sqlite is an empty file; refusing"),
    (["run", "ok.toml", "--workers", "1", "--db", "text.sqlite"], "text.sqlite is not an SQLite database"),
    (["sweep", "ok.toml", "--vary", "runs=1,2", "--db", "corrupt.sqlite"], "corrupt.sqlite: cannot use it"),
    (["coordinator", "--db", "text.sqlite"], "text.sqlite is not an SQLite database"),
    (["run", "ok.toml", "--workers", "0", "--db", "text.sqlite/r.sqlite"], "text.sqlite is a file"),
    # the bus: no coordinator, malformed endpoints and configurations
    (["status", "--connect", "nonsense", "--timeout", "1"], "nonsense"),
    (["status", "--connect", NOBODY, "--timeout", "1"], f"answered at {NOBODY} within 1 s"),
    (["watch", "tiny-12345678", "--connect", NOBODY, "--timeout", "1"], f"answered at {NOBODY} within 1 s"),
    (["submit", "ok.toml", "--connect", NOBODY, "--timeout", "1"], f"answered at {NOBODY} within 1 s"),
    (["sweep", "ok.toml", "--vary", "runs=1,2", "--connect", NOBODY, "--timeout", "1"], f"at {NOBODY} within 1 s"),
    (["reproduce", "6.2", "--runs", "1", "--connect", NOBODY, "--timeout", "1"], f"at {NOBODY} within 1 s"),
    (["status", "--zenoh-config", "missing.json5", "--timeout", "1"], "missing.json5: no such readable file"),
    (["status", "--connect", "tcp 127.0.0.1", "--timeout", "1"], "is not a Zenoh endpoint"),
    (["status", "--timeout", "-1"], "--timeout must be >= 0"),
    (["status", "--namespace", "a/b", "--timeout", "1"], "namespace"),
    # figures
    (["plot", "--out", "ok.toml"], "--out ok.toml: is a file; --out names the directory the figures go to"),
    (["proteins", "show", "fractl", "1,2"], "unknown encoding 'fractl' (did you mean fractal?); one of: fractal"),
]


def _snapshot(root: Path) -> dict[str, str]:
    """Every file and directory under ``root`` with a hash of its content."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        out[rel] = "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _git_status() -> set[str]:
    return set(subprocess.run(["git", "status", "--porcelain"], cwd=REPO, capture_output=True,
                              text=True).stdout.splitlines())


# files people edit while the tests run are not the commands' doing; anything else new in `git status` is
SOURCE_SUFFIXES = (".py", ".md", ".toml", ".txt", ".cfg", ".ini", ".yml", ".yaml", ".json5")


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """Run every case at once (a thread pool over subprocesses); returns (results, files before, files after,
    git status before, git status after)."""
    work = tmp_path_factory.mktemp("cli-errors")
    for name, text in FILES.items():
        (work / name).write_text(text)
    for name, data in BINARY_FILES.items():
        (work / name).write_bytes(data)
    db = work / "results" / "grn.sqlite"
    env = {**os.environ, "GRN_DB": str(db), "PYTHONPATH": str(REPO), "COLUMNS": "120"}
    env.pop("GRN_NAMESPACE", None)
    before, git_before = _snapshot(work), _git_status()

    def run(case):
        args, _ = case
        return subprocess.run([sys.executable, "-m", "grn.cli", *args], cwd=work, env=env, capture_output=True,
                              text=True, timeout=120, stdin=subprocess.DEVNULL)

    with ThreadPoolExecutor(max_workers=min(16, 2 * (os.cpu_count() or 1))) as pool:
        done = list(pool.map(run, CASES))
    return done, db, before, _snapshot(work), git_before, _git_status()


def test_there_are_enough_cases():
    assert len(CASES) >= 30
    assert len({tuple(a) for a, _ in CASES}) == len(CASES)


@pytest.mark.parametrize("index", range(len(CASES)), ids=[" ".join(a) for a, _ in CASES])
def test_bad_invocation_gets_one_line(results, index):
    done, db, *_ = results
    args, expected = CASES[index]
    proc = done[index]
    err = proc.stderr.strip()
    assert proc.returncode != 0, f"grn {' '.join(args)} succeeded:\n{proc.stdout}{err}"
    assert "Traceback" not in err, err
    assert 1 <= len(err.splitlines()) <= 2, err
    assert expected.format(db=db) in err, err


def test_bad_invocations_write_nothing(results):
    _, _, before, after, git_before, git_after = results
    assert after == before
    assert not [line for line in git_after - git_before if not line.rstrip("/").endswith(SOURCE_SUFFIXES)]


def test_a_good_invocation_passes_the_same_checks(tmp_path):
    """The harness can tell success: a read-only command on a results database exits 0, silent on stderr."""
    db = tmp_path / "r.sqlite"
    Store(db).close()
    proc = subprocess.run([sys.executable, "-m", "grn.cli", "list", "--json"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120, env={**os.environ, "GRN_DB": str(db)})
    assert (proc.returncode, proc.stderr, json.loads(proc.stdout)) == (0, "", [])


# ---- Store opening ---------------------------------------------------------------------------------------------

def test_store_refuses_existing_files_that_are_not_sqlite(tmp_path):
    for name, data in [("empty", b""), ("text", b"hello"), ("short", SQLITE_HEADER[:5])]:
        p = tmp_path / name
        p.write_bytes(data)
        for create in (True, False):
            with pytest.raises(StoreError, match="refusing"):
                Store(p, create=create)
        assert p.read_bytes() == data


def test_reading_store_creates_nothing_and_writing_store_creates_the_database(tmp_path):
    p = tmp_path / "sub" / "r.sqlite"
    with pytest.raises(StoreError, match="no results database at"):
        Store.open_existing(p)
    assert not (tmp_path / "sub").exists()
    Store(p).close()
    data = p.read_bytes()
    assert data.startswith(SQLITE_HEADER)
    reader = Store(p, create=False)
    assert reader.overview() == [] and reader.unfinished() == []
    reader.close()
    assert p.read_bytes() == data and sorted(x.name for x in p.parent.iterdir()) == ["r.sqlite"]


def test_reading_store_refuses_another_sqlite_database(tmp_path):
    import sqlite3
    p = tmp_path / "other.sqlite"
    with sqlite3.connect(p) as db:
        db.execute("CREATE TABLE notes (x)")
    with pytest.raises(StoreError, match="not a grn results database"):
        Store(p, create=False)


# ---- help ------------------------------------------------------------------------------------------------------

def _parsers(parser: argparse.ArgumentParser):
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in dict.fromkeys(action.choices.values()):
                yield from _parsers(child)


def test_every_command_help_ends_with_examples():
    for parser in _parsers(build_parser()):
        text = parser.format_help()
        assert "\nexamples:\n" in text, parser.prog
        tail = text.split("\nexamples:\n")[-1].strip().splitlines()
        assert 1 <= len(tail) <= 2 and all(line.strip().startswith("grn") for line in tail), (parser.prog, tail)
        assert "DB_HERE" not in text and "db_here" not in text, parser.prog


def test_every_option_has_help_and_shows_its_default():
    for parser in _parsers(build_parser()):
        for action in parser._actions:
            if isinstance(action, (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)):
                continue
            name = "/".join(action.option_strings) or action.dest
            if not action.option_strings and action.choices:
                continue    # a positional whose usage lists its choices
            assert action.help, f"{parser.prog} {name} has no help"
            shown = parser._get_formatter()._get_help_string(action)
            flag = action.nargs == 0
            if not flag and action.default not in (None, [], argparse.SUPPRESS):
                assert "default" in shown, f"{parser.prog} {name}: default {action.default!r} not shown"


def test_help_states_the_database_and_the_worker_options():
    p = build_parser()
    top = p.format_help()
    assert "GRN_DB" in top and "--db PATH" in top
    sub = {q.prog: q.format_help().replace("\n", " ") for q in _parsers(p)}
    norm = {k: " ".join(v.split()) for k, v in sub.items()}
    assert "N worker processes on a local Zenoh bus" in norm["grn run"]
    assert "with --workers 0 only: N local processes without the bus" in norm["grn run"]
    assert "N processes on this worker host" in norm["grn worker"]


def test_version_is_the_installed_distribution():
    proc = subprocess.run([sys.executable, "-m", "grn.cli", "--version"], capture_output=True, text=True,
                          cwd=REPO, timeout=60)
    assert proc.returncode == 0 and proc.stdout.strip() == f"grn {version('grn-control')}"


def test_a_bad_database_is_refused_before_the_kernels_compile(tmp_path):
    """``grn run --workers N`` checks --db first: with an empty numba cache, no compiling line and no minute lost."""
    (tmp_path / "ok.toml").write_text(OK_SPEC)
    (tmp_path / "text.sqlite").write_text("hello")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "empty-cache")}
    proc = subprocess.run([sys.executable, "-m", "grn.cli", "run", "ok.toml", "--workers", "1", "--db", "text.sqlite"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "text.sqlite is not an SQLite database; refusing to use it as the results database (pass another --db)"]
