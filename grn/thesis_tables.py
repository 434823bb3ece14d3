"""The thesis's published numbers for the tables this product reproduces, and the spec of each row.

Each row: table, label, spec (ExperimentSpec data), metric and the thesis values. Metrics:
``evaluations`` (success %, evaluations to success), ``trajectory`` (shortest acrobot trajectory, Table 6.3),
``generalisation`` (Tables 7.5-7.6) and ``mountain`` (Table 7.7).
"""
from __future__ import annotations

from dataclasses import dataclass, field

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


ROWS: list[Row] = _t411() + _imro_rows()
