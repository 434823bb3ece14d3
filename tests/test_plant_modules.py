"""One module per plant (plants/interface.py): every registered module defines the whole interface, the
compiled dispatch is generated from the registry and current, and a new module needs only its registry line."""
from __future__ import annotations

import subprocess
import sys
import types
from typing import get_args

import numpy as np
import pytest

from plants import codegen, dispatch, registry
from plants.interface import CONSTS_WIDTH, Rules
from plants.kinds import STATUS_FAILED, STATUS_GOAL, STATUS_TIMEOUT
from plants.task import Task
from protocol.spec import PlantSpec

COMPILED = ("KERNELS", "kernel_for", "check", "fitness", "action_scale", "RULES")


def test_the_generated_dispatch_is_current():
    proc = subprocess.run([sys.executable, "-m", "plants.codegen", "--check"], capture_output=True, text=True,
                          timeout=120)
    assert (proc.returncode, proc.stderr) == (0, "")
    assert dispatch.N_KERNELS == sum(len(m.KERNELS) for m in registry.compiled_plants())


@pytest.mark.parametrize("module", registry.PLANTS, ids=lambda m: m.__name__)
def test_each_plant_module_defines_the_interface(module):
    assert isinstance(module.CODE, int) and isinstance(module.NAME, str)
    assert module.Spec in get_args(get_args(PlantSpec)[0])
    assert callable(module.build_task)
    if hasattr(module, "KERNELS"):
        for attr in COMPILED:
            assert hasattr(module, attr), f"{module.__name__} lacks {attr}"
        assert isinstance(module.RULES, Rules)
        for consts, _ in module.KERNELS:
            assert callable(consts)


def test_plant_codes_are_unique_and_every_spec_maps_to_its_module():
    codes = [m.CODE for m in registry.PLANTS]
    assert len(set(codes)) == len(codes)
    for m in registry.PLANTS:
        assert registry.plant_module(m.CODE) is m
    with pytest.raises(ValueError, match="unknown plant code 77"):
        registry.plant_module(77)


@pytest.mark.parametrize("plant", [{"name": "single-pole"}, {"name": "double-pole"}, {"name": "acrobot"},
                                   {"name": "mountain-car"}, {"name": "pendulum"}])
def test_each_compiled_plant_steps_and_checks_through_the_dispatch(plant):
    from protocol.spec import parse_spec
    task: Task = registry.build_task(parse_spec({"plant": plant, "model": {"name": "rnn"}}).plant)
    dim = task.fixed_start.shape[0]
    kernel = dispatch.kernel_for(task.plant, task.params, dim)
    consts = dispatch.consts(kernel, task.params)
    assert 0 <= kernel < dispatch.N_KERNELS and len(consts) == CONSTS_WIDTH
    state = task.fixed_start.copy()
    dispatch.step(kernel, state, 0, dispatch.action_scale(task.plant, task.params), consts, task.params,
                  np.zeros((5, dim)))
    assert not np.array_equal(state, task.fixed_start)          # the step moved the plant
    status, reward = dispatch.check(task.plant, state, 0, dim, task.params)
    assert status in (STATUS_TIMEOUT, STATUS_FAILED, STATUS_GOAL) and np.isfinite(reward)


def test_a_new_module_needs_only_its_registry_line(monkeypatch):
    """The generator writes every branch of a registered plant; nothing else names the plants."""
    toy = types.ModuleType("plants.toy")
    from plants import mountain_car
    for attr in ("check", "fitness", "action_scale", "kernel_for", "KERNELS", "padded_no_consts", "_step"):
        setattr(toy, attr, getattr(mountain_car, attr))
    toy.CODE, toy.NAME = 42, "toy"
    monkeypatch.setattr(registry, "PLANTS", (*registry.PLANTS, toy))
    text = codegen.render()
    assert "if plant == 42:  # toy" in text and "from plants import acrobot, cartpole, mountain_car, " in text
    assert ", toy\n" in text and "return toy.check(state, s0, dim, params)" in text
    assert "toy._step(state, s0, act, c, params, scratch)" in text
    assert f"N_KERNELS = {dispatch.N_KERNELS + 1}" in text
