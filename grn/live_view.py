"""What a person sees while an experiment runs on a coordinator (``grn run``, ``grn watch``).

The totals (runs done, runs solved, evaluations, the evaluations the unfinished runs may still use) come from the
coordinator's status, polled about once a second, so that the view and ``grn status`` always agree, also after
a coordinator restart; the per-run rows come from the live Progress messages. On a terminal the view is a rich
live display that fits 80 columns; otherwise (piped, logged) plain lines go to stderr: one per finished run and
one at least every ``every_s`` seconds.
"""
from __future__ import annotations

import threading
import time
from collections import deque

from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from protocol.messages import Event, ExperimentStatus, Progress


def duration(seconds: float) -> str:
    """``42s``, ``3m05s``, ``2h10m``."""
    s = int(round(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{s % 3600 // 60:02d}m"


class ExperimentView:
    """Counters and rows of one experiment, drawn live (terminal) or as plain progress lines (``plain``)."""

    def __init__(self, experiment: str, console: Console, *, plain: bool, every_s: float = 10.0,
                 rows: int = 10) -> None:
        self.experiment = experiment
        self.console = console
        self.plain = plain
        self.every_s = every_s
        self.rows = rows
        self.runs: dict[int, Progress] = {}
        self.status: ExperimentStatus | None = None
        self._samples: deque[tuple[float, int]] = deque(maxlen=30)   # (monotonic time, evaluations)
        self._last_line = time.monotonic()
        self._lock = threading.Lock()

    # ---- inputs ---------------------------------------------------------------------------------------
    def on_message(self, msg) -> None:
        with self._lock:
            if isinstance(msg, Progress):
                self.runs[msg.run] = msg
            finished = isinstance(msg, Event) and msg.kind == "run_done"
        if finished and self.plain:
            d = msg.data
            best = d.get("best_fitness")
            shown = f"{best:g}" if isinstance(best, (int, float)) else best   # as the local runs print it
            self._say(f"run {msg.run} done: solved={d.get('solved')} evaluations={d.get('evaluations')} "
                      f"best={shown}")

    def on_status(self, status: ExperimentStatus) -> None:
        with self._lock:
            self.status = status
            self._samples.append((time.monotonic(), status.evaluations))
        if self.plain and time.monotonic() - self._last_line >= self.every_s:
            self._say(self.summary_line())

    # ---- derived numbers ------------------------------------------------------------------------------
    def rate(self) -> float | None:
        """Evaluations per second over the last ~30 status samples."""
        with self._lock:
            if len(self._samples) < 2:
                return None
            (t0, e0), (t1, e1) = self._samples[0], self._samples[-1]
        return (e1 - e0) / (t1 - t0) if t1 > t0 else None

    def summary_line(self) -> str:
        """One line (<= 80 columns for the usual counts): runs, solved, evaluations/budget, rate, ETA."""
        st = self.status
        if st is None:
            return f"{self.experiment}: waiting for the coordinator's first status"
        parts = [f"runs {st.runs_done}/{st.runs} done, {st.solved} solved"]
        if st.budget:
            parts.append(f"evals {_short(st.evaluations)}/{_short(st.runs * st.budget)}")
        rate = self.rate()
        if rate:
            parts.append(f"{_short(rate)}/s")
            if st.evaluations_left:
                # an upper bound: runs that reach success stop before their budget
                parts.append(f"ETA <= {duration(st.evaluations_left / rate)}")
        return " | ".join(parts)

    def renderable(self) -> Group:
        t = Table(box=None, pad_edge=False, header_style="bold")
        for col in ("run", "gen", "evaluations / budget", "best fitness", "solved"):
            t.add_column(col, justify="right")
        budget = self.status.budget if self.status else 0
        with self._lock:
            latest = sorted(self.runs.values(), key=lambda p: p.run)[-self.rows:]
        for p in latest:
            used = f"{p.evaluations:,}" + (f" / {budget:,}" if budget else "")
            t.add_row(str(p.run), str(p.generation), used, f"{p.best_fitness:.6g}", "yes" if p.solved else "")
        return Group(Text(self.experiment, style="bold"), Text(self.summary_line()), t)

    def _say(self, line: str) -> None:
        self._last_line = time.monotonic()
        self.console.print(line, highlight=False, soft_wrap=True)


def _short(x: float) -> str:
    """3.4k, 1.2M: counts that keep the summary line short."""
    for unit, size in (("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if abs(x) >= size:
            return f"{x / size:.1f}{unit}"
    return f"{x:.0f}"


class StatusPoller:
    """A thread asking the coordinator for one experiment's status every ``period_s`` (``with StatusPoller``)."""

    def __init__(self, client, experiment: str, view: ExperimentView, period_s: float = 1.0) -> None:
        self.client, self.experiment, self.view, self.period_s = client, experiment, view, period_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, name="status-poller", daemon=True)

    def _poll(self) -> None:
        while not self._stop.is_set():
            try:
                reply = self.client.status(self.experiment)
                if reply.experiments:
                    self.view.on_status(reply.experiments[0])
            except Exception:  # noqa: BLE001 - a missed status (coordinator restarting) is retried next period
                pass
            self._stop.wait(self.period_s)

    def __enter__(self) -> StatusPoller:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


def follow(client, experiment: str, *, console: Console, live: bool, on_message=None) -> dict | None:
    """Show an experiment's progress until it ends (``client.watch``); returns the final summary.
    ``live``: a rich live view (terminal) rather than plain lines; ``on_message`` also gets every message."""
    view = ExperimentView(experiment, console, plain=not live)
    summary = None
    display = Live(get_renderable=view.renderable, console=console, refresh_per_second=2, transient=False) \
        if live else None
    with StatusPoller(client, experiment, view):
        if display:
            display.start()
        try:
            for msg in client.watch(experiment):
                view.on_message(msg)
                if on_message:
                    on_message(msg)
                if isinstance(msg, Event) and msg.kind == "experiment_done":
                    summary = msg.data
        finally:
            if display:
                display.stop()
    return summary
