"""The confirmation tables of docs/beyond.md: §8.2's options against the §6.4 defaults, and against the thesis.

For each task, every configuration (a spec file of examples/beyond/, 50 runs on seed 7, which no sweep used)
runs through the real command (``grn run examples/beyond/NAME.toml --workers 0 --jobs J --json``), and the
table gives success, evaluations to success mean (SD), median [best, worst], and Fisher's exact test of the
success counts against the first configuration (the §6.4 default) and against the thesis's row (where the thesis
has the task).

    python benchmarks/beyond_table.py --task dpb
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

from scipy.stats import fisher_exact, ttest_ind_from_stats

ROOT = Path(__file__).resolve().parents[1]

BEYOND = ROOT / "examples" / "beyond"

# task: the thesis's row as (solved, runs) or None, and the spec files of examples/beyond/ (the first is the §6.4
# default every other is tested against). Rows: Table 6.2 IMRO double pole 100 % (1,677 evaluations) and single
# pole 100 %; Table 7.2: no thesis model balances the double pole without velocities; Table 6.1 pattern 3 100 %.
# The acrobot (Table 6.3) has no success rate: its rows compare the shortest swing-up each run found, by Welch's
# t-test, with the default's and with the thesis's IMRO row, 304.3 (41.2) steps over 50 runs.
ACROBOT_THESIS = (304.3, 41.2, 50)
TASKS: dict[str, tuple[tuple[int, int] | None, list[str]]] = {
    "dpb": ((50, 50), ["dpb-default", "dpb-iterations-2", "dpb-no-regulatory", "dpb-sigma-pi",
                       "dpb-sigma-pi-iterations-2"]),
    **{task: (row, [f"{task}-{c}" for c in ("default", "iterations-2", "sigma-pi", "sigma-pi-iterations-2")])
       for task, row in (("dpb-real", (50, 50)), ("dpb-nv", (0, 50)), ("spb", (50, 50)), ("acrobot", None),
                         ("pattern-3", (50, 50)))},
    # Gruau's damping fitness (not in the thesis) against the thesis's fitness on Table 7.2's task
    "dpb-nv-damping": ((0, 50), ["dpb-nv-default", "dpb-nv-damping", "dpb-nv-rnn-cma-es-real",
                                 "dpb-nv-rnn-8-cma-es-real-damping", "dpb-nv-rnn-3-cma-es-real-damping",
                                 "dpb-nv-rnn-3-cma-es-real"]),
    # the acrobot swing-up then handstand (§8.2): no thesis row
    "handstand": (None, ["handstand-default", "handstand-torque-4", "handstand-rnn-cma-es-torque-4"]),
}


def run(name: str, runs: int | None, seed: int | None, jobs: int, db: str) -> list[dict]:
    """One experiment through ``grn run examples/beyond/NAME.toml``; its per-run summaries."""
    cmd = [sys.executable, "-m", "grn.cli", "run", str(BEYOND / f"{name}.toml"), "--workers", "0", "--jobs",
           str(jobs), "--json", "--db", db, "--resume"]
    cmd += ["--runs", str(runs)] if runs else []
    cmd += ["--seed", str(seed)] if seed is not None else []
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {proc.stderr.strip().splitlines()[-1:]}")
    return json.loads(proc.stdout)["runs"]


def swing_up_stats(runs: list[dict]) -> tuple[float, float, int]:
    """Table 6.3's measure: per run, the steps of its best trajectory to the goal; (mean, SD, runs)."""
    steps = [r["best_steps"] for r in runs]
    return statistics.mean(steps), statistics.stdev(steps), len(steps)


def shortest_swing_up(runs: list[dict]) -> str:
    steps = [r["best_steps"] for r in runs]
    mean, sd, _ = swing_up_stats(runs)
    return f"{mean:.1f} ({sd:.1f}) steps [{min(steps)}, {max(steps)}]"


def longest_hold(runs: list[dict]) -> str:
    """The handstand's unsolved measure: per run, the longest hold (the integer part of its best fitness)."""
    holds = [int(r["best_fitness"]) for r in runs if not r["solved"]]
    if not holds:
        return "-"
    return f"{statistics.median(holds):g} [{min(holds)}, {max(holds)}]"


def welch(a: tuple[float, float, int], b: tuple[float, float, int]) -> float:
    """Welch's t-test of two means from (mean, SD, n)."""
    return float(ttest_ind_from_stats(*a, *b, equal_var=False).pvalue)


def evaluations(runs: list[dict]) -> str:
    ev = [r["evaluations_to_success"] for r in runs if r["solved"]]
    if not ev:
        return "-"
    sd = statistics.stdev(ev) if len(ev) > 1 else 0.0
    return f"{statistics.mean(ev):,.0f} ({sd:,.0f}), {statistics.median(ev):,.0f} [{min(ev):,}, {max(ev):,}]"


def fisher(a: int, n: int, b: int, m: int) -> float:
    """Two-sided Fisher's exact test of a successes in n runs against b in m."""
    return float(fisher_exact([[a, n - a], [b, m - b]])[1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", choices=TASKS, required=True)
    ap.add_argument("--runs", type=int, help="default: the spec files' 50")
    ap.add_argument("--seed", type=int, help="default: the spec files' 7, which no sweep of docs/beyond.md used")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--db", default="/tmp/beyond.sqlite")
    args = ap.parse_args(argv)
    thesis, names = TASKS[args.task]
    acrobot = args.task == "acrobot"
    handstand = args.task == "handstand"
    measure = ("shortest swing-up mean (SD) [best, worst]" if acrobot else
               "evaluations to success mean (SD), median [best, worst]")
    test = "Welch" if acrobot else "Fisher"
    hold = " longest hold of unsolved runs, steps: median [worst, best] |" if handstand else ""
    print(f"| spec (examples/beyond/) | solved | {measure} |{hold} "
          f"{test} p vs default | {test} p vs thesis |\n|---|---:|---|{'---|' if handstand else ''}---:|---:|")
    base = None
    for name in names:
        runs = run(name, args.runs, args.seed, args.jobs, args.db)
        solved = sum(r["solved"] for r in runs)
        if acrobot:
            stats = swing_up_stats(runs)
            base = base or stats
            p_base, p_thesis, measure = welch(stats, base), welch(stats, ACROBOT_THESIS), shortest_swing_up(runs)
        else:
            base = base or (solved, len(runs))
            p_base = fisher(solved, len(runs), *base)
            p_thesis = fisher(solved, len(runs), *thesis) if thesis else None
            measure = evaluations(runs)
        thesis_p = "-" if p_thesis is None else f"{p_thesis:.3g}"
        held = f" {longest_hold(runs)} |" if handstand else ""
        print(f"| {name} | {solved}/{len(runs)} | {measure} |{held} {p_base:.3g} | {thesis_p} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
