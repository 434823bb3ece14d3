"""Our ALPS against an independent port of the original code's (``tests/code_alps.py``) on a real experiment.

    python benchmarks/alps_vs_original.py examples/thesis/t6.2-imro-dpb.toml [--runs 100]

Both run the spec's plant and model with the original code's ALPS settings (layer 25, elitism 4, tournament of
4 over the whole layer and the one below, age gap 10, polynomial ageing, 10 layers); ours through its spec
options, the port in place of the search. Prints both rows and Fisher's / Mann-Whitney's p-values. Measured on
IMRO double pole, 100 runs each: port 42% in 5396(2661), ours 36% in 5835(2987), p = 0.47 / 0.56.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from code_alps import CODE_SETTINGS, CodeALPS  # noqa: E402

from coordinator.experiment import RunDriver, run_one  # noqa: E402
from coordinator.report import compare, format_comparison  # noqa: E402
from protocol.spec import load_spec  # noqa: E402
from workers.evaluate import evaluate  # noqa: E402


def port_run(spec, run: int):
    """One run with the port as the search (its own random stream, so not the same runs as ours)."""
    driver = RunDriver(spec, run, chunk=None)
    driver.search = CodeALPS(driver.model, np.random.default_rng([spec.seed, run, 1]))
    while (req := driver.request()) is not None:
        driver.deliver(evaluate(driver.task, driver.model, req.genomes, req.starts, req.seeds).fitness)
    return driver.result()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("spec")
    p.add_argument("--runs", type=int, default=100)
    args = p.parse_args()
    spec = load_spec(args.spec, [f"search.{k}={v}" for k, v in CODE_SETTINGS.items()] + [f"runs={args.runs}"])
    ours = [run_one(spec, r, evaluate) for r in range(args.runs)]
    port = [port_run(spec, r) for r in range(args.runs)]
    print(format_comparison(compare(("ours (code settings)", spec, ours), ("original ALPS, ported", spec, port))))


if __name__ == "__main__":
    main()
