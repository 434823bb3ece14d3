"""ExperimentSpec: what to evolve, on what, with which search and budget (frozen pydantic, loaded from TOML).

Every part is a discriminated union keyed by ``name``; unknown fields are refused, so a misspelt option is an
error naming the field, never a silently ignored setting.
"""
from __future__ import annotations

import copy
import tomllib
from collections.abc import Iterable
from pathlib import Path
from typing import Annotated, Literal, Union

from pydantic import Field, model_validator

from plants.acrobot import AcrobotSpec
from plants.cartpole import PoleSpec
from plants.gymnasium_plant import GymnasiumSpec, described
from plants.mountain_car import MountainCarSpec
from plants.patterns import PatternSpec
from plants.pendulum import PendulumSpec
from plants.pi import PiSpec
from plants.registry import plant_specs
from plants.spec_base import FrozenSpec

__all__ = ["ExperimentSpec", "load_spec", "parse_spec", "with_assignments", "with_environment", "needs_environment",
           "PlantSpec", "ModelSpec", "SearchSpec", "Budget", "AcrobotSpec", "GymnasiumSpec", "MountainCarSpec",
           "PatternSpec", "PendulumSpec", "PiSpec", "PoleSpec"]

SCHEMA_VERSION = 1


# the [plant] models of the plant modules listed in plants/registry.py (re-exported here by name)
PlantSpec = Annotated[Union[plant_specs()], Field(discriminator="name")]


# IMRO's and the RNN's scale-first mutation option
MutationScales = Annotated[int, Field(ge=1, le=8, description="1: a mutation step is uniform in [-delta, delta] "
                                                              "(§6.4); k > 1: its range is first scaled by 10^-d, "
                                                              "d uniform in {0, ..., k-1} (§8.2; Hornby 2009)")]


class IMROSpec(FrozenSpec):
    """IMRO (§6.1-6.3) with the §6.4 constants."""

    name: Literal["imro"]
    regulatory_genes: int = Field(2, ge=0, le=64)
    state_size: int = Field(8, ge=1, le=64)
    level_max: int = Field(128, ge=1)
    lifespan_max: int = Field(4, ge=0, le=1000)
    weight_max: float = Field(8.0, gt=0)
    alpha_max: float = Field(8.0, gt=0)
    beta_max: float = Field(8.0, gt=0)
    input_beta_max: float | None = Field(None, gt=0, description="input genes' beta range (default beta_max; "
                                                                 "the ppsn2012 code used 1)")
    gamma_mutation: float = Field(0.1, ge=0)
    mutation_rate: float = Field(0.1, ge=0, le=1)
    mutation_scales: MutationScales = 1
    boolean_output: Literal["gamma", "active"] = Field(
        "gamma", description="gamma: the §6.3.4 threshold rule; active: output true when the gene is active "
                             "(the ppsn2012 code)")
    crossover: Literal["parameter", "component"] = Field(
        "parameter", description="unit of uniform crossover: every parameter (a mask whole), or whole gene "
                                 "components (promoter, activation, protein output), as the ppsn2012 code")
    protein_ageing: Literal["thesis", "ppsn2012"] = Field(
        "thesis", description="thesis: Alg. 6.1 order (merge, then age); ppsn2012: age before merging")
    input_levels: Literal["zero", "negative"] = Field(
        "zero", description="input proteins' levels away from their own position at the start: zero (§6.3.3) "
                            "or -L_max (the ppsn2012 code), which keeps inputs out of other positions")
    protein: Literal["direct", "landscape"] = Field(
        "direct", description="direct: level arrays (§6.3.3); landscape: IMRO(Landscape) of §7.1")
    iterations: int = Field(1, ge=1, le=16, description="Alg. 6.1 iterations per control step on the same "
                                                        "observation (§8.2, sixth point; direct proteins only)")
    iteration_output: Literal["last", "mean"] = Field(
        "last", description="with iterations > 1: the last iteration's outputs, or their mean (§8.2)")
    iteration_stop: bool = Field(False, description="with iterations > 1: stop a control step's iterations early "
                                                    "once the first output passes an evolved threshold (§8.2)")
    promoter: Literal["weighted-sum", "sigma-pi"] = Field(
        "weighted-sum", description="weighted-sum: m = sum_j M_j W_j S_j (§6.3.1); sigma-pi: plus masked "
                                    "weighted products of state pairs, sum_jk P_jk V_jk S_j S_k (§8.2; direct "
                                    "proteins only)")
    receptor: bool = Field(False, description="an evolved receptor mask R[N]: positions where R_j = 1 take no "
                                              "input proteins, only regulatory ones (§8.2; direct proteins only)")

    @model_validator(mode="after")
    def _extensions_need_direct_proteins(self) -> IMROSpec:
        if self.protein != "direct":
            if self.iterations > 1:
                raise ValueError("model.iterations > 1 needs model.protein = 'direct' (IMRO(Landscape) runs one "
                                 "iteration per control step)")
            if self.promoter != "weighted-sum":
                raise ValueError("model.promoter = 'sigma-pi' needs model.protein = 'direct'")
            if self.receptor:
                raise ValueError("model.receptor = true needs model.protein = 'direct'")
        if self.iteration_stop and self.iterations == 1:
            raise ValueError("model.iteration_stop = true needs model.iterations > 1 (it stops the iterations early)")
        return self


class RNNSpec(FrozenSpec):
    """Fully recurrent tanh network baseline (§4.6)."""

    name: Literal["rnn"]
    neurons: int = Field(5, ge=1, le=256)
    mutation_rate: float = Field(0.1, ge=0, le=1)
    mutation_scales: MutationScales = 1


class FGRNSpec(FrozenSpec):
    """Bentley's fractal GRN (§3.1, Alg. 3.2 / 4.1) with any protein encoding (§5.2-5.4) and the §4.4-4.5
    variants. Defaults are the §4.2 system (inputs in [0, 1], no behavioural CT check, fractal proteins)."""

    name: Literal["fgrn"]
    encoding: Literal["fractal", "landscape", "mondrian"] = "fractal"
    mondrian_portions: int = Field(1, ge=1, le=8, description="portions per Mondrian protein (§5.2)")
    regulatory_genes: int = Field(4, ge=0, le=64)
    max_genes: int = Field(32, ge=2, le=256, description="cap on genome length (gene duplication stops there)")
    input_range: Literal["unit", "symmetric", "double"] = Field(
        "unit", description="observations in [-1, 1] become concentrations in [0, 1] (§4.1), [-1, 1] (§4.4, "
                            "Table 4.7) or [0, 2] (§4.4, doubled range), times saturation 200")
    ct_init_range: Literal["table-4.7", "input-range"] = Field(
        "table-4.7", description="CT initialisation range: table-4.7 = [0, 200], or [-200, 200] with negative inputs; "
                                 "input-range = the input concentrations' span, which differs only for the doubled "
                                 "range ([0, 400]; §4.4 does not say, Table 4.7 widened CT with the inputs)")
    behavioural_ct_check: bool = Field(False, description="§4.5: a behavioural gene also needs c >= CT")
    output_x: bool = Field(True, description="Eq. 3.4 multiplies a real output by the output protein's x")
    genome_mutations: bool = Field(True, description="gene duplication and deletion (§3.1.1; off in §6.4)")
    type_mutations: bool = Field(True, description="a type bit added or removed (§3.1.1)")
    mutation_rate: float = Field(0.1, ge=0, le=1)
    mutation_scheme: Literal["per-gene", "per-field"] = Field(
        "per-gene", description="per-gene: a gene is picked with p = rate, then each of its fields mutates with "
                                "p = rate (the ppsn2012 code); per-field: every field with p = rate")
    affinity_init: float = Field(10_000.0, gt=0, description="AT initialised in [-a, a] (Table 3.1)")
    affinity_mutation: float = Field(5_000.0, ge=0, description="AT mutation range [-m, m] (Table 3.1)")
    concentration_mutation: float = Field(100.0, ge=0, description="CT mutation range (Table 3.1)")
    protein_mutation: Literal["thesis", "ppsn2012"] = Field(
        "thesis", description="landscape / Mondrian definition mutation: thesis = uniform steps of Tables "
                              "5.1-5.2, clipped; ppsn2012 = the code's (positions wrap, Mondrian bit flips)")
    merge_order: Literal["regulatory-first", "environment-first"] = Field(
        "regulatory-first", description="the order of the merge (§3.1.4), which decides ties (the first protein "
                                        "wins): the ppsn2012 code merges the regulatory proteins first; Alg. 3.2 "
                                        "puts the masked environmental protein first")
    # §3.1.4: "the concentration at each point becomes that of the winner"; the ppsn2012 code merges the present
    # regulatory proteins with the merged environmental protein, but copies the one item when there is only one,
    # so that its black (or masked) pixels keep their concentrations. With it every Table 5.3 pattern row agrees
    lone_protein: Literal["ppsn2012", "black-zero"] = Field(
        "ppsn2012", description="ppsn2012: a cytoplasm of one item (a protein, or the merged environmental protein) "
                                "is that item copied, concentrations on black and masked pixels included; "
                                "black-zero: every black pixel carries concentration 0 (§3.1.4 as written)")


ModelSpec = Annotated[Union[IMROSpec, RNNSpec, FGRNSpec], Field(discriminator="name")]


class ALPSSpec(FrozenSpec):
    """ALPS (Hornby 2006) as in §4.3.1 / §6.4. The §4.3 experiments (and the RNN, Table 4.11) use
    elitism 4 with plain tournaments; §6.4 uses elitism 3 and parents from each layer's top 40%."""

    name: Literal["alps"]
    layer_size: int = Field(25, ge=2)
    age_gap: int = Field(10, ge=1)
    max_layers: int = Field(10, ge=1, le=64)
    aging: Literal["polynomial", "exponential", "fibonacci", "linear"] = "polynomial"
    tournament: int = Field(4, ge=1)
    elitism: int = Field(3, ge=0)
    parent_pool_fraction: float = Field(0.4, gt=0, le=1)
    random_parent_probability: float = Field(0.01, ge=0, le=1)
    parents_from_layer_below: bool = Field(True, description="§4.3.1. The ppsn2012 settings file "
                                          "says False, but its ALPS reads options as `value || default`, so True "
                                          "(the default) was in effect")

    @model_validator(mode="after")
    def _check(self) -> ALPSSpec:
        if self.elitism >= self.layer_size:
            raise ValueError("elitism must be smaller than layer_size")
        return self


class FGASpec(FrozenSpec):
    """Bentley's GA (§3.1.2, Alg. 3.1, Table 3.2, Algs. A.1-A.3): the fittest ``population - children`` are
    carried over (and evaluated again), children come from the top ``parent_fraction`` or, with
    ``random_parent_probability``, from anyone; a genome lives at most ``maximum_age`` generations."""

    name: Literal["fga"]
    population: int = Field(100, ge=2)
    children: int = Field(80, ge=1)
    maximum_age: int = Field(10, ge=1)
    parent_fraction: float = Field(0.4, gt=0, le=1)
    random_parent_probability: float = Field(0.01, ge=0, le=1)

    @model_validator(mode="after")
    def _check(self) -> FGASpec:
        if self.children > self.population:
            raise ValueError("children must not exceed population")
        return self


class CMAESSpec(FrozenSpec):
    """CMA-ES with IPOP restarts (coordinator/cmaes.py; not in the thesis), for the fixed-layout genomes (IMRO,
    IMRO(Landscape), RNN). Step size and samples are in units of half each gene's initialisation range."""

    name: Literal["cma-es"]
    population: int | None = Field(None, ge=2, description="lambda of the first start (default 4 + 3 ln n)")
    sigma0: float = Field(0.5, gt=0, le=10, allow_inf_nan=False,
                          description="initial step size, in half initialisation ranges")
    diagonal: bool = Field(False, description="diagonal covariance only (cheaper for large genomes)")


SearchSpec = Annotated[Union[ALPSSpec, FGASpec, CMAESSpec], Field(discriminator="name")]


class Budget(FrozenSpec):
    """When a run ends: first success (plus ``after_success`` evaluations, Table 7.6) or the budget."""

    evaluations: int = Field(10_000, gt=0)
    stop_at_success: bool = True
    after_success: int = Field(0, ge=0)


class ExperimentSpec(FrozenSpec):
    """R independent runs of one (plant, model, search) triple; results depend only on this and ``seed``."""

    schema_version: Literal[1] = SCHEMA_VERSION
    title: str = ""
    plant: PlantSpec
    model: ModelSpec
    search: SearchSpec = ALPSSpec(name="alps")
    budget: Budget = Budget()
    runs: int = Field(50, ge=1, le=100_000)
    seed: int = Field(0, ge=0, lt=2**63)

    @model_validator(mode="after")
    def _search_fits_model(self) -> ExperimentSpec:
        if self.search.name == "cma-es" and self.model.name == "fgrn":
            raise ValueError("search cma-es needs a fixed-layout genome (imro or rnn); the FGRN's genome grows and "
                             "shrinks: use alps or fga")
        return self


def parse_spec(data: dict, *, stored: bool = False) -> ExperimentSpec:
    """Validate a mapping; raises pydantic.ValidationError naming the offending field. ``stored``: a spec read
    back from a results database (only its form is checked: this host's import policy applies where an
    environment is made)."""
    return ExperimentSpec.model_validate(data, context={"stored": True} if stored else None)


def with_environment(spec: ExperimentSpec) -> ExperimentSpec:
    """``spec`` with its plant's environment made and described where the spec is written (the submitting
    client, ``grn run``): a gymnasium plant's spaces are checked here, and the coordinator needs no Gymnasium.
    ValueError in one line starting with the field when the environment cannot be made or mapped."""
    if isinstance(spec.plant, GymnasiumSpec) and spec.plant.environment is None:
        return spec.model_copy(update={"plant": described(spec.plant)})
    return spec


def needs_environment(spec: ExperimentSpec) -> str | None:
    """Why the coordinator cannot take ``spec`` as it is (a gymnasium plant the submitter did not describe)."""
    if isinstance(spec.plant, GymnasiumSpec) and spec.plant.environment is None:
        return ("plant.environment: missing: the submitting client describes the environment it made "
                "(grn submit and Client.submit do; a coordinator makes no environment)")
    return None


def load_spec(path: str | Path, assignments: Iterable[str] = ()) -> ExperimentSpec:
    """Read a TOML spec file, apply ``KEY=VALUE`` assignments (:func:`with_assignments`), validate."""
    with open(path, "rb") as fh:
        return parse_spec(with_assignments(tomllib.load(fh), assignments))


def with_assignments(data: dict, assignments: Iterable[str]) -> dict:
    """A copy of ``data`` with each ``dotted.key=VALUE`` set, e.g. ``model.mutation_rate=0.05`` or
    ``search.layer_size=50``. VALUE is read as a TOML value (``0.05``, ``true``, ``"x"``, ``[1, 2]``), else
    taken as a plain string (``plant.output=real``). Nothing is evaluated; validation names a misspelt field."""
    out = copy.deepcopy(data)
    for text in assignments:
        key, sep, raw = text.partition("=")
        path = key.strip().split(".")
        if not sep or not all(path):
            raise ValueError(f"{text!r}: expected KEY=VALUE with a dotted KEY such as model.mutation_rate=0.05")
        try:
            value = tomllib.loads(f"v = {raw.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw.strip()
        node = out
        for depth, part in enumerate(path[:-1]):
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ValueError(f"{text!r}: {'.'.join(path[:depth + 1])} is a value, not a table")
        node[path[-1]] = value
    return out
