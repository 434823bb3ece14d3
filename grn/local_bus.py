"""A private bus for one command (``grn run``, ``reproduce --workers N``, ``sweep --workers N``): a coordinator in
this process and N worker processes over Zenoh on a free loopback port, in a namespace of their own.

The workers are children that never outlive this process: leaving the ``with`` block (normally, by an exception,
or by SIGINT / SIGTERM turned into one) terminates them and kills any that has not left within
``stop_timeout_s``, and each also asks the kernel to end it if this process dies (:mod:`workers.lifetime`).
"""
from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import uuid

from rich.console import Console

from coordinator.service import Coordinator
from coordinator.store import Store
from grn.client import Client
from grn.live_view import follow
from plants.numba_cache import kernels_cached
from protocol.bus import BusOptions
from protocol.spec import ExperimentSpec
from workers.lifetime import die_with_parent
from workers.service import warm_up

COMPILING = "compiling the rollout kernels (first run only, about a minute)"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def warm_kernels(console: Console) -> float | None:
    """Compile the rollout kernels into numba's cache unless they are there, with a visible spinner (a line when
    stderr is not a terminal), so that the workers load them in a second; returns seconds spent (None if cached)."""
    if kernels_cached():
        return None
    if console.is_terminal:
        with console.status(COMPILING):
            return warm_up()
    console.print(COMPILING, highlight=False)
    return warm_up()


class LocalBus:
    """A coordinator in this process and ``workers`` worker processes on loopback (``with LocalBus(...)``)."""

    def __init__(self, workers: int, db: str, *, console: Console | None = None, stop_timeout_s: float = 3.0) -> None:
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.namespace = f"run-{uuid.uuid4().hex[:8]}"
        self.console = console or Console(stderr=True)
        Store(db).close()   # a bad --db is refused now, not after a minute of compiling the kernels
        self.coordinator = Coordinator(BusOptions(listen=(self.endpoint,), namespace=self.namespace), db,
                                       resume_unfinished=False)
        self.n_workers = workers
        self.stop_timeout_s = stop_timeout_s
        self.procs: list[subprocess.Popen] = []
        self.client: Client | None = None

    def __enter__(self) -> LocalBus:
        try:
            warm_kernels(self.console)
            self.coordinator.start()
            cmd = [sys.executable, "-m", "grn.cli", "worker", "--connect", self.endpoint, "--namespace",
                   self.namespace, "--jobs", "1", "--quiet"]
            parent = os.getpid()
            self.procs = [subprocess.Popen(cmd, stdin=subprocess.DEVNULL, preexec_fn=lambda: die_with_parent(parent))
                          for _ in range(self.n_workers)]
            self.client = Client(BusOptions(mode="client", connect=(self.endpoint,), namespace=self.namespace))
        except BaseException:
            self.__exit__(*sys.exc_info())
            raise
        return self

    def wait_for_workers(self, timeout_s: float = 120.0) -> None:
        """Block until every worker has announced itself (warmed up, token declared)."""
        deadline = time.monotonic() + timeout_s
        while len(self.coordinator.workers) < self.n_workers:
            dead = [p.returncode for p in self.procs if p.poll() is not None]
            if dead:
                raise RuntimeError(f"{len(dead)} of {self.n_workers} worker processes exited (codes {dead})")
            if time.monotonic() > deadline:
                raise TimeoutError(f"{len(self.coordinator.workers)} of {self.n_workers} workers came up")
            time.sleep(0.05)

    def run(self, spec: ExperimentSpec, *, resume: bool = False, view: bool = False, live: bool = False) -> dict:
        """Submit ``spec`` (``resume``: keep its stored runs and checkpoints) and wait for its summary; ``view``
        shows progress on the console (``live``: a rich live view, otherwise plain lines)."""
        eid = self.client.submit(spec, retries=20, resume=resume)
        summary = follow(self.client, eid, console=self.console, live=live) if view else None
        while summary is None:
            summary = self.client.summary(eid)
            if summary is None:
                time.sleep(0.05)
        return summary

    def __exit__(self, *exc) -> None:
        """Stop the workers (SIGTERM, then SIGKILL after ``stop_timeout_s``), then the coordinator."""
        if self.client is not None:
            self.client.close()
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
        deadline = time.monotonic() + self.stop_timeout_s
        for p in self.procs:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        self.coordinator.stop()


def evaluate_on_bus(spec: ExperimentSpec, workers: int, db: str, *, resume: bool = False, view: bool = False,
                    live: bool = False) -> dict:
    """Run one experiment on a fresh :class:`LocalBus`; returns the summary."""
    with LocalBus(workers, db) as bus:
        return bus.run(spec, resume=resume, view=view, live=live)
