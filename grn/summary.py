"""The JSON summary object printed by ``grn run --json`` (and later ``grn watch --json``)."""
from __future__ import annotations

from coordinator.experiment import RunResult
from coordinator.report import summarise
from protocol.spec import ExperimentSpec


def summary_object(eid: str, spec: ExperimentSpec, runs: list[RunResult]) -> dict:
    s = summarise(runs)
    out = {"experiment": eid, "spec": spec.model_dump(mode="json"), "runs": [r.summary() for r in runs]}
    out.update(s)
    return out
