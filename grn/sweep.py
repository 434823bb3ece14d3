"""`grn sweep SPEC --vary KEY=V1,V2,...`: one experiment per combination of values, run through one pool, printed
as one row each beside the first combination (the baseline) with Fisher's exact test on success and the
Mann-Whitney U test on evaluations to success. Every experiment is stored; ``--resume`` keeps stored runs. The
runs go to a local process pool, or with ``--workers N`` / ``--connect ENDPOINT`` to a coordinator over Zenoh.
"""
from __future__ import annotations

import itertools
import json
import sys
import time

from coordinator.experiment import RunResult
from coordinator.local import run_experiments
from coordinator.report import compare, format_p
from coordinator.store import Store
from grn.bus_batch import run_specs_on_bus
from grn.bus_commands import on_running_bus
from protocol.spec import ExperimentSpec

__all__ = ["split_values", "variants", "main"]


def split_values(text: str) -> list[str]:
    """``1,2,[3, 4],"a,b"`` -> ``['1', '2', '[3, 4]', '"a,b"']``: commas inside brackets or quotes stay."""
    out, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(text[start:i].strip())
            start = i + 1
    out.append(text[start:].strip())
    if any(not v for v in out):
        raise ValueError(f"{text!r}: an empty value")
    return out


def variants(vary: list[str]) -> list[list[str]]:
    """The assignments of every combination of ``KEY=V1,V2`` values (cartesian product, first value first)."""
    axes = []
    for item in vary:
        key, sep, values = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--vary {item!r}: expected KEY=V1,V2,...")
        axes.append([f"{key.strip()}={v}" for v in split_values(values)])
    return [list(combo) for combo in itertools.product(*axes)]


def main(spec_of, args) -> int:
    """``spec_of(assignments)`` builds (and validates) one combination's spec."""
    try:
        combos = variants(args.vary)
    except ValueError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    specs: list[ExperimentSpec] = [spec_of(c) for c in combos]
    labels = [" ".join(c) for c in combos]
    done: dict[int, tuple[str, list[RunResult]]] = {}

    def finished(i: int, eid: str, runs: list[RunResult], note: str) -> None:
        done[i] = (eid, runs)
        print(f"done: {labels[i]} ({eid}{note})", file=sys.stderr, flush=True)

    if on_running_bus(args) or args.workers:
        code = run_specs_on_bus(args, specs, labels,
                                lambda i, eid, summary, note: finished(i, eid, _runs_of(summary), note))
        if code or len(done) < len(specs):
            return code or 1
    else:
        t0 = time.time()
        for i, eid, runs in run_experiments(specs, Store(args.db), jobs=args.jobs, resume=args.resume):
            finished(i, eid, runs, f", {time.time() - t0:.0f} s")
    base = (done[0][0], specs[0], done[0][1])
    rows = [{"set": combos[i], "comparison": compare(base, (done[i][0], specs[i], done[i][1]))}
            for i in range(len(specs))]
    if args.json:
        print(json.dumps(rows))
        return 0
    width = max(len(" ".join(r["set"])) for r in rows)
    print(f"{'values':{width}}  {'solved':>9}  {'evaluations to success':<34}  p success  p evaluations  experiment")
    for r in rows:
        c = r["comparison"]
        k, n = c["success"]["variant"]
        e = c["evaluations_to_success"]["variant"]
        evals = f"{e['mean']:.0f}({e['sd']:.0f}) med {e['median']:g}" if e["n"] else "-"
        same = r is rows[0]
        p_s = "base" if same else format_p(c["success"]["fisher_p"])
        p_e = "base" if same else format_p(c["evaluations_to_success"]["mann_whitney_p"])
        print(f"{' '.join(r['set']):{width}}  {k:>4}/{n:<4}  {evals:<34}  {p_s:>9}  {p_e:>13}  {c['variant']}")
    return 0


def _runs_of(summary: dict) -> list[RunResult]:
    """The runs of a coordinator's summary (:func:`coordinator.report.summary_object`) as RunResults."""
    return [RunResult(**r) for r in summary["runs"]]
