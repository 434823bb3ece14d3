"""SQLite store: experiments (spec, status) and runs (outcome, best-so-far curve, final genome, tests).

One file holds any number of experiments; an experiment id is ``<slug>-<8 hex>`` from the spec's hash, so the
same spec and seed always map to the same id and re-running it replaces its rows.
"""
from __future__ import annotations

import base64
import hashlib
import json
import math
import re
import sqlite3
import time
from collections import Counter
from pathlib import Path

import numpy as np

from coordinator.experiment import RunResult
from protocol.results_version import RESULTS_VERSION, RESUME_HINT, UNRECORDED, mix_message
from protocol.spec import ExperimentSpec, parse_spec

SCHEMA = """
CREATE TABLE IF NOT EXISTS experiments (
    id TEXT PRIMARY KEY, spec TEXT NOT NULL, created REAL NOT NULL, status TEXT NOT NULL, finished REAL);
CREATE TABLE IF NOT EXISTS runs (
    experiment TEXT NOT NULL REFERENCES experiments(id), run INTEGER NOT NULL, solved INTEGER NOT NULL,
    evaluations_to_success INTEGER, evaluations INTEGER NOT NULL, best_fitness REAL NOT NULL,
    best_steps INTEGER NOT NULL, curve TEXT NOT NULL, final_genome TEXT NOT NULL, final_is_success INTEGER,
    generalisation TEXT, void_evaluations INTEGER NOT NULL DEFAULT 0, PRIMARY KEY (experiment, run));
CREATE TABLE IF NOT EXISTS checkpoints (
    experiment TEXT NOT NULL, run INTEGER NOT NULL, state TEXT NOT NULL, PRIMARY KEY (experiment, run));
CREATE TABLE IF NOT EXISTS run_versions (
    experiment TEXT NOT NULL, run INTEGER NOT NULL, version INTEGER NOT NULL, PRIMARY KEY (experiment, run));
CREATE TABLE IF NOT EXISTS failures (experiment TEXT PRIMARY KEY, reason TEXT NOT NULL);
CREATE TRIGGER IF NOT EXISTS run_stored_unversioned AFTER INSERT ON runs BEGIN
    DELETE FROM run_versions WHERE experiment = NEW.experiment AND run = NEW.run; END;
CREATE TRIGGER IF NOT EXISTS run_deleted AFTER DELETE ON runs BEGIN
    DELETE FROM run_versions WHERE experiment = OLD.experiment AND run = OLD.run; END;
"""
# The results version of each stored run (protocol.results_version) is a row of run_versions, written with the
# run; a run without one is version 0 (unrecorded). A separate table, not a column of runs, so that opening an
# older database adds a table and alters none, and code that predates versions still writes its runs (its
# positional inserts keep their column count): the trigger then drops any version row left for the run it
# replaced, so that such a run reads as unrecorded, never as this code's. A checkpoint carries its version in its
# JSON state (VERSION_KEY; none = 0), which older code ignores.
VERSION_KEY = "results_version"


def dumps_state(state) -> str:
    """JSON for checkpoints: numpy arrays as {"__ndarray__": dtype, "shape", "data" (base64)}."""
    return json.dumps(_encode(state))


def loads_state(text: str):
    return _decode(json.loads(text))


def checkpoint_text(state: dict) -> str:
    """A run's checkpoint as stored: its RunDriver state, marked with this code's results version."""
    return dumps_state({**state, VERSION_KEY: RESULTS_VERSION})


def _encode(v):
    if isinstance(v, np.ndarray):
        a = np.ascontiguousarray(v)
        return {"__ndarray__": a.dtype.str, "shape": list(a.shape), "data": base64.b64encode(a.tobytes()).decode()}
    if isinstance(v, dict):
        return {k: _encode(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_encode(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return {"__float__": repr(v)}
    return v


def _decode(v):
    if isinstance(v, dict):
        if "__ndarray__" in v:
            dtype = np.dtype(v["__ndarray__"])
            if dtype.kind not in "fiub":
                raise ValueError(f"checkpoint array of dtype {dtype} refused")
            return np.frombuffer(base64.b64decode(v["data"]), dtype=dtype).reshape(v["shape"]).copy()
        if "__float__" in v:
            return float(v["__float__"])
        return {k: _decode(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_decode(x) for x in v]
    return v


# Options whose default has changed, with the old default: always part of the id, and a stored spec without them
# is read with the old default, so that runs stored under the old default are never taken for the new one
# (model.lone_protein: the old default "black-zero", §3.1.4 as written; now "ppsn2012", the code's copy rule).
CHANGED_DEFAULTS = (("model", "lone_protein", "black-zero"),)


def stored_spec(text: str) -> ExperimentSpec:
    """A spec as stored (JSON of every field at the time), read with the old default of any option in
    :data:`CHANGED_DEFAULTS` that it predates."""
    data = json.loads(text)
    spec = parse_spec(data, stored=True)
    for part, key, old in CHANGED_DEFAULTS:
        section = data.get(part)
        if isinstance(section, dict) and key not in section and key in type(getattr(spec, part)).model_fields:
            spec = spec.model_copy(update={part: getattr(spec, part).model_copy(update={key: old})})
    return spec


def experiment_id(spec: ExperimentSpec) -> str:
    """Stable id from the spec (including runs and seed): the values that differ from their defaults, plus the
    plant, model and search names, so that a spec option added later (with a default) keeps the ids of the
    experiments already stored; options in :data:`CHANGED_DEFAULTS` always count."""
    identity = spec.model_dump(mode="json", exclude_defaults=True)
    identity.get("plant", {}).pop("environment", None)   # what the submitter's environment was, not what was asked
    for part in ("plant", "model", "search"):
        identity.setdefault(part, {})["name"] = getattr(spec, part).name
    for part, key, _ in CHANGED_DEFAULTS:
        if hasattr(getattr(spec, part), key):
            identity[part][key] = getattr(getattr(spec, part), key)
    digest = hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:8]
    base = spec.title or f"{spec.model.name}-{spec.plant.name}"
    slug = re.sub(r"[^a-z0-9]+", "-", base.lower()).strip("-")[:40] or "exp"
    return f"{slug}-{digest}"


SQLITE_HEADER = b"SQLite format 3\0"
NO_DATABASE_HINT = "run an experiment first, or pass --db / set GRN_DB"


class StoreError(Exception):
    """A results database that cannot be used: missing (when reading), not SQLite, unreadable. One line."""


class ResultsVersionError(StoreError):
    """Stored runs or checkpoints of another results version where this code's would be mixed with them."""


class Store:
    """Thin wrapper over one SQLite file.

    ``Store(path)`` creates the database (and its directory) when there is none; ``create=False`` (readers:
    ``grn list``, ``report`` ...) opens an existing results database and creates nothing. Either way an existing
    file that is not an SQLite database (an empty one included) is refused, never overwritten."""

    def __init__(self, path: str | Path, *, create: bool = True) -> None:
        self.path = Path(path)
        self._versioned = True
        self._failures = True   # the failures table is there (a reader of an older database may not find it)
        exists = self.path.exists()
        if exists:
            _check_header(self.path)
        elif not create:
            raise StoreError(f"no results database at {self.path} ({NO_DATABASE_HINT})")
        try:
            if create:
                parent = next((d for d in self.path.absolute().parents if d.exists()), None)
                if parent is not None and not parent.is_dir():
                    raise StoreError(f"cannot create the results database {self.path}: {parent} is a file")
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self.db = sqlite3.connect(self.path, timeout=30)
                self.db.executescript(SCHEMA)
            else:   # the file exists (checked above): connecting creates nothing, and reading writes nothing
                self.db = sqlite3.connect(self.path, timeout=30)
                tables = {r[0] for r in self.db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
                if not {"experiments", "runs"} <= tables:
                    self.db.close()
                    raise StoreError(f"{self.path} is an SQLite database but not a grn results database "
                                     f"(no experiments table)")
                # a database no code with results versions has opened: every run in it is unrecorded
                self._versioned = "run_versions" in tables
                self._failures = "failures" in tables
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{self.path}: cannot use it as the results database ({exc})") from None
        except OSError as exc:
            raise StoreError(f"{self.path}: cannot create the results database ({exc.strerror or exc})") from None

    @classmethod
    def open_existing(cls, path: str | Path) -> Store:
        """An existing results database (:class:`StoreError` if there is none), for reading."""
        return cls(path, create=False)

    def close(self) -> None:
        self.db.close()

    def begin(self, spec: ExperimentSpec, *, keep_runs: bool = False) -> str:
        """Register the experiment; its stored runs are dropped unless ``keep_runs`` (resuming)."""
        eid = experiment_id(spec)
        with self.db:
            if not keep_runs:
                self.db.execute("DELETE FROM runs WHERE experiment = ?", (eid,))
            self.db.execute("DELETE FROM checkpoints WHERE experiment = ?", (eid,))
            self.db.execute("DELETE FROM failures WHERE experiment = ?", (eid,))
            self.db.execute("INSERT OR REPLACE INTO experiments VALUES (?, ?, ?, 'running', NULL)",
                            (eid, spec.model_dump_json(), time.time()))
        return eid

    def add_run(self, eid: str, r: RunResult) -> None:
        """Store a run of this code (its results version recorded with it)."""
        self.add_runs([(eid, r)])

    def add_runs(self, runs: list[tuple[str, RunResult]]) -> None:
        """Store several (experiment, run) results of this code in one transaction (one commit)."""
        if not runs:
            return
        with self.db:
            self.db.executemany(
                "INSERT OR REPLACE INTO runs (experiment, run, solved, evaluations_to_success, evaluations, "
                "best_fitness, best_steps, curve, final_genome, final_is_success, generalisation, void_evaluations) "
                "VALUES (?,?,?,?,?,?,?,?,?,?,?,?)",
                [(eid, r.run, int(r.solved), r.evaluations_to_success, r.evaluations, r.best_fitness, r.best_steps,
                  json.dumps(r.curve), json.dumps(r.final_genome), int(r.final_is_success),
                  json.dumps(r.generalisation) if r.generalisation is not None else None, r.void_evaluations)
                 for eid, r in runs])
            self.db.executemany("INSERT OR REPLACE INTO run_versions VALUES (?, ?, ?)",
                                [(eid, r.run, RESULTS_VERSION) for eid, r in runs])

    def finish(self, eid: str, status: str = "done", reason: str | None = None) -> None:
        """Mark the experiment ended (``done``, or ``failed`` with its one-line ``reason``); drop its checkpoints."""
        with self.db:
            self.db.execute("UPDATE experiments SET status = ?, finished = ? WHERE id = ?", (status, time.time(), eid))
            self.db.execute("DELETE FROM checkpoints WHERE experiment = ?", (eid,))
            self.db.execute("DELETE FROM failures WHERE experiment = ?", (eid,))
            if reason is not None:
                self.db.execute("INSERT INTO failures VALUES (?, ?)", (eid, reason))

    def failure(self, eid: str) -> str | None:
        """Why a failed experiment failed (its one-line reason), if it was recorded."""
        if not self._failures:
            return None
        row = self.db.execute("SELECT reason FROM failures WHERE experiment = ?", (eid,)).fetchone()
        return row[0] if row else None

    def set_status(self, eid: str, status: str) -> None:
        """Change the experiment's status only (``interrupted`` keeps its runs and checkpoints for a resume)."""
        with self.db:
            self.db.execute("UPDATE experiments SET status = ? WHERE id = ?", (status, eid))

    def save_checkpoint(self, eid: str, run: int, state: dict) -> None:
        """Replace a run's checkpoint (a RunDriver state between generations), marked with this code's version."""
        self.save_checkpoints({(eid, run): checkpoint_text(state)})

    def save_checkpoints(self, texts: dict[tuple[str, int], str]) -> None:
        """Replace the checkpoints of several runs, (experiment, run) -> :func:`checkpoint_text`, in one
        transaction (one commit, whose sync is what a checkpoint costs)."""
        if not texts:
            return
        with self.db:
            self.db.executemany("INSERT OR REPLACE INTO checkpoints VALUES (?, ?, ?)",
                                [(eid, run, text) for (eid, run), text in texts.items()])

    def checkpoints(self, eid: str) -> dict[int, dict]:
        """The experiment's checkpoints, run -> RunDriver state (without its version mark)."""
        rows = self.db.execute("SELECT run, state FROM checkpoints WHERE experiment = ?", (eid,)).fetchall()
        out = {r[0]: loads_state(r[1]) for r in rows}
        for state in out.values():
            state.pop(VERSION_KEY, None)
        return out

    # ---- results versions (protocol.results_version) ----------------------------------------------------
    def run_versions(self, eid: str) -> dict[int, int]:
        """Run index -> the results version that stored it (0: unrecorded), for every stored run of ``eid``."""
        if not self._versioned:
            return {r[0]: UNRECORDED for r in self.db.execute("SELECT run FROM runs WHERE experiment = ?", (eid,))}
        return dict(self.db.execute(
            "SELECT r.run, COALESCE(v.version, 0) FROM runs r LEFT JOIN run_versions v "
            "ON v.experiment = r.experiment AND v.run = r.run WHERE r.experiment = ? ORDER BY r.run", (eid,)))

    def versions(self, eid: str) -> list[int]:
        """The distinct results versions of ``eid``'s stored runs, ascending (one, unless older code mixed them)."""
        return sorted(set(self.run_versions(eid).values()))

    def results_version(self, eid: str) -> int | None:
        """The results version of ``eid``'s stored runs; None when there are none, or runs of several."""
        found = self.versions(eid)
        return found[0] if len(found) == 1 else None

    def checkpoint_versions(self, eid: str) -> dict[int, int]:
        """Run index -> the results version that wrote its checkpoint (0: unrecorded)."""
        rows = self.db.execute("SELECT run, state FROM checkpoints WHERE experiment = ?", (eid,)).fetchall()
        return {run: int(json.loads(text).get(VERSION_KEY, UNRECORDED)) for run, text in rows}

    def mixing(self, eid: str, hint: str = RESUME_HINT) -> str | None:
        """One line saying which stored runs and checkpoints of ``eid`` another results version wrote (with
        ``hint``, what to do), or None when all are this code's."""
        return mix_message(eid, Counter(self.run_versions(eid).values()),
                           Counter(self.checkpoint_versions(eid).values()), hint)

    def check_resumable(self, eid: str, hint: str = RESUME_HINT) -> None:
        """Refuse (:class:`ResultsVersionError`) to resume ``eid`` when another results version stored any of its
        runs or checkpoints: resuming would mix two codes' results in one experiment."""
        line = self.mixing(eid, hint)
        if line is not None:
            raise ResultsVersionError(line)

    def unfinished(self) -> list[str]:
        """Experiments left running by a coordinator that stopped or died: resume these."""
        return [r[0] for r in self.db.execute(
            "SELECT id FROM experiments WHERE status = 'running' ORDER BY created").fetchall()]

    def status_of(self, eid: str) -> str | None:
        row = self.db.execute("SELECT status FROM experiments WHERE id = ?", (eid,)).fetchone()
        return row[0] if row else None

    def spec(self, eid: str) -> ExperimentSpec:
        row = self.db.execute("SELECT spec FROM experiments WHERE id = ?", (eid,)).fetchone()
        if row is None:
            raise KeyError(f"no experiment {eid!r} in {self.path}")
        return stored_spec(row[0])

    def runs(self, eid: str) -> list[RunResult]:
        cur = self.db.execute("SELECT run, solved, evaluations_to_success, evaluations, best_fitness, best_steps, "
                              "curve, final_genome, final_is_success, generalisation, void_evaluations FROM runs "
                              "WHERE experiment = ? ORDER BY run", (eid,))
        return [RunResult(run=r[0], solved=bool(r[1]), evaluations_to_success=r[2], evaluations=r[3],
                          best_fitness=r[4], best_steps=r[5], curve=[tuple(c) for c in json.loads(r[6])],
                          final_genome=json.loads(r[7]), final_is_success=bool(r[8]),
                          generalisation=json.loads(r[9]) if r[9] else None, void_evaluations=r[10])
                for r in cur.fetchall()]

    def runs_of_same_spec(self, spec: ExperimentSpec) -> list[RunResult]:
        """Runs stored under ``spec`` with another run count (a run depends on spec, seed and index only, not on
        how many runs there are): the runs below ``spec.runs``, by index, from the experiments that have them.
        Only runs of this code's results version count."""
        same = spec.model_dump(mode="json", exclude={"runs"})
        own = experiment_id(spec)
        found: dict[int, RunResult] = {}
        for (eid, text) in self.db.execute("SELECT id, spec FROM experiments ORDER BY created").fetchall():
            if eid == own:
                continue
            try:
                other = stored_spec(text)
            except ValueError:      # a spec stored by older code that no longer parses
                continue
            if other.model_dump(mode="json", exclude={"runs"}) == same:
                versions = self.run_versions(eid)
                found.update({r.run: r for r in self.runs(eid) if r.run < spec.runs and r.run not in found
                              and versions.get(r.run) == RESULTS_VERSION})
        return [found[k] for k in sorted(found)]

    def overview(self) -> list[dict]:
        """Per stored experiment, newest first: id, status, title, runs stored, of how many, solved, and the
        results versions of its stored runs (``results_versions``, ascending; empty without runs)."""
        rows = self.db.execute(
            "SELECT e.id, e.status, e.spec, COUNT(r.run), COALESCE(SUM(r.solved), 0) FROM experiments e "
            "LEFT JOIN runs r ON r.experiment = e.id GROUP BY e.id ORDER BY e.created DESC").fetchall()
        out = []
        for eid, status, text, stored, solved in rows:
            spec = json.loads(text)
            out.append({"experiment": eid, "status": status, "title": spec.get("title", ""),
                        "runs": int(spec["runs"]), "stored": stored, "solved": solved,
                        "results_versions": self.versions(eid),
                        "reason": self.failure(eid) if status == "failed" else None})
        return out

    def latest(self) -> str:
        """The newest stored experiment's id."""
        row = self.db.execute("SELECT id FROM experiments ORDER BY created DESC LIMIT 1").fetchone()
        if row is None:
            raise KeyError(f"no experiments in {self.path}")
        return row[0]


def _check_header(path: Path) -> None:
    """Refuse a path that is not an SQLite file (a directory, an empty or any other file)."""
    if path.is_dir():
        raise StoreError(f"{path} is a directory, not a results database")
    try:
        with open(path, "rb") as fh:
            head = fh.read(len(SQLITE_HEADER))
    except OSError as exc:
        raise StoreError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    if head != SQLITE_HEADER:
        what = "an empty file" if not head else "not an SQLite database"
        raise StoreError(f"{path} is {what}; refusing to use it as the results database (pass another --db)")
