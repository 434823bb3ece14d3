"""Golden values: results pinned to numbers derived once, so that a change of code that alters any result fails
here (every other determinism test compares two runs of the same code).

How they were produced: for each spec of SPECS, :func:`derive` on x86_64 with numpy 2.4.6 and numba 0.68.1
(``python -c "from tests.test_golden import derive, SPECS; [print(repr(k), derive(k)) for k in SPECS]"``), its
output written into GOLDEN; the tests below compute the same four parts separately:

- ``starts``: ``Task.starts(seed, run 0, evaluation indices 0 .. FIRST - 1)``, the start states;
- ``seeds``: ``plants.registry.evaluation_seeds`` of the same (seed, run, indices), the evaluations' own random
  streams;
- ``first_generation``: the fitness of the first request of ``RunDriver(spec, 0)`` (the whole first generation,
  as the coordinator asks for it), evaluated by ``workers.evaluate.evaluate`` (coordinator/experiment.py);
- ``run``: ``run_one(spec, 0, evaluate)`` with the spec's small budget: solved, evaluations to success,
  evaluations, best fitness and the best-so-far curve.

Specs are added (with their digest updated) only when the values they pin are already this version's: the
double-pole, mountain-car and pi entries were derived identically by the code before and after the plants moved
into one module each (plants/interface.py), and the pendulum is a plant of this version. A change to any value
is a change of results: bump ``RESULTS_VERSION`` (protocol/results_version.py) in the
same commit, re-derive the values and add their digest to DIGESTS under the new version. Stored runs of the
old version are then never mixed with the new ones (``--resume`` and ``grn reproduce --stored`` refuse them).

Equality is exact: integers, and floats by ``==`` (written by ``repr``, which round-trips). These bits hold on
any machine running the same compiled code: the random start states are numpy's uniform doubles through one
IEEE multiplication (``math.radians``); the fitnesses are step counts and matched activations (integers held in
doubles); numba compiles without fastmath (no FMA contraction, no reassociation), so a trajectory could change
only if a libm ``sin`` or ``cos`` differed in a last bit exactly where it flips a failure step.
"""
from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from coordinator.experiment import RunDriver, run_one
from plants.registry import evaluation_seeds
from protocol.results_version import RESULTS_VERSION
from protocol.spec import ExperimentSpec, parse_spec
from workers.evaluate import evaluate

FIRST = 3   # evaluation indices whose start states and seeds are pinned

SPECS = {
    "imro-single-pole": {"seed": 11, "plant": {"name": "single-pole"}, "model": {"name": "imro"},
                         "budget": {"evaluations": 2000}},
    "imro-single-pole-random-start": {"seed": 12, "plant": {"name": "single-pole", "start": "random"},
                                      "model": {"name": "imro"}, "budget": {"evaluations": 2000}},
    "fgrn-pattern-1": {"seed": 13, "plant": {"name": "pattern", "pattern": 1}, "model": {"name": "fgrn"},
                       "budget": {"evaluations": 3000}},
    "imro-acrobot": {"seed": 14, "plant": {"name": "acrobot"}, "model": {"name": "imro"},
                     "budget": {"evaluations": 300, "stop_at_success": False}},
    "imro-double-pole": {"seed": 15, "plant": {"name": "double-pole"}, "model": {"name": "imro"},
                         "budget": {"evaluations": 300, "stop_at_success": False}},
    "imro-mountain-car": {"seed": 16, "plant": {"name": "mountain-car"}, "model": {"name": "imro"},
                          "budget": {"evaluations": 200, "stop_at_success": False}},
    "fgrn-pi-binary": {"seed": 17, "plant": {"name": "pi", "mode": "binary"}, "model": {"name": "fgrn"},
                       "budget": {"evaluations": 300}},
    "fgrn-pi-series": {"seed": 18, "plant": {"name": "pi", "mode": "series"}, "model": {"name": "fgrn"},
                       "budget": {"evaluations": 200}},
    "imro-pendulum": {"seed": 19, "plant": {"name": "pendulum"}, "model": {"name": "imro"},
                      "budget": {"evaluations": 150}},
}

GOLDEN: dict[str, dict] = {
    "imro-single-pole": {
        "starts": [[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]],
        "seeds": [9156139535930675790, 4607008181412066447, 403407271160130391],
        "first_generation": [10.0, 8.0, 8.0, 10.0, 8.0, 36.0, 8.0, 10.0, 32.0, 8.0, 8.0, 30.0, 8.0, 8.0, 8.0, 34.0,
                             8.0, 8.0, 24.0, 10.0, 8.0, 8.0, 8.0, 8.0, 8.0],
        "run": {"solved": True, "evaluations_to_success": 133, "evaluations": 133,
                "best_fitness": 100000.0,
                "curve": [(1, 10.0), (6, 36.0), (41, 2006.0), (55, 2440.0), (82, 2572.0), (111, 10151.0),
                          (130, 15786.0), (133, 100000.0)]},
    },
    "imro-single-pole-random-start": {
        "starts": [[-1.1960426010794587, 0.8935058857188491, -0.13013717300666505, -0.01679226248289362],
                   [0.7189913140475372, -0.5849666755910117, 0.008604031861362972, -0.00816867952476739],
                   [-0.33925256922611124, -0.6601687092010156, -0.1585230903519806, 0.02291152759462368]],
        "seeds": [8037638840789614134, 931119869557827060, 459964403261040491],
        "first_generation": [11.0, 8.0, 29.0, 3.0, 9.0, 58.0, 9.0, 6.0, 12.0, 9.0, 9.0, 6.0, 21.0, 7.0, 11.0, 11.0,
                             12.0, 13.0, 8.0, 5.0, 12.0, 10.0, 209.0, 4.0, 9.0],
        "run": {"solved": True, "evaluations_to_success": 103, "evaluations": 103,
                "best_fitness": 120000.0,
                "curve": [(1, 11.0), (3, 29.0), (6, 58.0), (23, 209.0), (60, 235.0), (88, 236.0), (96, 957.0),
                          (103, 120000.0)]},
    },
    "fgrn-pattern-1": {
        "starts": [[0.0], [0.0], [0.0]],
        "seeds": [7792940675143205430, 6593056568914707040, 5325651538074763387],
        "first_generation": [6.0, 5.0, 5.0, 6.0, 6.0, 6.0, 2.0, 6.0, 5.0, 4.0, 6.0, 4.0, 5.0, 6.0, 6.0, 5.0, 4.0, 6.0,
                             5.0, 5.0, 5.0, 5.0, 6.0, 4.0, 5.0],
        "run": {"solved": True, "evaluations_to_success": 1507, "evaluations": 1507,
                "best_fitness": 10.0,
                "curve": [(1, 6.0), (43, 8.0), (1507, 10.0)]},
    },
    "imro-acrobot": {
        "starts": [[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]],
        "seeds": [1866237495933297943, 3984369510181159560, 3477734475189112146],
        "first_generation": [-4000.0, -4000.0, -4000.0, -4000.0, -4000.0, -4000.0, -4000.0, -4000.0, -4000.0, -4000.0,
                             -4000.0, -1889.0, -4000.0, -4000.0, -4000.0, -4000.0, -4000.0, -4000.0, -4000.0, -4000.0,
                             -4000.0, -4000.0, -4000.0, -4000.0, -4000.0],
        "run": {"solved": True, "evaluations_to_success": 12, "evaluations": 300,
                "best_fitness": -441.0,
                "curve": [(1, -4000.0), (12, -1889.0), (57, -1701.0), (59, -1495.0), (85, -1322.0), (110, -891.0),
                          (217, -784.0), (219, -441.0)]},
    },
    "imro-double-pole": {
        "starts": [[0.0, 0.0, 0.06981317007977318, 0.0, 0.0, 0.0], [0.0, 0.0, 0.06981317007977318, 0.0, 0.0, 0.0],
                   [0.0, 0.0, 0.06981317007977318, 0.0, 0.0, 0.0]],
        "seeds": [2585064436878459182, 5155903662510158408, 5320073315037064119],
        "first_generation": [6.0, 4.0, 30.0, 6.0, 11.0, 4.0, 6.0, 4.0, 14.0, 4.0, 4.0, 6.0, 8.0, 21.0, 4.0, 4.0, 6.0,
                             4.0, 4.0, 4.0, 8.0, 4.0, 4.0, 9.0, 4.0],
        "run": {"solved": False, "evaluations_to_success": None, "evaluations": 300,
                "best_fitness": 9534.0,
                "curve": [(1, 6.0), (3, 30.0), (59, 32.0), (68, 218.0), (125, 326.0), (131, 402.0), (179, 673.0),
                          (194, 1283.0), (206, 1676.0), (212, 1691.0), (235, 2200.0), (293, 9534.0)]},
    },
    "imro-mountain-car": {
        "starts": [[-0.23624137390507938, -0.009695819631374017], [0.4246083532504916, -0.0038978431094980753],
                   [-0.1007683844083358, 0.035641381539644176]],
        "seeds": [8931864172630170327, 4267455058770325392, 6868624593281795060],
        "first_generation": [-1000.0, -1000.0, -1000.0, -1000.0, -3.0, -1000.0, -1000.0, -170.0, -4.0, -1000.0, -21.0,
                             -1000.0, -1000.0, -1000.0, -1000.0, -2.0, -1000.0, -21.0, -1000.0, -1000.0, -29.0, -18.0,
                             -1000.0, -1000.0, -1000.0],
        "run": {"solved": True, "evaluations_to_success": 5, "evaluations": 200,
                "best_fitness": -0.0,
                "curve": [(1, -1000.0), (5, -3.0), (16, -2.0), (33, -1.0), (154, -0.0)]},
    },
    "fgrn-pi-binary": {
        "starts": [[0.0], [0.0], [0.0]],
        "seeds": [4155332928122326836, 8859740486841288736, 5017649478173596227],
        "first_generation": [0.0, 2.0, 1.0, 2.0, 0.0, 1.0, 1.0, 2.0, 0.0, 0.0, 0.0, 2.0, 0.0, 2.0, 2.0, 2.0, 0.0, 1.0,
                             0.0, 0.0, 2.0, 2.0, 0.0, 2.0, 0.0],
        "run": {"solved": False, "evaluations_to_success": None, "evaluations": 300,
                "best_fitness": 5.0,
                "curve": [(1, 0.0), (2, 2.0), (106, 4.0), (150, 5.0)]},
    },
    "fgrn-pi-series": {
        "starts": [[0.0], [0.0], [0.0]],
        "seeds": [1132929871233020172, 5836270773713639929, 5922083769921972284],
        "first_generation": [-3.141592653589793, -3.141592653589793, -3.141592653589793, -3.141592653589793,
                             -3.141592653589793, -3.141592653589793, -3.141592653589793, -3.141592653589793,
                             -3.141592653589793, -3.141592653589793, -3.141592653589793, -3.141592653589793,
                             -3.141592653589793, -3.141592653589793, -3.141592653589793, -3.141592653589793,
                             -3.141592653589793, -3.141592653589793, -3.141592653589793, -3.141592653589793,
                             -3.141592653589793, -3.141592653589793, -3.141592653589793, -3.141592653589793,
                             -3.141592653589793],
        "run": {"solved": False, "evaluations_to_success": None, "evaluations": 200,
                "best_fitness": -0.06529181975264915,
                "curve": [(1, -3.141592653589793), (70, -2.1644283532507087), (90, -2.11805006347342),
                          (139, -0.8255970832929599), (146, -0.4978351359848453), (167, -0.33493354252568897),
                          (186, -0.06529181975264915)]},
    },
    "imro-pendulum": {
        "starts": [[3.141592653589793, 0.0, 0.0], [3.141592653589793, 0.0, 0.0], [3.141592653589793, 0.0, 0.0]],
        "seeds": [6150352315261802031, 1713357496916282804, 5028197048783692123],
        "first_generation": [-1471.2313657066102, -1786.0008762269688, -1929.6560098578502, -1784.4359273534103,
                             -1610.5515885243135, -1499.9803126500249, -1499.9803126500249, -1500.3321939737766,
                             -1500.3211760087481, -1500.7415986303379, -1499.9803126500249, -1777.2659618932275,
                             -1499.9803126500249, -1532.0696989572682, -1499.9803126500249, -1785.9513058175282,
                             -1499.9803126500249, -1866.8445208883534, -1499.9803126500249, -1499.9803126500249,
                             -1499.9803126500249, -1774.717551727822, -1628.3555983591345, -1517.79590717613,
                             -1499.9803126500249],
        "run": {"solved": False, "evaluations_to_success": None, "evaluations": 150,
                "best_fitness": -1183.254575563338,
                "curve": [(1, -1471.2313657066102), (37, -1331.4660071994715), (68, -1216.8754241230881),
                          (133, -1183.254575563338)]},
    },
}

# sha256 of GOLDEN (canonical JSON) per results version: editing GOLDEN without a new version fails below
DIGESTS = {
    1: "6b0b02756bcaeff8abe0a731804f1c1c5399804524a522c648922fa4da92262f",
}


def _spec(name: str) -> ExperimentSpec:
    return parse_spec(SPECS[name])


def derive(name: str) -> dict:
    """The golden values of ``SPECS[name]``, computed by this code."""
    spec = _spec(name)
    driver = RunDriver(spec, 0)
    req = driver.request()
    first = evaluate(driver.task, driver.model, req.genomes, req.starts, req.seeds).fitness
    run = run_one(spec, 0, evaluate)
    return {"starts": driver.task.starts(spec.seed, 0, np.arange(FIRST)).tolist(),
            "seeds": evaluation_seeds(spec.seed, 0, np.arange(FIRST)).tolist(),
            "first_generation": first.tolist(),
            "run": {"solved": run.solved, "evaluations_to_success": run.evaluations_to_success,
                    "evaluations": run.evaluations, "best_fitness": run.best_fitness, "curve": run.curve}}


def digest(golden: dict) -> str:
    return hashlib.sha256(json.dumps(golden, sort_keys=True).encode()).hexdigest()


@pytest.mark.parametrize("name", SPECS)
def test_start_states(name):
    spec = _spec(name)
    task = RunDriver(spec, 0).task
    assert task.starts(spec.seed, 0, np.arange(FIRST)).tolist() == GOLDEN[name]["starts"]


@pytest.mark.parametrize("name", SPECS)
def test_evaluation_seeds(name):
    spec = _spec(name)
    assert evaluation_seeds(spec.seed, 0, np.arange(FIRST)).tolist() == GOLDEN[name]["seeds"]


@pytest.mark.parametrize("name", SPECS)
def test_first_generation_fitness(name):
    driver = RunDriver(_spec(name), 0)
    req = driver.request()
    assert req.indices.tolist() == list(range(len(req.indices)))    # the generation's first evaluations
    fitness = evaluate(driver.task, driver.model, req.genomes, req.starts, req.seeds).fitness
    assert fitness.tolist() == GOLDEN[name]["first_generation"]


@pytest.mark.parametrize("name", SPECS)
def test_short_run_summary(name):
    run = run_one(_spec(name), 0, evaluate)
    golden = GOLDEN[name]["run"]
    assert (run.solved, run.evaluations_to_success, run.evaluations, run.best_fitness) == (
        golden["solved"], golden["evaluations_to_success"], golden["evaluations"], golden["best_fitness"])
    assert run.curve == [tuple(c) for c in golden["curve"]]


def test_the_golden_values_belong_to_this_results_version():
    """Golden values that change need a new results version (and a new digest): old stored runs must not mix."""
    assert set(GOLDEN) == set(SPECS)
    assert RESULTS_VERSION in DIGESTS, f"add DIGESTS[{RESULTS_VERSION}] = {digest(GOLDEN)!r}"
    assert digest(GOLDEN) == DIGESTS[RESULTS_VERSION], (
        f"GOLDEN changed: bump RESULTS_VERSION (protocol/results_version.py) and add its digest "
        f"{digest(GOLDEN)!r} to DIGESTS")
    assert len(set(DIGESTS.values())) == len(DIGESTS), "two results versions with the same golden values"
