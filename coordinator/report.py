"""Thesis-style summaries of an experiment's runs (Tables 4.5, 6.2, 6.3, 7.5, 7.7) and Welch's t-test."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from coordinator.experiment import RunResult
from protocol.results_version import RESULTS_VERSION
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

    @classmethod
    def from_dict(cls, d: dict) -> Stat:
        """The inverse of :meth:`as_dict` (a summary's statistics block)."""
        return cls(d["mean"], d["sd"], d["median"], d["best"], d["worst"], d["n"])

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


def pooled(groups: list[Stat]) -> Stat:
    """Mean and sample SD (ddof = 1) of the union of groups known only by their n, mean and SD (empty groups
    skipped); median, best and worst are not recoverable and stay None."""
    groups = [g for g in groups if g.n > 0 and g.mean is not None]
    n = sum(g.n for g in groups)
    if n == 0:
        return Stat(None, None, None, None, None, 0)
    mean = sum(g.n * g.mean for g in groups) / n
    squares = sum((g.n - 1) * (g.sd or 0.0) ** 2 + g.n * (g.mean - mean) ** 2 for g in groups)
    return Stat(mean, math.sqrt(squares / (n - 1)) if n > 1 else 0.0, None, None, None, n)


def fisher_p(solved_a: int, n_a: int, solved_b: int, n_b: int) -> float | None:
    """Two-sided Fisher's exact test of two success counts (None when either sample is empty)."""
    if n_a == 0 or n_b == 0:
        return None
    return float(stats.fisher_exact([[solved_a, n_a - solved_a], [solved_b, n_b - solved_b]])[1])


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
        # a plant whose steps are not known from its fitness (a Gymnasium return) records 0: no trajectory row
        "best_trajectory": describe([r.best_steps for r in runs if r.solved and r.best_steps > 0]).as_dict(),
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


def summary_object(eid: str, spec: ExperimentSpec, runs: list[RunResult],
                   results_version: int | None = RESULTS_VERSION) -> dict:
    """The summary printed by ``grn run --json`` and, last, by ``grn watch --json``; ``results_version`` is that
    of the code that stored the runs (None: runs of several versions)."""
    out = {"experiment": eid, "results_version": results_version, "spec": spec.model_dump(mode="json"),
           "runs": [r.summary() for r in runs]}
    out.update(summarise(runs))
    return out


# ---- two experiments side by side (`grn compare`) -------------------------------------------------------------
def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def spec_differences(a: ExperimentSpec, b: ExperimentSpec) -> list[tuple[str, object, object]]:
    """(dotted key, value in a, value in b) for every spec value that differs, the title aside."""
    fa, fb = _flat(a.model_dump(mode="json")), _flat(b.model_dump(mode="json"))
    return [(k, fa.get(k), fb.get(k)) for k in sorted(set(fa) | set(fb))
            if k != "title" and fa.get(k) != fb.get(k)]


def _two_samples(a: list[float], b: list[float], *, higher_is_better: bool) -> dict:
    """Both samples described, Welch's t-test and the Mann-Whitney U test (two-sided; None when undefined)."""
    da, db = describe(a, higher_is_better=higher_is_better), describe(b, higher_is_better=higher_is_better)
    welch = mwu = None
    if da.n >= 2 and db.n >= 2:
        welch = welch_p(da, db.mean, db.sd or 0.0, db.n)
    if da.n >= 1 and db.n >= 1 and not (len(set(a)) == 1 and set(a) == set(b)):
        mwu = float(stats.mannwhitneyu(a, b, alternative="two-sided").pvalue)
    return {"baseline": da.as_dict(), "variant": db.as_dict(), "welch_p": welch, "mann_whitney_p": mwu}


def compare(baseline: tuple[str, ExperimentSpec, list[RunResult]],
            variant: tuple[str, ExperimentSpec, list[RunResult]]) -> dict:
    """Success rates (Fisher's exact test), evaluations to success over the solved runs and final fitness (Welch's
    t and Mann-Whitney U), trajectory lengths and generalisation scores where both have them."""
    (ea, sa, ra), (eb, sb, rb) = baseline, variant
    solved_a, solved_b = sum(r.solved for r in ra), sum(r.solved for r in rb)
    fisher = fisher_p(solved_a, len(ra), solved_b, len(rb))
    out = {
        "baseline": ea, "variant": eb,
        "differences": [{"key": k, "baseline": x, "variant": y} for k, x, y in spec_differences(sa, sb)],
        "success": {"baseline": [solved_a, len(ra)], "variant": [solved_b, len(rb)], "fisher_p": fisher},
        "evaluations_to_success": _two_samples([r.evaluations_to_success for r in ra if r.solved],
                                               [r.evaluations_to_success for r in rb if r.solved],
                                               higher_is_better=False),
        "final_fitness": _two_samples([r.best_fitness for r in ra], [r.best_fitness for r in rb],
                                      higher_is_better=True),
    }
    if sa.plant.name in ("acrobot", "mountain-car") and sb.plant.name == sa.plant.name:
        out["best_trajectory"] = _two_samples([r.best_steps for r in ra if r.solved],
                                              [r.best_steps for r in rb if r.solved], higher_is_better=False)
    ga = [r.generalisation["score"] for r in ra if r.generalisation is not None]
    gb = [r.generalisation["score"] for r in rb if r.generalisation is not None]
    if ga and gb:
        out["generalisation"] = _two_samples(ga, gb, higher_is_better=True)
    return out


def format_p(x: float | None) -> str:
    """A p-value as printed in our tables: three decimals, '<0.001', or '-' when undefined."""
    return "-" if x is None else ("<0.001" if x < 0.001 else f"{x:.3f}")


def format_comparison(c: dict) -> str:
    """:func:`compare`'s result as a plain-text table."""
    p = format_p

    def cell(s: dict) -> str:
        if not s["n"]:
            return "-"
        return f"{s['mean']:.1f}({s['sd']:.1f}) med {s['median']:g} [{s['best']:g}, {s['worst']:g}] n={s['n']}"

    diffs = "; ".join(f"{d['key']}: {d['baseline']} -> {d['variant']}" for d in c["differences"]) or "nothing"
    sa, sb = c["success"]["baseline"], c["success"]["variant"]
    rows = [("success", f"{sa[0]}/{sa[1]} ({100 * sa[0] / max(sa[1], 1):.0f}%)",
             f"{sb[0]}/{sb[1]} ({100 * sb[0] / max(sb[1], 1):.0f}%)", f"Fisher {p(c['success']['fisher_p'])}")]
    for key, label in (("evaluations_to_success", "evaluations to success"), ("final_fitness", "final fitness"),
                       ("best_trajectory", "shortest trajectory"), ("generalisation", "generalisation score")):
        if key in c:
            t = c[key]
            rows.append((label, cell(t["baseline"]), cell(t["variant"]),
                         f"Welch {p(t['welch_p'])}  Mann-Whitney {p(t['mann_whitney_p'])}"))
    w0, w1 = max(len(r[1]) for r in rows), max(len(r[2]) for r in rows)
    lines = [f"baseline  {c['baseline']}", f"variant   {c['variant']}", f"differs   {diffs}", "",
             f"{'':24}{'baseline':{w0}}  {'variant':{w1}}  p (two-sided)"]
    lines += [f"{r[0]:24}{r[1]:{w0}}  {r[2]:{w1}}  {r[3]}" for r in rows]
    return "\n".join(lines)
