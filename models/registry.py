"""Model spec + task shape -> a :class:`Model`: kind code, dims, genome layout and variation operators."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models import proteins
from models.fgrn import INPUT_RANGES, FGRNConfig, FGRNGenetics, FGRNLayout
from models.genome import GenomeLayout
from models.imro import (
    AGEING_PPSN2012,
    AGEING_THESIS,
    BOOLEAN_ACTIVE,
    BOOLEAN_GAMMA,
    OUTPUT_BOOLEAN,
    OUTPUT_REAL,
    IMROConfig,
)
from models.imro_landscape import IMROLandscapeConfig
from models.rnn import RNNConfig
from protocol.spec import FGRNSpec, IMROSpec, RNNSpec

MODEL_IMRO = 0
MODEL_RNN = 1
MODEL_FGRN = 2
MODEL_IMRO_LANDSCAPE = 3


@dataclass(frozen=True, eq=False)
class Model:
    """A model bound to a task's number of inputs and outputs."""

    kind: int
    dims: np.ndarray
    layout: GenomeLayout
    mutation_rate: float
    mutation_scales: int = 1  # §8.2: the step's scale drawn first (models.genome.GenomeLayout.mutate)
    stochastic = False  # same genome, same episode: the controller draws no random numbers

    def random(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return self.layout.random(rng, n)

    def offspring(self, rng: np.random.Generator, pool: np.ndarray, p1: np.ndarray, p2: np.ndarray,
                  out: np.ndarray | None = None) -> np.ndarray:
        """Children of the parent rows ``p1[i]``, ``p2[i]`` of ``pool`` (into ``out`` when given): crossover
        always, then mutation (§6.4)."""
        return self.layout.offspring(rng, pool, p1, p2, self.mutation_rate, self.mutation_scales, out)


@dataclass(frozen=True, eq=False)
class FGRNModel:
    """The FGRN (§3.1): variable-length genomes in fixed-size vectors, stochastic gene activation."""

    kind: int
    dims: np.ndarray
    layout: FGRNLayout
    mutation_rate: float
    genetics: FGRNGenetics
    stochastic = True  # gene activation draws from a per-evaluation random stream (§3.1.4)

    def random(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return self.genetics.random(rng, n)

    def offspring(self, rng: np.random.Generator, pool: np.ndarray, p1: np.ndarray, p2: np.ndarray,
                  out: np.ndarray | None = None) -> np.ndarray:
        children = self.genetics.offspring(rng, pool[p1], pool[p2], self.mutation_rate)
        if out is None:
            return children
        out[:] = children
        return out


def fgrn_config(spec: FGRNSpec, n_inputs: int, n_outputs: int, real_outputs: bool) -> FGRNConfig:
    return FGRNConfig(n_inputs=n_inputs, n_outputs=n_outputs, n_regulatory=spec.regulatory_genes,
                      encoding=proteins.ENCODINGS[spec.encoding], portions=spec.mondrian_portions,
                      max_genes=spec.max_genes, input_range=INPUT_RANGES[spec.input_range],
                      ct_follows_inputs=spec.ct_init_range == "input-range",
                      ct_check=spec.behavioural_ct_check, output_x=spec.output_x, real_output=real_outputs,
                      genome_mutations=spec.genome_mutations, type_mutations=spec.type_mutations,
                      per_gene=spec.mutation_scheme == "per-gene", affinity_init=spec.affinity_init,
                      affinity_mutation=spec.affinity_mutation, concentration_mutation=spec.concentration_mutation,
                      code_protein_mutation=spec.protein_mutation == "ppsn2012",
                      env_first=spec.merge_order == "environment-first",
                      lone_keeps=spec.lone_protein == "ppsn2012")


def build_model(spec, n_inputs: int, n_outputs: int, real_outputs: bool) -> Model | FGRNModel:
    if isinstance(spec, IMROSpec):
        config = IMROLandscapeConfig if spec.protein == "landscape" else IMROConfig
        cfg = config(n_inputs=n_inputs, n_outputs=n_outputs, n_regulatory=spec.regulatory_genes,
                     state_size=spec.state_size, level_max=spec.level_max, lifespan_max=spec.lifespan_max,
                     weight_max=spec.weight_max, alpha_max=spec.alpha_max, beta_max=spec.beta_max,
                     input_beta=spec.input_beta_max, gamma_delta=spec.gamma_mutation,
                     output_mode=OUTPUT_REAL if real_outputs else OUTPUT_BOOLEAN,
                     boolean_rule=BOOLEAN_ACTIVE if spec.boolean_output == "active" else BOOLEAN_GAMMA,
                     ageing=AGEING_PPSN2012 if spec.protein_ageing == "ppsn2012" else AGEING_THESIS,
                     component_crossover=spec.crossover == "component",
                     negative_input_levels=spec.input_levels == "negative",
                     iterations=spec.iterations, iteration_mean=spec.iteration_output == "mean",
                     sigma_pi=spec.promoter == "sigma-pi", receptor=spec.receptor,
                     iteration_stop=spec.iteration_stop)
        kind = MODEL_IMRO_LANDSCAPE if spec.protein == "landscape" else MODEL_IMRO
        return Model(kind, cfg.dims(), cfg.layout(), spec.mutation_rate, spec.mutation_scales)
    if isinstance(spec, RNNSpec):
        cfg = RNNConfig(n_inputs=n_inputs, n_outputs=n_outputs, n_neurons=spec.neurons,
                        output_mode=1 if real_outputs else 0)
        return Model(MODEL_RNN, cfg.dims(), cfg.layout(), spec.mutation_rate, spec.mutation_scales)
    if isinstance(spec, FGRNSpec):
        cfg = fgrn_config(spec, n_inputs, n_outputs, real_outputs)
        return FGRNModel(MODEL_FGRN, cfg.dims(), cfg.layout(), spec.mutation_rate, FGRNGenetics(cfg))
    raise TypeError(f"unknown model spec {type(spec).__name__}")
