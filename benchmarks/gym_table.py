"""IMRO, FGRN and the RNN on Gymnasium's classic-control tasks: the table of docs/gymnasium.md.

Runs ``grn run examples/gymnasium/<env>.toml --set model.name=<model> --runs R --workers W --json`` for every
(environment, model) pair, one experiment at a time, and prints a Markdown table: success rate, evaluations to
success mean (SD) and median, the median final return, and per run the wall time and the CPU time of all
processes (coordinator and workers; CPU time does not depend on what else the machine runs).

    python benchmarks/gym_table.py --runs 20 --workers 2 --db /tmp/gym-table.sqlite
"""
from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ENVS = ("cartpole", "mountain-car", "acrobot", "pendulum")
MODELS = ("imro", "fgrn", "rnn")


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_pair(env: str, model: str, runs: int, workers: int, db: str, seed: int) -> dict:
    """One experiment through the real command; its summary plus wall and CPU seconds."""
    cmd = [sys.executable, "-m", "grn.cli", "run", str(ROOT / "examples" / "gymnasium" / f"{env}.toml"),
           "--set", f"model.name={model}", "--runs", str(runs), "--seed", str(seed), "--workers", str(workers),
           "--json", "--db", db]
    cpu0, t0 = _children_cpu(), time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - cpu0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {proc.stderr.strip().splitlines()[-1:]}")
    summary = json.loads(proc.stdout)
    return {"env": env, "model": model, "summary": summary, "wall": wall, "cpu": cpu, "runs": runs,
            "command": f"grn run examples/gymnasium/{env}.toml --set model.name={model} --runs {runs} "
                       f"--seed {seed} --workers {workers}"}


def row(r: dict) -> str:
    s = r["summary"]
    solved = [x for x in s["runs"] if x["solved"]]
    evals = [x["evaluations_to_success"] for x in solved]
    if evals:
        sd = statistics.stdev(evals) if len(evals) > 1 else 0.0
        ev = f"{statistics.mean(evals):.0f} ({sd:.0f}), {statistics.median(evals):.0f}"
    else:
        ev = "-"
    final = statistics.median(x["best_fitness"] for x in s["runs"])
    return (f"| {r['env']} | {r['model']} | {len(solved)}/{r['runs']} | {ev} | {final:.0f} | "
            f"{r['wall'] / r['runs']:.1f} | {r['cpu'] / r['runs']:.1f} |")


HEADER = ("| environment | model | solved | evaluations to success mean (SD), median | median return | "
          "wall s/run | CPU s/run |\n|---|---|---:|---|---:|---:|---:|")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--db", default="/tmp/gym-table.sqlite")
    ap.add_argument("--envs", nargs="+", default=list(ENVS), choices=ENVS)
    ap.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    ap.add_argument("--json", help="also append each pair's result as a JSON line to this file")
    args = ap.parse_args(argv)
    print(HEADER, flush=True)
    for env in args.envs:
        for model in args.models:
            r = run_pair(env, model, args.runs, args.workers, args.db, args.seed)
            print(row(r), flush=True)
            if args.json:
                with open(args.json, "a", encoding="utf-8") as fh:
                    fh.write(json.dumps({k: v for k, v in r.items() if k != "summary"}
                                        | {"runs_detail": r["summary"]["runs"]}) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
