"""One-line mutations of the code under test, each of which its tests must catch (docs/testing.md).

    python tests/mutations.py                       # every mutation, two at a time; the table at the end
    python tests/mutations.py --only alps           # those whose name contains "alps" (repeatable)
    python tests/mutations.py --list                # the table of mutations, and whether each still applies
    python tests/mutations.py --markdown FILE       # also write the results as a markdown table
    python tests/mutations.py --head                # mutate the last commit, not the working tree

Each mutation replaces one exact text of one file (it must occur exactly once, else the mutation is STALE) in a
copy of the working tree (without .git, results and caches, in <tmp>/grn-mutations-<uid>/slot<k>), then runs its
test files there with ``pytest -x -q``: CAUGHT if they fail, SURVIVED if they pass. First, each distinct set of
test files runs on an unmutated copy (``--no-baseline`` skips this): a set that fails unmutated cannot catch
anything (BASELINE FAILS). The exit code is 0 only when every selected mutation is caught. ``--head`` copies
the last commit instead (``git archive`` of the commit HEAD names at the start), for a working tree others
are editing.

Numba caches compiled code by file: a mutation of a module with compiled code (plants/, models/,
workers/rollout.py, or any file using njit) gets its own empty NUMBA_CACHE_DIR, so no kernel compiled before the
mutation is reused; the others share the slot's cache, warmed (a worker's and a coordinator's start-up kernels)
before their tests run. Named ``mutations.py`` so pytest does not collect it.
"""
from __future__ import annotations

import argparse
import fcntl
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from queue import Queue

REPO = Path(__file__).resolve().parents[1]
IGNORE = shutil.ignore_patterns(".git", "results", "__pycache__", "*.egg-info", ".pytest_cache", ".hypothesis",
                                "*.sqlite", "*.nbi", "*.nbc")
COMPILED_SOURCES = ("plants/", "models/", "workers/rollout.py")   # hashed by plants/numba_cache.py
RUN_TIMEOUT_S = 3600
# loads (or compiles into the slot's cache) what a worker and a coordinator compile at start, before the tests
# run: their waits for a worker's warm-up then measure the service, not a cold compile on a loaded machine
WARM_UP = ("from workers.service import warm_up; from coordinator.service import warm_up_search; "
           "warm_up(); warm_up_search()")


@dataclass(frozen=True)
class Mutation:
    name: str
    room: str
    file: str
    old: str
    new: str
    tests: tuple[str, ...]


WATCH_TEST = ("tests/integration/test_hostile.py::"
              "test_watch_ignores_forged_and_garbage_messages_and_shows_the_real_progress")
SERVICE = "tests/integration/test_service.py::"

MUTATIONS: list[Mutation] = [
    # ---- the findings: results pinned, each recovery path on its own
    Mutation("start-state-seed-stream", "plant start states", "plants/task.py",
             "np.random.SeedSequence([seed, run, int(idx)])", "np.random.SeedSequence([seed, run, int(idx) + 1])",
             ("tests/test_golden.py",)),
    Mutation("liveliness-requeue-removed", "dispatch re-queue", "coordinator/service.py",
             "                lost = self.dispatcher.worker_lost(worker)\n", "                lost = []\n",
             ("tests/test_recovery.py",)),
    Mutation("loop-expire-removed", "dispatch lease", "coordinator/service.py",
             "                self._expire_leases()\n", "                pass\n", ("tests/test_recovery.py",)),
    Mutation("alps-retired-not-aged", "ALPS ageing", "coordinator/alps.py",
             "retired.age = retired.age + bred[0]", "retired.age = retired.age", ("tests/test_alps_ageing.py",)),
    Mutation("requeue-lifo", "dispatch re-queue", "coordinator/dispatch.py",
             "self._level(state.item.priority).requeued.append(rng)",
             "self._level(state.item.priority).requeued.appendleft(rng)", ("tests/test_alps_ageing.py",)),
    # ---- checks that could not fail
    Mutation("watch-ends-on-forged-done", "grn watch", "grn/client.py",
             "                    if done is None:\n                        continue\n",
             "                    if done is None:\n                        done = msg.data\n", (WATCH_TEST,)),
    Mutation("watch-ends-on-forged-failure", "grn watch", "grn/client.py",
             'msg.kind == "experiment_failed" and not failed():', 'msg.kind == "experiment_failed" and False:',
             (WATCH_TEST,)),
    Mutation("watch-shows-other-experiments", "grn watch", "grn/client.py",
             "if not isinstance(msg, (Progress, Event)) or msg.experiment != experiment:",
             "if not isinstance(msg, (Progress, Event)):", (WATCH_TEST,)),
    Mutation("status-prints-the-id-as-title", "grn status", "grn/bus_commands.py",
             'f"evaluations {e.evaluations}\\tworkers {e.workers}\\t{e.title}")',
             'f"evaluations {e.evaluations}\\tworkers {e.workers}\\t{e.experiment}")',
             (SERVICE + "test_a_coordinator_behind_a_router_is_reached_without_direct_links",)),
    Mutation("client-close-hangs", "grn client", "grn/client.py",
             "            self.session.close()\n", "            time.sleep(75); self.session.close()\n",
             (SERVICE + "test_a_client_closes_cleanly_while_a_peer_hangs",)),
    Mutation("watch-error-without-message", "grn watch", "grn/bus_commands.py",
             "            summary = watch(c, args.experiment, as_json=args.json)\n    except ClientError as exc:\n"
             "        print(str(exc), file=sys.stderr)\n",
             "            summary = watch(c, args.experiment, as_json=args.json)\n    except ClientError as exc:\n"
             "        print(exc.code, file=sys.stderr)\n",
             (SERVICE + "test_watch_of_an_unknown_experiment_fails",)),
    Mutation("refusal-not-final", "coordinator queries", "coordinator/service.py",
             "                query.drop()  # final at once",
             "                self.__dict__.setdefault('held', []).append(query)  #",
             ("tests/integration/test_hostile.py::test_a_refused_message_is_answered_at_once",)),
    Mutation("plot-mc-map-transposed", "grn plot", "grn/plots.py",
             "success = 100.0 * solved.mean(axis=0).reshape(n, n).T",
             "success = 100.0 * solved.mean(axis=0).reshape(n, n)",
             ("tests/test_plots.py::test_plot_experiment_draws_the_stored_runs",)),
    Mutation("plot-median-is-a-mean", "grn plot", "grn/plots.py",
             "out[have] = np.nanmedian(values[:, have], axis=0)", "out[have] = np.nanmean(values[:, have], axis=0)",
             ("tests/test_plots.py::test_plot_experiment_draws_the_stored_runs",)),
    Mutation("plot-acrobot-reward-as-torque", "grn plot", "grn/plots.py",
             "torque = rows[:, task.fixed_start.shape[0] + task.obs_spec.shape[0]]",
             "torque = rows[:, task.fixed_start.shape[0] + task.obs_spec.shape[0] + 1]",
             ("tests/test_plots.py::test_plot_experiment_draws_the_stored_runs",)),
    Mutation("protein-png-pixels-reversed", "grn proteins", "grn/proteins_cli.py",
             "img[:len(pixels)] = pixels", "img[:len(pixels)] = pixels[::-1]",
             ("tests/test_proteins.py::test_cli_png",)),
    Mutation("protein-stats-bars-reversed", "grn proteins", "grn/proteins_cli.py",
             "ax.bar(np.arange(1, 128), st.nonblack,", "ax.bar(np.arange(1, 128), st.nonblack[::-1],",
             ("tests/test_proteins.py::test_cli_png",)),
    Mutation("imro-variant-field-renamed", "spec validation", "protocol/spec.py",
             "    protein_ageing: Literal[", "    protein_aging: Literal[", ("tests/test_controllers.py",)),
    Mutation("cartpole-generic-gravity-sign", "plant dynamics", "plants/cartpole.py",
             "out[3 + 2 * i] = -0.75 / hl * (xacc * c + g * s + mu * thd / (m * hl))",
             "out[3 + 2 * i] = -0.75 / hl * (xacc * c - g * s + mu * thd / (m * hl))",
             ("tests/test_cartpole_generic.py",)),
    Mutation("report-population-sd", "grn report", "coordinator/report.py",
             "sd = float(v.std(ddof=1)) if v.size > 1 else 0.0", "sd = float(v.std(ddof=0)) if v.size > 1 else 0.0",
             ("tests/test_cli_commands.py",)),
    Mutation("genome-picks-the-worst-run", "grn genome", "grn/cli.py",
             "runs, key=lambda r: (-r.best_fitness, r.run))[:1]", "runs, key=lambda r: (r.best_fitness, r.run))[:1]",
             ("tests/test_cli_commands.py",)),
    Mutation("simulate-every-step-done", "grn simulate", "grn/simulate.py",
             '"done": bool(last and status in (STATUS_FAILED, STATUS_GOAL))',
             '"done": bool(status in (STATUS_FAILED, STATUS_GOAL))', ("tests/test_cli_commands.py",)),
    Mutation("unreadable-spec-reason-lost", "spec files", "protocol/spec_errors.py",
             'return [f"{source}: cannot read: {exc.strerror or exc}"]', 'return [f"{source}: cannot read"]',
             ("tests/test_cli_commands.py",)),
    # ---- one per room
    Mutation("cartpole-double-pole-gravity-sign", "plant dynamics", "plants/cartpole.py",
             "r2 * (xacc * c2 + g * s2 + h2)", "r2 * (xacc * c2 - g * s2 + h2)", ("tests/test_plants.py",)),
    Mutation("acrobot-acceleration-sign", "plant dynamics", "plants/acrobot.py",
             "acc1 = -(d2 * acc2 + phi1) / d1", "acc1 = (d2 * acc2 + phi1) / d1", ("tests/test_plants.py",)),
    Mutation("imro-merge-tie-replaces", "IMRO merge", "models/imro.py",
             "                total += st[sum0 + g]\n                count += c\n",
             "                total = st[sum0 + g]\n                count += c\n", ("tests/test_controllers.py",)),
    Mutation("imro-activation-unscaled", "IMRO activation", "models/imro.py",
             "    return min(v, -theta) / -theta\n", "    return min(v, -theta)\n", ("tests/test_controllers.py",)),
    Mutation("fgrn-decay-adds-diffusion", "FGRN chemistry", "models/fgrn.py",
             "PERSISTENCE * work[blk + B_CONC] - DIFFUSION", "PERSISTENCE * work[blk + B_CONC] + DIFFUSION",
             ("tests/test_fgrn.py",)),
    Mutation("fgrn-match-halved", "FGRN chemistry", "models/fgrn.py",
             "dp += abs(work[cyto + i] - work[val_at + q])", "dp += abs(work[cyto + i] - work[val_at + q]) / 2",
             ("tests/test_fgrn.py",)),
    Mutation("alps-promotion-late", "ALPS promotion", "coordinator/alps.py",
             "old = layer.age >= self.limits[i]", "old = layer.age > self.limits[i]", ("tests/test_alps.py",)),
    Mutation("alps-child-age-from-the-younger", "ALPS ageing", "coordinator/alps.py",
             "np.maximum(pool.age[p1], pool.age[p2]) + 1", "np.minimum(pool.age[p1], pool.age[p2]) + 1",
             ("tests/test_alps.py",)),
    Mutation("dispatch-loses-the-wrong-worker", "dispatch re-queue", "coordinator/dispatch.py",
             "lost = [b for b in self._batches.values() if b.live and b.worker == worker]",
             "lost = [b for b in self._batches.values() if b.live and b.worker != worker]",
             ("tests/test_dispatch.py",)),
    Mutation("dispatch-lease-doubled", "dispatch lease", "coordinator/dispatch.py",
             "        deadline = self._clock() + self.lease_s\n        batch = _Batch(",
             "        deadline = self._clock() + 2 * self.lease_s\n        batch = _Batch(",
             ("tests/test_dispatch.py",)),
    Mutation("codec-one-dimension-more", "codec limits", "protocol/codec.py",
             "    if len(shape) > lim.ndim:\n", "    if len(shape) > lim.ndim + 1:\n",
             ("tests/test_protocol.py::test_ndim_and_depth_limits",)),
    Mutation("codec-twice-the-elements", "codec limits", "protocol/codec.py",
             "    if count > lim.array_elements:\n", "    if count > 2 * lim.array_elements:\n",
             ("tests/test_protocol.py::test_oversize_is_refused",)),
    Mutation("spec-elitism-equal-to-layer", "spec validation", "protocol/spec.py",
             "if self.elitism >= self.layer_size:", "if self.elitism > self.layer_size:", ("tests/test_spec.py",)),
]


# ---------------------------------------------------------------------------------------------- running
@dataclass
class Outcome:
    mutation: Mutation | None        # None: a baseline run
    tests: tuple[str, ...]
    verdict: str                     # CAUGHT, SURVIVED, STALE, BASELINE FAILS, ERROR; baseline runs: PASS, FAIL
    by: str = ""                     # the first failing test (or why)
    seconds: float = 0.0


FROM_COMMIT: str | None = None   # --head: the commit HEAD named at the start, rather than the working tree


def source(file: str) -> str:
    """The text of ``file`` as the copies will hold it ("" if there is none)."""
    if FROM_COMMIT:
        proc = subprocess.run(["git", "show", f"{FROM_COMMIT}:{file}"], cwd=REPO, capture_output=True, text=True)
        return proc.stdout if proc.returncode == 0 else ""
    path = REPO / file
    return path.read_text() if path.is_file() else ""


def occurrences(m: Mutation) -> int:
    return source(m.file).count(m.old)


def compiled(m: Mutation) -> bool:
    """Whether the mutated file holds (or is hashed with) compiled code."""
    return m.file.startswith(COMPILED_SOURCES) or "njit" in source(m.file)


def _copy(slot: Path) -> Path:
    root = slot / "repo"
    if root.exists():
        shutil.rmtree(root)
    if FROM_COMMIT:
        root.mkdir()
        archive = subprocess.run(["git", "archive", FROM_COMMIT], cwd=REPO, capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(root)], input=archive, check=True)
    else:
        shutil.copytree(REPO, root, ignore=IGNORE)
    return root


def _tail(output: str) -> str:
    """What a failed run says: its lines about what it waited for, then its last lines, indented."""
    waited = [line.strip() for line in output.splitlines() if "timed out after" in line][:3]
    return "\n".join(f"    {line}" for line in waited + output.strip().splitlines()[-8:])


def _first_failure(output: str) -> str:
    found = re.search(r"^(?:FAILED|ERROR) (.+?)(?: - .*)?$", output, re.M)   # a test id may hold spaces
    if found:
        return found.group(1)
    found = re.search(r"^E\s+(\S.*)$", output, re.M)   # a collection error (e.g. an ImportError)
    return f"collection: {found.group(1)[:80]}" if found else "?"


def run_tests(slot: Path, tests: tuple[str, ...], mutation: Mutation | None) -> tuple[int, str, float]:
    """Copy the tree into ``slot``, apply ``mutation``, run ``tests``; (pytest exit code, output, seconds)."""
    root = _copy(slot)
    env = {k: v for k, v in os.environ.items() if not k.startswith("GRN_")}
    env["PYTHONPATH"] = str(root)
    cache = None
    if mutation is not None:
        target = root / mutation.file
        target.write_text(target.read_text().replace(mutation.old, mutation.new, 1))
        if compiled(mutation):
            cache = tempfile.mkdtemp(prefix="numba-", dir=slot)
            env["NUMBA_CACHE_DIR"] = cache
    if cache is None:   # the slot's shared cache: compiled once per slot and source, then loaded in seconds
        subprocess.run([sys.executable, "-c", WARM_UP], cwd=root, env=env, capture_output=True, timeout=RUN_TIMEOUT_S)
    t0 = time.monotonic()
    try:
        proc = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-rfE", *tests],
                              cwd=root, env=env, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
        code, output = proc.returncode, proc.stdout + proc.stderr
    except subprocess.TimeoutExpired as exc:
        code, output = -1, f"timed out after {RUN_TIMEOUT_S} s\n{exc.stdout or ''}"
    finally:
        if cache is not None:
            shutil.rmtree(cache, ignore_errors=True)
    return code, output, time.monotonic() - t0


def judge(m: Mutation, code: int, output: str, seconds: float) -> Outcome:
    if code == 0:
        return Outcome(m, m.tests, "SURVIVED", "", seconds)
    if code in (1, 2):      # tests failed, or collection failed (an import broken by the mutation)
        return Outcome(m, m.tests, "CAUGHT", _first_failure(output), seconds)
    if code == -1:
        return Outcome(m, m.tests, "CAUGHT", "the tests hung (the suite's timeout fails them)", seconds)
    return Outcome(m, m.tests, "ERROR", f"pytest exit code {code}: {output.strip().splitlines()[-1:]}", seconds)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--only", action="append", metavar="TEXT", help="mutations whose name contains TEXT")
    p.add_argument("--list", action="store_true", help="print the mutations and whether each applies; run nothing")
    p.add_argument("--jobs", type=int, default=2, help="mutations run at once (default 2: two cores)")
    p.add_argument("--no-baseline", action="store_true", help="skip the unmutated runs of each test set")
    p.add_argument("--markdown", metavar="FILE", help="write the results as a markdown table")
    p.add_argument("--head", action="store_true", help="mutate the last commit instead of the working tree")
    args = p.parse_args(argv)
    global FROM_COMMIT
    if args.head:
        FROM_COMMIT = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True,
                                     check=True).stdout.strip()
        print(f"mutating commit {FROM_COMMIT[:12]}", flush=True)
    chosen = [m for m in MUTATIONS if not args.only or any(t in m.name for t in args.only)]
    if not chosen:
        print(f"no mutation matches {args.only}", file=sys.stderr)
        return 2
    if args.list:
        for m in chosen:
            n = occurrences(m)
            state = "applies" if n == 1 else f"STALE ({n} occurrences)"
            print(f"{m.name:38} {m.file:26} {state:12} {' '.join(m.tests)}")
        return 0 if all(occurrences(m) == 1 for m in chosen) else 1

    base = Path(tempfile.gettempdir()) / f"grn-mutations-{os.getuid()}"
    base.mkdir(exist_ok=True)
    lock = open(base / "lock", "w")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        print(f"another mutation run is using {base}", file=sys.stderr)
        return 2
    slots: Queue = Queue()
    for k in range(max(1, args.jobs)):
        (base / f"slot{k}").mkdir(exist_ok=True)
        slots.put(base / f"slot{k}")

    def in_slot(tests: tuple[str, ...], m: Mutation | None) -> tuple[int, str, float]:
        slot = slots.get()
        try:
            return run_tests(slot, tests, m)
        finally:
            slots.put(slot)

    outcomes: list[Outcome] = []
    stale = [m for m in chosen if occurrences(m) != 1]
    for m in stale:
        outcomes.append(Outcome(m, m.tests, "STALE", f"old text found {occurrences(m)} times, not once"))
        print(f"STALE           {m.name}: {outcomes[-1].by}", flush=True)
    live = [m for m in chosen if m not in stale]
    failing_sets: dict[tuple[str, ...], str] = {}
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        if not args.no_baseline:
            sets = sorted({m.tests for m in live})
            for tests, (code, output, seconds) in zip(sets, pool.map(lambda t: in_slot(t, None), sets)):
                ok = code == 0
                print(f"{'baseline PASS' if ok else 'baseline FAIL':15} {' '.join(tests)} ({seconds:.0f} s)",
                      flush=True)
                if not ok:
                    failing_sets[tests] = _first_failure(output)
                    print(_tail(output), flush=True)
        todo = [m for m in live if m.tests not in failing_sets]
        for m in live:
            if m.tests in failing_sets:
                outcomes.append(Outcome(m, m.tests, "BASELINE FAILS", failing_sets[m.tests]))
                print(f"BASELINE FAILS  {m.name}: {failing_sets[m.tests]}", flush=True)

        def one(m: Mutation) -> Outcome:
            out = judge(m, *in_slot(m.tests, m))
            print(f"{out.verdict:15} {m.name} ({m.file}) {out.by} {out.seconds:.0f} s", flush=True)
            return out
        outcomes += list(pool.map(one, todo))
    order = {m.name: k for k, m in enumerate(MUTATIONS)}
    outcomes.sort(key=lambda o: order[o.mutation.name])
    caught = sum(o.verdict == "CAUGHT" for o in outcomes)
    print(f"\n{caught} of {len(outcomes)} mutations caught")
    if args.markdown:
        Path(args.markdown).write_text(markdown(outcomes))
    return 0 if caught == len(outcomes) else 1


def markdown(outcomes: list[Outcome]) -> str:
    """A table (mutation, file, the test file run, caught), then the first failing test of each caught one; every
    line within 120 characters."""
    lines = ["| mutation | file | test file | caught |", "| --- | --- | --- | --- |"]
    for o in outcomes:
        m = o.mutation
        files = ", ".join(sorted({t.split("::")[0].removeprefix("tests/") for t in m.tests}))
        lines.append(f"| {m.name} | {m.file} | {files} | {'yes' if o.verdict == 'CAUGHT' else o.verdict} |")
    lines += ["", "The first test that failed (`pytest -x`) under each mutation:", ""]
    for o in outcomes:
        if o.verdict == "CAUGHT":
            lines += [f"- {o.mutation.name}:", f"  `{o.by.removeprefix('tests/')}`"]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
