"""Model spec + task shape -> a :class:`Model`: kind code, dims, genome layout and variation operators."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models.genome import GenomeLayout
from models.imro import (AGEING_PPSN2012, AGEING_THESIS, BOOLEAN_ACTIVE, BOOLEAN_GAMMA, OUTPUT_BOOLEAN,
                         OUTPUT_REAL, IMROConfig)
from models.rnn import RNNConfig
from protocol.spec import IMROSpec, RNNSpec

MODEL_IMRO = 0
MODEL_RNN = 1


@dataclass(frozen=True, eq=False)
class Model:
    """A model bound to a task's number of inputs and outputs."""

    kind: int
    dims: np.ndarray
    layout: GenomeLayout
    mutation_rate: float

    def random(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return self.layout.random(rng, n)

    def offspring(self, rng: np.random.Generator, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Crossover always, then mutation (§6.4)."""
        return self.layout.mutate(rng, self.layout.crossover(rng, a, b), self.mutation_rate)


def build_model(spec, n_inputs: int, n_outputs: int, real_outputs: bool) -> Model:
    if isinstance(spec, IMROSpec):
        cfg = IMROConfig(n_inputs=n_inputs, n_outputs=n_outputs, n_regulatory=spec.regulatory_genes,
                         state_size=spec.state_size, level_max=spec.level_max, lifespan_max=spec.lifespan_max,
                         weight_max=spec.weight_max, alpha_max=spec.alpha_max, beta_max=spec.beta_max,
                         gamma_delta=spec.gamma_mutation,
                         output_mode=OUTPUT_REAL if real_outputs else OUTPUT_BOOLEAN,
                         boolean_rule=BOOLEAN_ACTIVE if spec.boolean_output == "active" else BOOLEAN_GAMMA,
                         ageing=AGEING_PPSN2012 if spec.protein_ageing == "ppsn2012" else AGEING_THESIS,
                         component_crossover=spec.crossover == "component")
        return Model(MODEL_IMRO, cfg.dims(), cfg.layout(), spec.mutation_rate)
    if isinstance(spec, RNNSpec):
        cfg = RNNConfig(n_inputs=n_inputs, n_outputs=n_outputs, n_neurons=spec.neurons,
                        output_mode=1 if real_outputs else 0)
        return Model(MODEL_RNN, cfg.dims(), cfg.layout(), spec.mutation_rate)
    raise TypeError(f"unknown model spec {type(spec).__name__}")
