"""Spec -> (task, model): the plant's compiled task arrays and the controller model sized to its inputs and
outputs. Shared by the workers (to evaluate a batch) and the coordinator (to validate and drive a run)."""
from __future__ import annotations

from models.registry import Model, build_model
from plants.registry import Task, build_task
from protocol.spec import ExperimentSpec


def setup(spec: ExperimentSpec) -> tuple[Task, Model]:
    """The task of ``spec.plant`` and the model of ``spec.model`` for its input and output counts."""
    task = build_task(spec.plant)
    model = build_model(spec.model, task.n_inputs, task.n_outputs, task.real_outputs)
    return task, model
