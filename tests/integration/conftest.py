"""Multi-process integration tests over Zenoh on loopback: the process harness and the reference result.

Every service is a real process (``python -m grn.cli router|coordinator|worker|submit|watch|status``) on
explicit, distinct free ports, a unique ``--namespace`` per test and its own ``--db`` in the test's tmp_path.
Tests synchronise only on events, polled with a deadline (:func:`wait_for`): a coordinator answering a status
query, a row in the SQLite store, a counter in a status reply, a log line, a process exiting. Every process a
test starts is SIGKILLed (SIGCONT first if it was stopped) in the fixture's teardown, pass or fail.

The reference is the in-process result of the same spec (``grn run SPEC --workers 0 --json``), computed once
per session; every distributed run must reproduce its ``runs`` list field for field.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[2]

# IMRO on double-pole balancing: 4 runs, 3,000 evaluations each (run 3 solves at 2,345, the others use the whole
# budget). About 4 s of evaluation in one process: long enough to kill things mid-experiment, short for CI.
SPEC_TOML = """\
title = "it dpb"
runs = 4
seed = 3

[plant]
name = "double-pole"
velocities = true

[model]
name = "imro"

[search]
name = "alps"

[budget]
evaluations = 3000
"""

# Counts the rows the coordinator will have simulated: RunDriver with chunk=None (whole generations), exactly as
# coordinator.service drives it. Elites of a deterministic task are not re-simulated, so this is less than the
# sum of the runs' evaluations.
_SIMULATED_SCRIPT = """
import json, sys
from coordinator.experiment import RunDriver
from protocol.spec import load_spec
from workers.evaluate import evaluate
spec = load_spec(sys.argv[1])
total = 0
for run in range(spec.runs):
    d = RunDriver(spec, run)
    while (req := d.request()) is not None:
        total += len(req.genomes)
        d.deliver(evaluate(d.task, d.model, req.genomes, req.starts).fitness)
print(json.dumps({"simulated": total}))
"""


def pytest_configure(config) -> None:
    config.addinivalue_line("markers", "integration: real multi-process tests over Zenoh on loopback")
    config.addinivalue_line("markers", "slow: takes more than ~10 s (a whole distributed experiment or more)")


# ------------------------------------------------------------------------------------------------ waiting


def wait_for(condition: Callable[[], Any], timeout: float, what: str, *, interval: float = 0.1,
             diagnostics: Callable[[], str] | None = None) -> Any:
    """Poll ``condition`` until it returns a truthy value (returned) or ``timeout`` seconds pass (AssertionError
    saying what was awaited, the last exception the condition raised, and ``diagnostics()``)."""
    deadline = time.monotonic() + timeout
    last_error: BaseException | None = None
    while True:
        try:
            value = condition()
        except Exception as exc:  # noqa: BLE001 - e.g. the SQLite file or a reply is not there yet
            last_error, value = exc, None
        if value:
            return value
        if time.monotonic() > deadline:
            msg = f"timed out after {timeout:.0f} s waiting for {what}"
            if last_error is not None:
                msg += f" (last error: {last_error!r})"
            if diagnostics is not None:
                msg += "\n" + diagnostics()
            raise AssertionError(msg)
        time.sleep(interval)


_handed_out: set[int] = set()


def free_ports(n: int) -> list[int]:
    """``n`` distinct TCP ports free on 127.0.0.1 now, never handed out before in this session."""
    ports: list[int] = []
    while len(ports) < n:
        socks = []
        try:
            for _ in range(n - len(ports)):
                s = socket.socket()
                s.bind(("127.0.0.1", 0))
                socks.append(s)
            for s in socks:
                port = s.getsockname()[1]
                if port not in _handed_out:
                    _handed_out.add(port)
                    ports.append(port)
        finally:
            for s in socks:
                s.close()
    return ports


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def _endpoint(target: int | str) -> str:
    return endpoint(target) if isinstance(target, int) else target


# ---------------------------------------------------------------------------------------------- processes


class Proc:
    """One ``python -m grn.cli ...`` subprocess, its stdout/stderr in files of the test's directory."""

    def __init__(self, name: str, argv: list[str], logdir: Path, env: dict[str, str]) -> None:
        self.name = name
        self.argv = argv
        self.out_path = logdir / f"{name}.out"
        self.err_path = logdir / f"{name}.err"
        self._out = open(self.out_path, "wb")
        self._err = open(self.err_path, "wb")
        self.popen = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=self._out, stderr=self._err,
                                      env=env, cwd=logdir)
        self.stopped = False

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def alive(self) -> bool:
        return self.popen.poll() is None

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()

    def stdout(self) -> str:
        return self.out_path.read_text(errors="replace")

    def stderr(self) -> str:
        return self.err_path.read_text(errors="replace")

    def send(self, sig: int) -> None:
        if self.alive:
            os.kill(self.pid, sig)

    def sigstop(self) -> None:
        self.send(signal.SIGSTOP)
        self.stopped = True

    def sigcont(self) -> None:
        self.send(signal.SIGCONT)
        self.stopped = False

    def kill(self) -> None:
        """SIGKILL (this process only, by pid) and reap it."""
        if self.alive:
            if self.stopped:
                self.sigcont()
            self.popen.kill()
        try:
            self.popen.wait(timeout=15)
        except subprocess.TimeoutExpired:  # pragma: no cover - SIGKILL does not time out in practice
            pass
        self._out.close()
        self._err.close()

    def wait(self, timeout: float) -> int:
        """The exit code; AssertionError (with the process's stderr) if it is still running after ``timeout``."""
        try:
            return self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"{self.name} still running after {timeout:.0f} s\n{self.tail()}") from None

    def tail(self, chars: int = 3000) -> str:
        out, err = self.stdout()[-chars:], self.stderr()[-chars:]
        return (f"--- {self.name} (pid {self.pid}, rc {self.returncode}) {' '.join(self.argv[2:])}\n"
                f"[stdout]\n{out}\n[stderr]\n{err}")


class Bus:
    """The processes of one test: one namespace, ports handed out on demand, everything killed at the end."""

    def __init__(self, tmp_path: Path) -> None:
        self.dir = tmp_path
        self.namespace = f"it-{uuid.uuid4().hex[:12]}"
        self.procs: list[Proc] = []
        self.clients: list = []
        self.sessions: list = []
        self.env = {k: v for k, v in os.environ.items() if not k.startswith("GRN_")}
        self.env["PYTHONUNBUFFERED"] = "1"
        self.env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))

    # ---- processes -------------------------------------------------------------------------------------
    def start(self, name: str, command: str, *args: str, host: str | None = None) -> Proc:
        """``grn COMMAND ARGS`` in this test's namespace; ``host``: in that network namespace (:class:`Lan`)."""
        argv = [sys.executable, "-m", "grn.cli", command, *args, "--namespace", self.namespace]
        if host is not None:
            argv = ["ip", "netns", "exec", host, *argv]
        proc = Proc(self._unique(name), argv, self.dir, self.env)
        self.procs.append(proc)
        return proc

    def _unique(self, name: str) -> str:
        taken = {p.name for p in self.procs}
        if name not in taken:
            return name
        i = 2
        while f"{name}-{i}" in taken:
            i += 1
        return f"{name}-{i}"

    def router(self, port: int, name: str = "router") -> Proc:
        return self.start(name, "router", "--listen", endpoint(port))

    def coordinator(self, *, listen: int | None = None, connect: int | None = None, db: Path | None = None,
                    lease: float | None = None, name: str = "coordinator", extra: tuple[str, ...] = ()) -> Proc:
        args: list[str] = []
        if listen is not None:
            args += ["--listen", endpoint(listen)]
        if connect is not None:
            args += ["--connect", endpoint(connect)]
        args += ["--db", str(db or self.dir / f"{name}.sqlite")]
        if lease is not None:
            args += ["--lease", str(lease)]
        return self.start(name, "coordinator", *args, *extra)

    def worker(self, port: int, name: str = "worker", verbose: bool = True, extra: tuple[str, ...] = ()) -> Proc:
        return self.start(name, "worker", "--connect", endpoint(port), "--jobs", "1",
                          *(["--verbose"] if verbose else []), *extra)

    def grn(self, command: str, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
        """Run a client command to completion (killed, and AssertionError, after ``timeout``)."""
        proc = self.start(command, command, *args)
        rc = proc.wait(timeout)
        proc.kill()  # closes the log files
        return subprocess.CompletedProcess(proc.argv, rc, proc.stdout(), proc.stderr())

    def submit(self, target: int | str, spec: Path, *flags: str) -> str:
        """``grn submit SPEC --connect TARGET FLAGS``: asserts it prints exactly the experiment id, returns it."""
        res = self.grn("submit", str(spec), "--connect", _endpoint(target), *flags)
        assert res.returncode == 0, f"grn submit failed ({res.returncode}):\n{res.stderr}\n{self.diagnostics()}"
        lines = res.stdout.splitlines()
        assert len(lines) == 1 and lines[0].strip() == lines[0] and lines[0], f"submit stdout: {res.stdout!r}"
        return lines[0]

    def watch(self, target: int | str, eid: str, *flags: str, timeout: float = 150) -> dict:
        """``grn watch EID --json --connect TARGET FLAGS`` to its end; returns its last line, the summary."""
        res = self.grn("watch", eid, "--json", "--connect", _endpoint(target), *flags, timeout=timeout)
        assert res.returncode == 0, f"grn watch failed ({res.returncode}):\n{res.stderr}\n{self.diagnostics()}"
        return json.loads(res.stdout.splitlines()[-1])

    def wait_listening(self, router: Proc, timeout: float = 30) -> Proc:
        """Until ``grn router`` says it listens (it prints that once its session is open)."""
        wait_for(lambda: "router: listening on" in router.stderr() or not router.alive, timeout,
                 "the router to listen", diagnostics=self.diagnostics)
        assert router.alive, router.tail()
        return router

    def wait_status(self, target: int | str, *flags: str, timeout: float = 40) -> str:
        """Poll ``grn status --connect TARGET FLAGS`` until it succeeds (a coordinator answered); its stdout."""
        def answered():
            res = self.grn("status", "--connect", _endpoint(target), *flags, timeout=30)
            return res.returncode == 0 and (res.stdout or "answered")
        return wait_for(answered, timeout, "`grn status` to get an answer", interval=0.2,
                        diagnostics=self.diagnostics)

    # ---- in-test Zenoh sessions (observers, hostile peers) --------------------------------------------
    def client(self, port: int, timeout_s: float = 5.0):
        from grn.client import Client
        from protocol.bus import BusOptions
        c = Client(BusOptions(connect=(endpoint(port),), namespace=self.namespace), timeout_s=timeout_s)
        self.clients.append(c)
        return c

    def session(self, *, connect: int | None = None, listen: int | None = None):
        """A raw zenoh session (peer) on this test's ports, closed at teardown."""
        from coordinator.service import open_session
        from protocol.bus import BusOptions
        s = open_session(BusOptions(connect=(endpoint(connect),) if connect else (),
                                    listen=(endpoint(listen),) if listen else (), namespace=self.namespace))
        self.sessions.append(s)
        return s

    def wait_coordinator(self, port: int, timeout: float = 30) -> None:
        """Until the coordinator answers a status query through ``port``."""
        from grn.client import ClientError
        c = self.client(port)

        def answers() -> bool:
            try:
                c.status()
                return True
            except ClientError:
                return False
        wait_for(answers, timeout, "the coordinator to answer a status query", interval=0.2,
                 diagnostics=self.diagnostics)

    def status(self, client, eid: str):
        """The coordinator's ExperimentStatus of ``eid`` (None if it does not answer or know it)."""
        from grn.client import ClientError
        try:
            rows = client.status(eid).experiments
        except ClientError:
            return None
        return rows[0] if rows else None

    # ---- teardown and diagnostics ---------------------------------------------------------------------
    def diagnostics(self) -> str:
        """The logs of the running processes and of the last few that ended."""
        ended = [p for p in self.procs if not p.alive][-4:]
        return "\n".join(p.tail() for p in self.procs if p.alive or p in ended)

    def close(self) -> None:
        for p in self.procs:
            p.kill()
        for c in self.clients:
            try:
                c.close()
            except Exception:  # noqa: BLE001
                pass
        for s in self.sessions:
            try:
                s.close()
            except Exception:  # noqa: BLE001
                pass


@pytest.fixture
def bus(tmp_path):
    b = Bus(tmp_path)
    try:
        yield b
    finally:
        b.close()


# ---------------------------------------------------------------------------------------------- the store


def query_store(db: Path, sql: str, *args) -> list[tuple]:
    """Rows of a read-only query on a coordinator's SQLite file (raises if it is not there yet)."""
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=10)
    try:
        return con.execute(sql, args).fetchall()
    finally:
        con.close()


def store_status(db: Path, eid: str) -> str | None:
    rows = query_store(db, "SELECT status FROM experiments WHERE id = ?", eid)
    return rows[0][0] if rows else None


def store_evaluations(db: Path, eid: str) -> dict[int, int]:
    return dict(query_store(db, "SELECT run, evaluations FROM runs WHERE experiment = ? ORDER BY run", eid))


# ------------------------------------------------------------------------------------------- the reference


@dataclass(frozen=True)
class Reference:
    spec: Path                # the spec file
    summary: dict             # `grn run SPEC --workers 0 --json`
    simulated: int            # rows the coordinator simulates over all runs (RunDriver with chunk=None)

    @property
    def eid(self) -> str:
        return self.summary["experiment"]

    @property
    def runs(self) -> list[dict]:
        return self.summary["runs"]

    @property
    def evaluations(self) -> dict[int, int]:
        return {r["run"]: r["evaluations"] for r in self.runs}


@pytest.fixture(scope="session")
def reference(tmp_path_factory) -> Reference:
    d = tmp_path_factory.mktemp("reference")
    spec = d / "it-dpb.toml"
    spec.write_text(SPEC_TOML)
    env = {k: v for k, v in os.environ.items() if not k.startswith("GRN_")}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))
    run = subprocess.Popen([sys.executable, "-m", "grn.cli", "run", str(spec), "--workers", "0", "--json",
                            "--db", str(d / "ref.sqlite")], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, env=env, cwd=d)
    count = subprocess.Popen([sys.executable, "-c", _SIMULATED_SCRIPT, str(spec)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, env=env, cwd=d)
    try:
        out, err = run.communicate(timeout=300)
        assert run.returncode == 0, f"reference run failed:\n{err}"
        cout, cerr = count.communicate(timeout=300)
        assert count.returncode == 0, f"simulated-rows count failed:\n{cerr}"
    finally:
        for p in (run, count):
            if p.poll() is None:
                p.kill()
                p.wait()
    summary = json.loads(out.splitlines()[-1])
    ref = Reference(spec, summary, json.loads(cout)["simulated"])
    assert len(ref.runs) == 4 and any(r["solved"] for r in ref.runs) and not all(r["solved"] for r in ref.runs), \
        "the reference spec should give a mix of solved and unsolved runs"
    return ref


# ------------------------------------------------------------------------------------------------ compose


def compose_argv(service: str, router_port: int, site_dir: Path, db: Path | None = None) -> list[str]:
    """The compose file's command of ``service``, on the site ``site_dir`` (mounted at /site there) and wired to a
    router on 127.0.0.1:``router_port``."""
    from tests.test_compose import SITE, command, load_compose
    argv = [a.replace(SITE, str(site_dir)) for a in command(load_compose()["services"][service])]
    if db is not None:
        argv = [a.replace("/data/grn.sqlite", str(db)) for a in argv]
    where = ["--listen", f"tls/127.0.0.1:{router_port}"] if service == "router" else \
        ["--connect", f"tls/localhost:{router_port}"]
    return argv + where


def make_site(directory: Path, port: int) -> Path:
    """``grn site init DIR --router-host localhost --port PORT`` (the product's own command)."""
    res = subprocess.run([sys.executable, "-m", "grn.cli", "site", "init", str(directory), "--router-host",
                          "localhost", "--port", str(port)], capture_output=True, text=True, cwd=REPO, timeout=60)
    assert res.returncode == 0, res.stderr
    return directory
