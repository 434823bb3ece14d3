"""The thesis's published numbers for the tables this product reproduces, and the spec of each row.

Each row: table, label, spec (ExperimentSpec data), metric and the thesis values. Metrics:
``evaluations`` (success %, evaluations to success), ``trajectory`` (shortest acrobot trajectory, Table 6.3),
``generalisation`` (Tables 7.5-7.6) and ``mountain`` (Table 7.7).

This module is the one source of the rows' specs: ``grn reproduce`` builds them from :data:`ROWS` in memory
and writes no spec file. ``examples/thesis/<slug>.toml`` are copies for ``grn run`` / ``grn sweep`` (a test
holds them equal to :data:`ROWS`); after changing a row, regenerate them with

    python -m grn.thesis_tables --write examples/thesis

(``--check DIR`` lists the files that differ and exits 1).
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from pathlib import Path

# ALPS as in §4.3 (used for the RNN of Table 4.11): elitism 4, tournament over the whole pool.
ALPS_CH4 = {"name": "alps", "elitism": 4, "parent_pool_fraction": 1.0, "random_parent_probability": 0.0}
# ALPS as in §6.4 (IMRO, chapters 6-7): elitism 3, parents from each layer's top 40%, 1% random parents.
ALPS_CH6 = {"name": "alps"}


@dataclass(frozen=True)
class Row:
    table: str
    label: str
    slug: str
    spec: dict
    metric: str
    thesis: dict = field(default_factory=dict)


def _pole(name: str, length: float = 1.0, velocities: bool = True, **kw) -> dict:
    d = {"name": name, "velocities": velocities, **kw}
    if name == "single-pole":
        d["pole_length"] = length
    return d


def _spec(title: str, plant: dict, model: dict, search: dict, evaluations: int, runs: int = 50, **budget) -> dict:
    return {"title": title, "runs": runs, "seed": 1, "plant": plant, "model": model, "search": search,
            "budget": {"evaluations": evaluations, **budget}}


IMRO = {"name": "imro"}
RNN = {"name": "rnn"}


def _t411() -> list[Row]:
    # (label, plant, success %, final median, mean, SD, ets median, mean, SD)
    data = [
        ("SPB(0.5m)", _pole("single-pole", 0.5), 100, 100000, 100000, 0, 218, 314, 296),
        ("SPB(1.0m)", _pole("single-pole", 1.0), 100, 100000, 100000, 0, 292, 371, 258),
        ("SPB(2.0m)", _pole("single-pole", 2.0), 100, 100000, 100000, 0, 378, 530, 487),
        ("DPB", _pole("double-pole"), 12, 300, 12728, 32279, 7180, 6516, 1986),
        ("SPB(0.5m) NV", _pole("single-pole", 0.5, False), 100, 100000, 100000, 0, 437, 592, 530),
        ("SPB(1.0m) NV", _pole("single-pole", 1.0, False), 100, 100000, 100000, 0, 481, 588, 434),
        ("SPB(2.0m) NV", _pole("single-pole", 2.0, False), 100, 100000, 100000, 0, 682, 772, 621),
        ("DPB NV", _pole("double-pole", velocities=False), 0, 243, 272, 159, None, None, None),
    ]
    rows = []
    for label, plant, succ, fmed, fmean, fsd, emed, emean, esd in data:
        slug = "t4.11-rnn-" + label.lower().replace("(", "").replace(")", "").replace(" ", "-").replace(".", "")
        rows.append(Row("4.11", f"RNN {label}", slug, _spec(f"Table 4.11 RNN {label}", plant, RNN, ALPS_CH4, 10000),
                        "evaluations", {"success": succ, "final_median": fmed, "final_mean": fmean, "final_sd": fsd,
                                        "median": emed, "mean": emean, "sd": esd}))
    return rows


def _imro_rows() -> list[Row]:
    rows = [
        Row("6.1", "IMRO pattern 1", "t6.1-imro-pattern-1",
            _spec("Table 6.1 IMRO pattern 1", {"name": "pattern", "pattern": 1}, IMRO, ALPS_CH6, 10000),
            "evaluations", {"success": 100, "mean": 225, "sd": 255}),
        Row("6.1", "IMRO pattern 2", "t6.1-imro-pattern-2",
            _spec("Table 6.1 IMRO pattern 2", {"name": "pattern", "pattern": 2}, IMRO, ALPS_CH6, 10000),
            "evaluations", {"success": 100, "mean": 160, "sd": 119}),
        Row("6.1", "IMRO pattern 3", "t6.1-imro-pattern-3",
            _spec("Table 6.1 IMRO pattern 3", {"name": "pattern", "pattern": 3}, IMRO, ALPS_CH6, 10000),
            "evaluations", {"success": 100, "mean": 1168, "sd": 1142}),
        Row("6.2", "IMRO single pole", "t6.2-imro-spb",
            _spec("Table 6.2 IMRO single pole", _pole("single-pole"), IMRO, ALPS_CH6, 10000),
            "evaluations", {"success": 100, "mean": 156, "sd": 111, "best": 5, "worst": 589}),
        Row("6.2", "IMRO double pole", "t6.2-imro-dpb",
            _spec("Table 6.2 IMRO double pole", _pole("double-pole"), IMRO, ALPS_CH6, 10000),
            "evaluations", {"success": 100, "mean": 1677, "sd": 1261, "best": 245, "worst": 5719}),
        Row("6.3", "IMRO acrobot", "t6.3-imro-acrobot",
            _spec("Table 6.3 IMRO acrobot", {"name": "acrobot"}, IMRO, ALPS_CH6, 3000, stop_at_success=False),
            "trajectory", {"mean": 304.3, "sd": 41.2, "best": 255, "worst": 497}),
        Row("7.2", "IMRO single pole NV", "t7.2-imro-spb-nv",
            _spec("Table 7.2 IMRO single pole NV", _pole("single-pole", velocities=False), IMRO, ALPS_CH6, 10000),
            "evaluations", {"success": 100, "mean": 2283, "sd": 1433, "best": 63, "worst": 5840}),
        Row("7.2", "IMRO double pole NV", "t7.2-imro-dpb-nv",
            _spec("Table 7.2 IMRO double pole NV", _pole("double-pole", velocities=False), IMRO, ALPS_CH6, 10000),
            "evaluations", {"success": 0}),
    ]
    real = [("single pole", _pole("single-pole", output="real"), 266, 186, 9, 1179, 100),
            ("double pole", _pole("double-pole", output="real"), 3128, 1841, 404, 8646, 100),
            ("single pole NV", _pole("single-pole", velocities=False, output="real"), 1746, 1262, 55, 6520, 100),
            ("double pole NV", _pole("double-pole", velocities=False, output="real"), None, None, None, None, 0)]
    for label, plant, mean, sd, best, worst, succ in real:
        slug = "t7.4-imro-real-" + label.replace(" ", "-").lower()
        rows.append(Row("7.4", f"IMRO real output {label}", slug,
                        _spec(f"Table 7.4 IMRO real {label}", plant, IMRO, ALPS_CH6, 10000), "evaluations",
                        {"success": succ, "mean": mean, "sd": sd, "best": best, "worst": worst}))
    # Table 7.5: random starts, no elitism, success at 120,000 steps, evaluations not cut off, Whitley's test
    t75 = [("SPB, BB", _pole("single-pole", start="random", generalisation=True), 341, 271, 279, 247, 165, 217),
           ("SPB, R", _pole("single-pole", start="random", output="real", generalisation=True), 602, 656, 526, 234,
            147, 277),
           ("SPB(NV), BB", _pole("single-pole", velocities=False, start="random", generalisation=True), 47778, 30257,
            45452, 237, 70, 256),
           ("SPB(NV), R", _pole("single-pole", velocities=False, start="random", output="real",
                                generalisation=True), 45386, 30809, 38190, 239, 69, 262)]
    for label, plant, mean, sd, med, gmean, gsd, gmed in t75:
        slug = "t7.5-imro-" + label.lower().replace("(", "").replace(")", "").replace(", ", "-")
        rows.append(Row("7.5", f"IMRO random start {label}", slug,
                        _spec(f"Table 7.5 IMRO {label}", plant, IMRO, ALPS_CH6, 1_000_000), "generalisation",
                        {"success": 100, "mean": mean, "sd": sd, "median": med, "gen_mean": gmean, "gen_sd": gsd,
                         "gen_median": gmed}))
    t76 = [(0, 247, 165, 217, 234, 147, 277), (100, 326, 135, 346, 313, 133, 316),
           (500, 414, 126, 459, 330, 162, 399), (1000, 414, 123, 439, 358, 151, 386)]
    for extra, bbm, bbs, bbmed, rm, rs, rmed in t76:
        for out, m, s, med in (("bang-bang", bbm, bbs, bbmed), ("real", rm, rs, rmed)):
            tag = "BB" if out == "bang-bang" else "R"
            rows.append(Row("7.6", f"IMRO SPB {tag} +{extra}", f"t7.6-imro-spb-{tag.lower()}-{extra}",
                            _spec(f"Table 7.6 IMRO SPB {tag} +{extra}",
                                  _pole("single-pole", start="random", output=out, generalisation=True), IMRO,
                                  ALPS_CH6, 1_000_000, after_success=extra),
                            "generalisation", {"gen_mean": m, "gen_sd": s, "gen_median": med}))
    rows.append(Row("7.7", "IMRO mountain car", "t7.7-imro-mountain-car",
                    _spec("Table 7.7 IMRO mountain car", {"name": "mountain-car", "generalisation": True}, IMRO,
                          ALPS_CH6, 5000, runs=100, stop_at_success=False),
                    "mountain", {"gen_mean": 77.2, "gen_sd": 34.5, "gen_median": 100, "len_mean": 67.9,
                                 "len_sd": 37.0, "len_solved_mean": 87.4, "len_solved_sd": 20.8}))
    return rows


# ---- FGRN (Tables 3.3-6.3) and IMRO(Landscape) (Tables 7.1-7.3) ----------------------------------------------
FGA = {"name": "fga"}
# §4.2: the original FGRN (inputs in [0, 1]); §4.4: negative inputs; §4.4 doubled range; §4.5: + CT check.
FGRN_ORIGINAL = {"name": "fgrn"}
FGRN_NEGATIVE = {"name": "fgrn", "input_range": "symmetric"}
# The published ppsn2012 code cannot run the doubled range (its controller rejects inputs above 1), so Table 4.9
# came from another version of it: §3.1.4's merge as written, not the code's copy rule (as for Table 3.3)
FGRN_DOUBLE = {"name": "fgrn", "input_range": "double", "lone_protein": "black-zero"}
FGRN_CHECK = {"name": "fgrn", "input_range": "symmetric", "behavioural_ct_check": True}
# §6.4: the §4.5 system without genome-level mutations
FGRN_CH6 = {**FGRN_CHECK, "genome_mutations": False}
CH4_POLES = [("SPB(0.5m)", _pole("single-pole", 0.5)), ("SPB(1.0m)", _pole("single-pole", 1.0)),
             ("SPB(2.0m)", _pole("single-pole", 2.0)), ("DPB", _pole("double-pole")),
             ("SPB(0.5m) NV", _pole("single-pole", 0.5, False)), ("SPB(1.0m) NV", _pole("single-pole", 1.0, False)),
             ("SPB(2.0m) NV", _pole("single-pole", 2.0, False)), ("DPB NV", _pole("double-pole", velocities=False))]
# per table: (model, search, rows of (success %, final median, mean, SD, ets median, mean, SD))
CH4_TABLES = {
    "4.5": ("fga", FGRN_ORIGINAL, FGA, [(94, 100000, 94103, 23343, 2612, 3296, 2197),
                                        (82, 100000, 82513, 37342, 2140, 2673, 1614),
                                        (86, 100000, 87147, 32195, 2206, 2607, 1392),
                                        (0, 80, 79, 35, None, None, None),
                                        (24, 251, 24221, 42584, 5982, 6038, 2324),
                                        (20, 250, 21918, 39619, 5112, 4993, 2284),
                                        (22, 253, 22229, 41303, 3720, 5109, 2407),
                                        (0, 35, 38, 7, None, None, None)]),
    "4.6": ("alps", FGRN_ORIGINAL, ALPS_CH4, [(96, 100000, 96430, 17542, 2339, 2947, 2215),
                                              (96, 100000, 96801, 15677, 2247, 2955, 2277),
                                              (96, 100000, 98127, 10845, 3081, 3177, 2096),
                                              (0, 69, 69, 19, None, None, None),
                                              (28, 3245, 32123, 43136, 6991, 6145, 2531),
                                              (14, 264, 17216, 34437, 8822, 7973, 2037),
                                              (34, 1497, 38408, 46815, 6155, 5551, 2276),
                                              (0, 35, 35, 3, None, None, None)]),
    "4.8": ("negative", FGRN_NEGATIVE, ALPS_CH4, [(100, 100000, 100000, 0, 593, 756, 818),
                                                  (100, 100000, 100000, 0, 832, 957, 732),
                                                  (100, 100000, 100000, 0, 609, 676, 546),
                                                  (0, 47, 51, 12, None, None, None),
                                                  (4, 193, 4759, 19539, 8185, 8185, 1544),
                                                  (10, 222, 10448, 29866, 4766, 5368, 2353),
                                                  (14, 195, 14335, 34574, 3283, 4310, 2597),
                                                  (0, 26, 27, 3, None, None, None)]),
    "4.9": ("double", FGRN_DOUBLE, ALPS_CH4, [(88, 100000, 91491, 26659, 3365, 3916, 2303),
                                              (82, 100000, 82936, 36511, 3660, 3540, 2072),
                                              (68, 100000, 69757, 44311, 3917, 4392, 2470),
                                              (0, 41, 47, 17, None, None, None),
                                              (44, 36172, 50677, 46400, 5193, 5130, 2802),
                                              (54, 100000, 58793, 46871, 5467, 5928, 2852),
                                              (66, 100000, 68797, 45198, 5436, 5501, 2120),
                                              (0, 33, 35, 9, None, None, None)]),
    "4.10": ("ctcheck", FGRN_CHECK, ALPS_CH4, [(100, 100000, 100000, 0, 408, 559, 487),
                                               (100, 100000, 100000, 0, 355, 438, 383),
                                               (100, 100000, 100000, 0, 335, 502, 454),
                                               (0, 125, 126, 17, None, None, None),
                                               (100, 100000, 100000, 0, 1780, 1997, 1337),
                                               (100, 100000, 100000, 0, 2059, 2396, 1561),
                                               (100, 100000, 100000, 0, 1906, 2179, 1515),
                                               (0, 45, 46, 8, None, None, None)]),
}


def _slug(text: str) -> str:
    return text.lower().replace("(", "").replace(")", "").replace(" ", "-").replace(".", "")


def _fgrn_rows() -> list[Row]:
    # Table 3.3: FGA, 100 runs of 1,000 generations (100 evaluations each); all mutations at 0.01 (§3.3.2).
    # The pi runs predate the ppsn2012 code (its experiments.rb lists pi as TODO; the §6.4 footnote gives it for
    # chapters 4-6), so they take §3.1.4's merge as written (black pixels carry 0), not the code's copy rule.
    pi_model = {**FGRN_ORIGINAL, "behavioural_ct_check": True, "mutation_scheme": "per-field", "mutation_rate": 0.01,
                "lone_protein": "black-zero"}
    rows = [
        Row("3.3", "FGRN pi experiment 1 (binary)", "t3.3-fgrn-pi-binary",
            _spec("Table 3.3 FGRN pi binary", {"name": "pi", "mode": "binary"}, pi_model, FGA, 100_000, runs=100,
                  stop_at_success=False),
            "pi", {"median": 3.1411, "best": 3.1415926}),
        Row("3.3", "FGRN pi experiment 2 (series)", "t3.3-fgrn-pi-series",
            _spec("Table 3.3 FGRN pi series", {"name": "pi", "mode": "series"}, pi_model, FGA, 100_000, runs=100,
                  stop_at_success=False),
            "pi", {"median": 3.141592658, "best": 3.141592653589793, "median_decimals": 8, "best_decimals": 15}),
    ]
    for table, (tag, model, search, data) in CH4_TABLES.items():
        for (label, plant), (succ, fmed, fmean, fsd, emed, emean, esd) in zip(CH4_POLES, data):
            rows.append(Row(table, f"FGRN {label}", f"t{table}-fgrn-{tag}-{_slug(label)}",
                            _spec(f"Table {table} FGRN {label}", plant, model, search, 10000), "evaluations",
                            {"success": succ, "final_median": fmed, "final_mean": fmean, "final_sd": fsd,
                             "median": emed, "mean": emean, "sd": esd}))
    # Table 5.3: the §4.5 system and GA with each protein encoding: SPB(1.0 m) and the three patterns
    t53 = {"fractal": [(100, 438, 383), (100, 3703, 3838), (100, 1475, 1346), (26, 12012, 4118)],
           "landscape": [(100, 326, 348), (100, 3663, 3948), (100, 1125, 1128), (30, 12782, 5123)],
           "mondrian-1": [(100, 431, 349), (94, 5317, 3954), (100, 1120, 944), (30, 9754, 5123)],
           "mondrian-2": [(100, 534, 404), (94, 6782, 4710), (100, 2072, 1843), (28, 9392, 4751)],
           "mondrian-4": [(100, 980, 696), (86, 8690, 4873), (98, 2343, 1986), (16, 10847, 2741)]}
    problems = [("SPB", _pole("single-pole")), ("pattern 1", {"name": "pattern", "pattern": 1}),
                ("pattern 2", {"name": "pattern", "pattern": 2}), ("pattern 3", {"name": "pattern", "pattern": 3})]
    for enc, cells in t53.items():
        name, _, portions = enc.partition("-")
        model = {**FGRN_CHECK, "encoding": name, **({"mondrian_portions": int(portions)} if portions else {})}
        for (label, plant), (succ, mean, sd) in zip(problems, cells):
            # the pattern runs went past 10,000 evaluations: pattern 3's means exceed it, and Mondrian-2/-4
            # pattern 1's SDs (4710, 4873) are above the largest a mean of 6782/8690 allows within [0, 10000];
            # budget 20,000 for every pattern row (assumed, §5.4 gives none)
            budget = 20_000 if label.startswith("pattern") else 10_000
            rows.append(Row("5.3", f"FGRN {enc} {label}", f"t5.3-fgrn-{enc}-{_slug(label)}",
                            _spec(f"Table 5.3 FGRN {enc} {label}", plant, model, ALPS_CH4, budget), "evaluations",
                            {"success": succ, "mean": mean, "sd": sd}))
    # Tables 6.1-6.3, FGRN column: §6.4 (ALPS of §6.4, the §4.5 system, no genome-level mutations)
    acrobot_fgrn = {**FGRN_CH6}
    rows += [
        Row("6.1", "FGRN pattern 1", "t6.1-fgrn-pattern-1",
            _spec("Table 6.1 FGRN pattern 1", {"name": "pattern", "pattern": 1}, FGRN_CH6, ALPS_CH6, 10000),
            "evaluations", {"success": 100, "mean": 2434, "sd": 2271}),
        Row("6.1", "FGRN pattern 2", "t6.1-fgrn-pattern-2",
            _spec("Table 6.1 FGRN pattern 2", {"name": "pattern", "pattern": 2}, FGRN_CH6, ALPS_CH6, 10000),
            "evaluations", {"success": 100, "mean": 1073, "sd": 1102}),
        Row("6.1", "FGRN pattern 3", "t6.1-fgrn-pattern-3",
            # a mean of 9554(4986) over solved runs cannot come from a 10,000 budget: 20,000 as in Table 5.3
            _spec("Table 6.1 FGRN pattern 3", {"name": "pattern", "pattern": 3}, FGRN_CH6, ALPS_CH6, 20000),
            "evaluations", {"success": 68, "mean": 9554, "sd": 4986}),
        Row("6.2", "FGRN single pole", "t6.2-fgrn-spb",
            _spec("Table 6.2 FGRN single pole", _pole("single-pole"), FGRN_CH6, ALPS_CH6, 10000),
            "evaluations", {"success": 100, "mean": 306, "sd": 303, "best": 35, "worst": 2005}),
        Row("6.2", "FGRN double pole", "t6.2-fgrn-dpb",
            _spec("Table 6.2 FGRN double pole", _pole("double-pole"), FGRN_CH6, ALPS_CH6, 10000),
            "evaluations", {"success": 0}),  # its best controller balanced 228 steps (§6.4.1)
        Row("6.3", "FGRN acrobot", "t6.3-fgrn-acrobot",
            _spec("Table 6.3 FGRN acrobot", {"name": "acrobot"}, acrobot_fgrn, ALPS_CH6, 3000, stop_at_success=False),
            "trajectory", {"mean": 435.7, "sd": 172.1, "best": 270, "worst": 1050}),
    ]
    # Tables 7.1-7.3, IMRO(Landscape) column
    land = {"name": "imro", "protein": "landscape"}
    t71 = [(1, 143, 109), (2, 216, 186), (3, 1102, 958)]
    for k, mean, sd in t71:
        rows.append(Row("7.1", f"IMRO(Landscape) pattern {k}", f"t7.1-imrol-pattern-{k}",
                        _spec(f"Table 7.1 IMRO(Landscape) pattern {k}", {"name": "pattern", "pattern": k}, land,
                              ALPS_CH6, 10000), "evaluations", {"success": 100, "mean": mean, "sd": sd}))
    t72 = [("single pole", _pole("single-pole"), 100, 143, 121, 4, 497),
           ("double pole", _pole("double-pole"), 92, 3324, 1674, 237, 7438),
           ("single pole NV", _pole("single-pole", velocities=False), 100, 2241, 1736, 241, 7756),
           ("double pole NV", _pole("double-pole", velocities=False), 0, None, None, None, None)]
    for label, plant, succ, mean, sd, best, worst in t72:
        rows.append(Row("7.2", f"IMRO(Landscape) {label}", f"t7.2-imrol-{_slug(label)}",
                        _spec(f"Table 7.2 IMRO(Landscape) {label}", plant, land, ALPS_CH6, 10000), "evaluations",
                        {"success": succ, "mean": mean, "sd": sd, "best": best, "worst": worst}))
    rows.append(Row("7.3", "IMRO(Landscape) acrobot", "t7.3-imrol-acrobot",
                    _spec("Table 7.3 IMRO(Landscape) acrobot", {"name": "acrobot"}, land, ALPS_CH6, 3000,
                          stop_at_success=False), "trajectory", {"mean": 335.8, "sd": 43.6, "best": 272, "worst": 442}))
    return rows


ROWS: list[Row] = _t411() + _imro_rows() + _fgrn_rows()

# The thesis's published code never passed the pole length on to the plant (every single-pole run used the
# 1.0 m pole), so in these tables its SPB(0.5m), SPB(1.0m) and SPB(2.0m) rows are three samples of one
# experiment: our 1.0 m row is also compared with the three pooled (150 runs).
POLE_LENGTH_TABLES = ("4.5", "4.6", "4.8", "4.9", "4.10", "4.11")


def pole_length_siblings(row: Row, rows: list[Row] = ROWS) -> list[Row]:
    """For an SPB(1.0m) row of a chapter-4 table: the thesis's 0.5 / 1.0 / 2.0 m rows of the same table and
    inputs (the same experiment in its code); otherwise []."""
    if row.table not in POLE_LENGTH_TABLES or "SPB(1.0m)" not in row.label:
        return []
    labels = [row.label.replace("1.0m", length) for length in ("0.5m", "1.0m", "2.0m")]
    return [r for label in labels for r in rows if r.table == row.table and r.label == label]


def to_toml(data: dict, prefix: str = "") -> str:
    """A small TOML writer for specs (nested tables of scalars)."""
    scalars = {k: v for k, v in data.items() if not isinstance(v, dict)}
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    lines = [f"[{prefix}]"] if prefix and scalars else []
    lines += [f"{k} = {_toml_value(v)}" for k, v in scalars.items()]
    out = "\n".join(lines)
    for k, v in tables.items():
        out += ("\n\n" if out else "") + to_toml(v, f"{prefix}.{k}" if prefix else k)
    return out


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(v)


GENERATED = "written by `python -m grn.thesis_tables --write`; grn reproduce reads grn/thesis_tables.py, not this file"


def spec_file_text(row: Row) -> str:
    """The example file of ``row``: comments naming the row and the file's source, then its spec as TOML."""
    return f"# Thesis Table {row.table}: {row.label}\n# {GENERATED}\n" + to_toml(row.spec) + "\n"


def spec_file_differences(directory: Path, rows: list[Row] = ROWS) -> list[str]:
    """What keeps ``directory``'s ``*.toml`` files from being exactly :func:`spec_file_text` of ``rows``."""
    directory = Path(directory)
    wanted = {f"{row.slug}.toml": spec_file_text(row) for row in rows}
    present = {p.name for p in directory.glob("*.toml")}
    out = [f"missing {directory / name}" for name in sorted(wanted.keys() - present)]
    out += [f"not a row of grn/thesis_tables.py: {directory / name}" for name in sorted(present - wanted.keys())]
    out += [f"differs from its row: {directory / name}" for name in sorted(wanted.keys() & present)
            if (directory / name).read_text() != wanted[name]]
    return out


def write_spec_files(directory: Path, rows: list[Row] = ROWS) -> list[Path]:
    """Write every row's example file into ``directory`` (created if needed); returns the files written."""
    from protocol.spec import parse_spec
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    files = []
    for row in rows:
        parse_spec(row.spec)  # a row that is not a valid spec fails here, before its file is written
        files.append(directory / f"{row.slug}.toml")
        files[-1].write_text(spec_file_text(row))
    return files


def main(argv: list[str] | None = None) -> int:
    """Maintainer command: ``python -m grn.thesis_tables --write DIR`` or ``--check DIR``."""
    p = argparse.ArgumentParser(prog="python -m grn.thesis_tables", description="the thesis rows' spec files")
    how = p.add_mutually_exclusive_group(required=True)
    how.add_argument("--write", metavar="DIR", help="write one TOML spec per row into DIR (examples/thesis)")
    how.add_argument("--check", metavar="DIR", help="list the files of DIR that differ from the rows; exit 1 if any")
    args = p.parse_args(argv)
    if args.write:
        files = write_spec_files(Path(args.write))
        print(f"wrote {len(files)} spec files into {args.write}")
        stale = [d for d in spec_file_differences(Path(args.write)) if d.startswith("not a row")]
        for line in stale:
            print(line, file=sys.stderr)
        return 0
    problems = spec_file_differences(Path(args.check))
    for line in problems:
        print(line)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
