"""Thesis-style summaries of an experiment's runs (Tables 4.5, 6.2, 6.3, 7.5, 7.7) and Welch's t-test."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from coordinator.experiment import RunResult
from protocol.spec import ExperimentSpec


@dataclass(frozen=True)
class Stat:
    mean: float | None
    sd: float | None
    median: float | None
    best: float | None
    worst: float | None
    n: int

    def as_dict(self) -> dict:
        return {"mean": self.mean, "sd": self.sd, "median": self.median, "best": self.best, "worst": self.worst,
                "n": self.n}

    def mean_sd(self, digits: int = 0) -> str:
        if self.mean is None:
            return "-"
        sd = 0.0 if self.sd is None else self.sd
        return f"{self.mean:.{digits}f}({sd:.{digits}f})"


def describe(values, *, higher_is_better: bool = False) -> Stat:
    """Mean, sample SD (ddof = 1), median, best and worst of a list (empty -> Nones)."""
    v = np.asarray([x for x in values if x is not None], dtype=np.float64)
    if v.size == 0:
        return Stat(None, None, None, None, None, 0)
    sd = float(v.std(ddof=1)) if v.size > 1 else 0.0
    best, worst = (v.max(), v.min()) if higher_is_better else (v.min(), v.max())
    return Stat(float(v.mean()), sd, float(np.median(v)), float(best), float(worst), int(v.size))


def welch_p(a: Stat, mean_b: float, sd_b: float, n_b: int) -> float | None:
    """Two-sided Welch's t-test p-value from summary statistics (ours vs the thesis's)."""
    if a.mean is None or a.n < 2 or n_b < 2:
        return None
    if (a.sd or 0.0) == 0.0 and sd_b == 0.0:
        return 1.0 if a.mean == mean_b else 0.0
    res = stats.ttest_ind_from_stats(a.mean, a.sd or 0.0, a.n, mean_b, sd_b, n_b, equal_var=False)
    p = float(res.pvalue)
    return None if math.isnan(p) else p


def summarise(runs: list[RunResult]) -> dict:
    """The numbers of a thesis table row, as a plain dict."""
    solved = [r for r in runs if r.solved]
    ets = describe([r.evaluations_to_success for r in solved])
    final = describe([r.best_fitness for r in runs], higher_is_better=True)
    out = {
        "run_count": len(runs),
        "success_rate": len(solved) / len(runs) if runs else 0.0,
        "evaluations_to_success": ets.as_dict(),
        "final_fitness": final.as_dict(),
        "best_trajectory": describe([r.best_steps for r in runs if r.solved]).as_dict(),
    }
    gens = [r.generalisation for r in runs if r.generalisation is not None]
    if gens:
        out["generalisation"] = describe([g["score"] for g in gens], higher_is_better=True).as_dict()
        out["generalisation_percent"] = describe([100.0 * g["score"] / g["states"] for g in gens],
                                                 higher_is_better=True).as_dict()
        out["generalisation_length"] = describe([g["mean_length"] for g in gens]).as_dict()
        out["generalisation_length_solved"] = describe(
            [g["mean_length"] for g in gens if g["score"] == g["states"]]).as_dict()
    return out


def format_table(title: str, summary: dict) -> str:
    """A plain-text table in the thesis's layout."""
    e = summary["evaluations_to_success"]
    f = summary["final_fitness"]

    def n(x, d=0):
        return "-" if x is None else f"{x:.{d}f}"

    lines = [title, "",
             f"  runs {summary['run_count']}   success {100 * summary['success_rate']:.0f}%",
             f"  final fitness          median {n(f['median'])}  mean {n(f['mean'])}  SD {n(f['sd'])}",
             f"  evaluations to success mean(SD) {n(e['mean'])}({n(e['sd'])})  median {n(e['median'])}  "
             f"best {n(e['best'])}  worst {n(e['worst'])}"]
    t = summary["best_trajectory"]
    if t["n"]:
        lines.append(f"  best trajectory steps  mean(SD) {n(t['mean'], 1)}({n(t['sd'], 1)})  best {n(t['best'])}  "
                     f"worst {n(t['worst'])}")
    if "generalisation" in summary:
        g = summary["generalisation"]
        gp = summary["generalisation_percent"]
        gl = summary["generalisation_length"]
        lines.append(f"  generalisation score   mean(SD) {n(g['mean'])}({n(g['sd'])})  median {n(g['median'])}  "
                     f"best {n(g['best'])}  worst {n(g['worst'])}   ({n(gp['mean'], 1)}% of states)")
        lines.append(f"  generalisation length  mean(SD) {n(gl['mean'], 1)}({n(gl['sd'], 1)})")
    return "\n".join(lines)


def summary_object(eid: str, spec: ExperimentSpec, runs: list[RunResult]) -> dict:
    """The summary printed by ``grn run --json`` and, last, by ``grn watch --json``."""
    out = {"experiment": eid, "spec": spec.model_dump(mode="json"), "runs": [r.summary() for r in runs]}
    out.update(summarise(runs))
    return out
