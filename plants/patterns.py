"""Developmental activation patterns (Fig. 6.5; Figs. 3.8-3.9, from Bentley 2004).

No inputs; one row per output gene, one column per developmental iteration ('+' = active).
Fitness = number of matching activations; success = every activation matches.

    pattern 1   B1 +-+-+        pattern 2   B1 +---+        pattern 3   B1 ----++++----++++
                B2 -+-+-                    B2 -+++-
"""
from __future__ import annotations

from typing import Literal

import numpy as np

from plants.interface import (
    Rules,
    fixed_start,
    full_length,
    match_fitness,
    never_ends,
    no_step,
    one_kernel,
    padded_no_consts,
    unit_scale,
)
from plants.kinds import ACTION_PATTERN, PLANT_PATTERN
from plants.spec_base import FrozenSpec
from plants.task import Task

CODE = PLANT_PATTERN
NAME = "activation pattern"

PATTERNS: dict[int, tuple[str, ...]] = {
    1: ("+-+-+", "-+-+-"),
    2: ("+---+", "-+++-"),
    3: ("----++++----++++",),
}


def target(pattern: int) -> np.ndarray:
    """float64[n_outputs, length] of 0/1 activations."""
    rows = PATTERNS[pattern]
    return np.array([[1.0 if c == "+" else 0.0 for c in row] for row in rows])


class PatternSpec(FrozenSpec):
    """Activation patterns 1-3 (Fig. 6.5, Figs. 3.8-3.9), no inputs; fitness = matching activations."""

    name: Literal["pattern"]
    pattern: Literal[1, 2, 3] = 1


# ---- the plant interface (plants/interface.py): no dynamics; the rollout counts the matching activations ----
KERNELS = ((padded_no_consts, no_step),)
kernel_for = one_kernel
action_scale = unit_scale
check = never_ends           # nothing ends it early (the rollout ends the binary pi task at its first wrong bit)
fitness = match_fitness      # the matching activations / correct bits (the series' is pi.series_fitness)


def build_task(spec: PatternSpec) -> Task:
    """No inputs, one output per pattern row, one developmental iteration per column."""
    tgt = target(spec.pattern)
    return Task(CODE, np.zeros(1), np.zeros((0, 4)), ACTION_PATTERN, 0, tgt.shape[0], False, tgt.shape[1],
                np.zeros(1), False, target=tgt, rules=RULES)


def solved(task: Task, fitness: np.ndarray) -> np.ndarray:
    """Every activation matched."""
    return fitness >= task.target.size


RULES = Rules(fixed_start, solved, full_length)

Spec = PatternSpec   # the [plant] model of this module (plants/interface.py)
