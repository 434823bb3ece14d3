"""The outcome of evaluating a batch of genomes (shared by the compiled and the Gymnasium-stepped loops)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plants.kinds import STATUS_NAMES, STATUS_NAN


@dataclass(frozen=True)
class Evaluation:
    """Per genome: fitness (maximised; -inf on a non-finite state), steps run, status code, success."""

    fitness: np.ndarray
    steps: np.ndarray
    status: np.ndarray
    success: np.ndarray

    def reasons(self) -> list[str | None]:
        """Why an evaluation was void (None where it was not)."""
        return [STATUS_NAMES[s] if s == STATUS_NAN else None for s in self.status]
