"""ExperimentSpec validation (protocol.spec): bad specs are refused naming the field; TOML files round-trip; the
refusals read as one line per problem (protocol.spec_errors)."""
from __future__ import annotations

import math

import pytest
from pydantic import ValidationError

from protocol.spec import (
    ALPSSpec,
    Budget,
    ExperimentSpec,
    IMROSpec,
    PatternSpec,
    PoleSpec,
    RNNSpec,
    load_spec,
    parse_spec,
)
from protocol.spec_errors import MAX_PROBLEMS, field_path, format_errors


def base(**over) -> dict:
    d = {"plant": {"name": "single-pole"}, "model": {"name": "imro"}}
    d.update(over)
    return d


def refused(data: dict) -> tuple[list[tuple], str]:
    with pytest.raises(ValidationError) as info:
        parse_spec(data)
    return [tuple(str(p) for p in e["loc"]) for e in info.value.errors()], str(info.value)


def test_minimal_spec_has_the_thesis_defaults():
    s = parse_spec(base())
    assert isinstance(s.plant, PoleSpec) and s.plant.pole_length == 1.0 and s.plant.steps == 100_000
    assert isinstance(s.model, IMROSpec)
    assert (s.model.regulatory_genes, s.model.state_size, s.model.level_max, s.model.lifespan_max) == (2, 8, 128, 4)
    assert (s.model.weight_max, s.model.alpha_max, s.model.beta_max) == (8.0, 8.0, 8.0)
    assert s.model.gamma_mutation == 0.1 and s.model.mutation_rate == 0.1
    a = s.search
    assert isinstance(a, ALPSSpec)
    assert (a.layer_size, a.age_gap, a.max_layers, a.aging) == (25, 10, 10, "polynomial")
    assert (a.tournament, a.elitism, a.parent_pool_fraction, a.random_parent_probability) == (4, 3, 0.4, 0.01)
    assert s.budget == Budget(evaluations=10_000, stop_at_success=True, after_success=0)
    assert s.runs == 50 and s.seed == 0 and s.schema_version == 1
    r = parse_spec(base(plant={"name": "single-pole", "start": "random"}))
    assert r.plant.steps == 120_000


def test_unknown_plant_name_is_refused_naming_plant():
    locs, msg = refused(base(plant={"name": "single-pol"}))
    assert locs == [("plant",)]
    assert "single-pol" in msg and "single-pole" in msg and "plant" in msg


def test_unknown_model_name_is_refused_naming_model():
    locs, msg = refused(base(model={"name": "fgrn3"}))
    assert locs == [("model",)] and "fgrn3" in msg


@pytest.mark.parametrize("field,value", [("evaluations", -1), ("evaluations", 0), ("after_success", -5)])
def test_negative_budget_is_refused_naming_the_field(field, value):
    locs, msg = refused(base(budget={field: value}))
    assert locs == [("budget", field)]
    assert f"budget.{field}" in msg


def test_misspelt_field_is_refused_naming_it():
    locs, msg = refused(base(plant={"name": "single-pole", "pole_lenght": 2.0}))
    assert locs == [("plant", "single-pole", "pole_lenght")]
    assert "pole_lenght" in msg and "Extra inputs are not permitted" in msg
    locs, msg = refused(base(search={"name": "alps", "layersize": 30}))
    assert locs == [("search", "alps", "layersize")]
    locs, msg = refused(base(budjet={"evaluations": 5}))
    assert locs == [("budjet",)]


def test_double_pole_refuses_another_pole_length():
    locs, msg = refused(base(plant={"name": "double-pole", "pole_length": 2.0}))
    assert locs[0][0] == "plant"
    assert "pole_length" in msg and "double-pole" in msg
    # the default (and an explicit 1.0) are fine; single pole may change its length
    assert parse_spec(base(plant={"name": "double-pole", "pole_length": 1.0})).plant.pole_length == 1.0
    assert parse_spec(base(plant={"name": "single-pole", "pole_length": 2.0})).plant.pole_length == 2.0


@pytest.mark.parametrize("length", [0.0, -1.0, 11.0])
def test_pole_length_bounds(length):
    locs, msg = refused(base(plant={"name": "single-pole", "pole_length": length}))
    assert locs == [("plant", "single-pole", "pole_length")]


@pytest.mark.parametrize("elitism,layer_size", [(25, 25), (30, 25), (2, 2)])
def test_elitism_must_be_below_layer_size(elitism, layer_size):
    locs, msg = refused(base(search={"name": "alps", "elitism": elitism, "layer_size": layer_size}))
    assert locs[0][0] == "search"
    assert "elitism" in msg and "layer_size" in msg
    assert parse_spec(base(search={"name": "alps", "elitism": layer_size - 1, "layer_size": layer_size}))


@pytest.mark.parametrize("data,loc", [
    (base(seed=-1), ("seed",)),
    (base(runs=0), ("runs",)),
    (base(schema_version=2), ("schema_version",)),
    (base(model={"name": "imro", "mutation_rate": 1.5}), ("model", "imro", "mutation_rate")),
    (base(model={"name": "rnn", "neurons": 0}), ("model", "rnn", "neurons")),
    (base(search={"name": "alps", "aging": "cubic"}), ("search", "alps", "aging")),
    (base(plant={"name": "pattern", "pattern": 4}), ("plant", "pattern", "pattern")),
    (base(plant={"name": "single-pole", "success_steps": 0}), ("plant", "single-pole", "success_steps")),
    (base(model={"name": "imro", "iterations": 0}), ("model", "imro", "iterations")),
    (base(model={"name": "imro", "mutation_scales": 9}), ("model", "imro", "mutation_scales")),
    (base(model={"name": "imro", "iterations": 2, "protein": "landscape"}), ("model", "imro")),
    (base(model={"name": "imro", "promoter": "sigma-pi", "protein": "landscape"}), ("model", "imro")),
    (base(model={"name": "imro", "promoter": "sigma"}), ("model", "imro", "promoter")),
    (base(model={"name": "imro", "receptor": True, "protein": "landscape"}), ("model", "imro")),
])
def test_other_out_of_range_values_name_their_field(data, loc):
    locs, _ = refused(data)
    assert locs[0][: len(loc)] == loc


def test_spec_is_frozen_and_equal_by_value():
    s = parse_spec(base())
    with pytest.raises(ValidationError):
        s.seed = 3
    assert parse_spec(base()) == s


# ---- TOML ---------------------------------------------------------------------------------------------
TOML = """
title = "IMRO on pattern 1"
runs = 5
seed = 42

[plant]
name = "pattern"
pattern = 1

[model]
name = "imro"
regulatory_genes = 3
lifespan_max = 6

[search]
name = "alps"
layer_size = 30
elitism = 4
aging = "exponential"

[budget]
evaluations = 2000
after_success = 10
"""


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        assert math.isfinite(v)
        return repr(v)
    return str(v)


def to_toml(d: dict) -> str:
    """Minimal TOML writer for a spec dump (scalars and one level of tables)."""
    top = [f"{k} = {_toml_value(v)}" for k, v in d.items() if not isinstance(v, dict) and v is not None]
    tables = []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append(f"[{k}]")
            tables += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items() if vv is not None]
    return "\n".join(top + tables) + "\n"


def test_load_spec_reads_toml(tmp_path):
    p = tmp_path / "spec.toml"
    p.write_text(TOML)
    s = load_spec(p)
    assert s == load_spec(str(p))
    assert s.title == "IMRO on pattern 1" and s.runs == 5 and s.seed == 42
    assert s.plant == PatternSpec(name="pattern", pattern=1)
    assert s.model == IMROSpec(name="imro", regulatory_genes=3, lifespan_max=6)
    assert s.search == ALPSSpec(name="alps", layer_size=30, elitism=4, aging="exponential")
    assert s.budget == Budget(evaluations=2000, after_success=10)


@pytest.mark.parametrize("data", [
    None,
    base(plant={"name": "single-pole", "pole_length": 0.5, "velocities": False, "start": "random",
                "success_steps": 2000, "generalisation": True, "output": "real", "input_range": "unit"}),
    base(plant={"name": "double-pole"}, model={"name": "rnn", "neurons": 7}, budget={"evaluations": 30}),
    base(plant={"name": "acrobot", "max_steps": 1000}, budget={"evaluations": 3000, "stop_at_success": False}),
    base(plant={"name": "mountain-car", "generalisation": True}, runs=3, seed=2**62),
])
def test_toml_round_trip(tmp_path, data):
    p = tmp_path / "a.toml"
    if data is None:
        p.write_text(TOML)
        spec = load_spec(p)
    else:
        spec = parse_spec(data)
    q = tmp_path / "b.toml"
    q.write_text(to_toml(spec.model_dump()))
    again = load_spec(q)
    assert again == spec
    assert again.model_dump() == spec.model_dump()
    # and through JSON-mode dumps too (what travels over the bus)
    assert parse_spec(spec.model_dump(mode="json")) == spec
    assert isinstance(again, ExperimentSpec)


def test_load_spec_refuses_a_bad_file_naming_the_field(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(TOML.replace("pattern = 1", "pattern = 1\npatern = 2"))
    with pytest.raises(ValidationError) as info:
        load_spec(p)
    assert "patern" in str(info.value)
    assert RNNSpec(name="rnn").neurons == 5


def test_every_example_spec_loads_and_round_trips(tmp_path):
    import pathlib
    root = pathlib.Path(__file__).resolve().parents[1] / "examples"
    files = sorted(root.rglob("*.toml"))
    if not files:
        pytest.skip("no example specs in the tree")
    for f in files:
        spec = load_spec(f)
        q = tmp_path / f.name
        q.write_text(to_toml(spec.model_dump()))
        assert load_spec(q) == spec, f.name


def test_assignments_set_dotted_values_read_as_toml_values(tmp_path):
    p = tmp_path / "spec.toml"
    p.write_text(TOML)
    s = load_spec(p, ["model.mutation_rate=0.05", "search.layer_size=50", "plant.pattern=2", "title=plain text",
                      'budget.stop_at_success=false', 'model.boolean_output="active"'])
    assert s.model.mutation_rate == 0.05 and s.search.layer_size == 50 and s.plant.pattern == 2
    assert s.title == "plain text" and s.budget.stop_at_success is False and s.model.boolean_output == "active"
    assert s.model.regulatory_genes == 3            # the file's other values stay
    assert load_spec(p) == load_spec(p, [])


@pytest.mark.parametrize("assignment, message", [
    ("model.mutation_rat=0.05", "mutation_rat"),            # misspelt: refused by validation, naming it
    ("search.layer_size=-3", "layer_size"),
])
def test_assignments_are_validated_naming_the_field(tmp_path, assignment, message):
    p = tmp_path / "spec.toml"
    p.write_text(TOML)
    with pytest.raises(ValidationError) as info:
        load_spec(p, [assignment])
    assert message in str(info.value)


@pytest.mark.parametrize("assignment", ["model", "=3", "model..x=1", "runs.x=1"])
def test_malformed_assignments_are_refused(assignment):
    from protocol.spec import with_assignments
    with pytest.raises(ValueError):
        with_assignments({"runs": 5, "model": {"name": "imro"}}, [assignment])


def test_grn_run_set_changes_the_spec_and_refuses_a_misspelt_key(tmp_path, capsys):
    import json

    from grn.cli import main
    p = tmp_path / "spec.toml"
    p.write_text(TOML.replace("evaluations = 2000", "evaluations = 200"))
    db = str(tmp_path / "r.sqlite")
    args = ["--db", db, "run", str(p), "--workers", "0", "--jobs", "1", "--runs", "2", "--json"]
    assert main(args + ["--set", "model.mutation_rate=0.2", "--set", "plant.pattern=2"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["spec"]["model"]["mutation_rate"] == 0.2 and out["spec"]["plant"]["pattern"] == 2
    assert out["spec"]["runs"] == 2 and len(out["runs"]) == 2
    with pytest.raises(SystemExit) as info:
        main(args + ["--set", "model.mutation_rat=0.2"])
    assert info.value.code == 2 and "mutation_rat" in capsys.readouterr().err


# ---- one line per problem ---------------------------------------------------------------------------------------

def problems(data: dict, assignments=()) -> list[str]:
    with pytest.raises(ValidationError) as info:
        parse_spec(data)
    return format_errors(info.value, "spec.toml", assignments)


ALL_PLANTS = "single-pole, double-pole, acrobot, mountain-car, pattern, pi, pendulum, gymnasium"


@pytest.mark.parametrize("data, line", [
    (base(model={"name": "imro", "mutaton_rate": 0.1}),
     "spec.toml: model.mutaton_rate: unknown field (did you mean mutation_rate?)"),
    (base(runs=-3), "spec.toml: runs: must be >= 1, got -3"),
    (base(budget={"evaluations": "many"}), 'spec.toml: budget.evaluations: expected an integer, got "many"'),
    (base(plant={"name": "single-pol"}),
     f'spec.toml: plant.name: unknown plant "single-pol" (did you mean single-pole?); expected one of: {ALL_PLANTS}'),
    (base(model={"name": "xyz"}), 'spec.toml: model.name: unknown model "xyz"; expected one of: imro, rnn, fgrn'),
    (base(search={"name": "fgaa"}),
     'spec.toml: search.name: unknown search "fgaa" (did you mean fga?); expected one of: alps, fga, cma-es'),
    (base(plant={"pole_length": 2}), f"spec.toml: plant.name: missing; expected one of: {ALL_PLANTS}"),
    ({"model": {"name": "imro"}},
     f"spec.toml: plant: required (a [plant] table with name = one of: {ALL_PLANTS})"),
    (base(plant="single-pole"), 'spec.toml: plant: expected a table, got "single-pole"'),
    (base(plant={"name": "single-pole", "output": "rel"}),
     'spec.toml: plant.output: expected "bang-bang" or "real", got "rel" (did you mean real?)'),
    (base(plant={"name": "single-pole", "velocities": "maybe"}),
     'spec.toml: plant.velocities: expected true or false, got "maybe"'),
    (base(plant={"name": "single-pole", "pole_length": "long"}),
     'spec.toml: plant.pole_length: expected a number, got "long"'),
    (base(runs=1.5), "spec.toml: runs: expected an integer, got 1.5"),
    (base(title=3), "spec.toml: title: expected a string, got 3"),
    (base(model={"name": "imro", "mutation_rate": 2}), "spec.toml: model.mutation_rate: must be <= 1.0, got 2"),
    (base(search={"name": "alps", "elitism": 30}), "spec.toml: search: elitism must be smaller than layer_size"),
    (base(budjet={}), "spec.toml: budjet: unknown field (did you mean budget?)"),
    (base(zzz=1), "spec.toml: zzz: unknown field (known fields: budget, model, plant, runs, schema_version, search, "
                  "seed, title)"),
    (base(plant={"name": "pattern", "pattern": 4}), "spec.toml: plant.pattern: expected 1, 2 or 3, got 4"),
])
def test_each_problem_is_one_line_naming_file_field_and_fix(data, line):
    assert problems(data) == [line]


def test_every_problem_gets_its_line_and_a_long_list_is_cut():
    assert problems(base(runs=0, seed=-1)) == ["spec.toml: runs: must be >= 1, got 0",
                                               "spec.toml: seed: must be >= 0, got -1"]
    many = base(**{f"extra_{i}": i for i in range(MAX_PROBLEMS + 3)})
    lines = problems(many)
    assert len(lines) == MAX_PROBLEMS + 1 and lines[-1] == "spec.toml: ... and 3 more problems"


def test_a_problem_from_an_assignment_names_it():
    lines = problems(base(model={"name": "rnn", "nuerons": 3}), ["model.nuerons=3", "runs=5"])
    assert lines == ["spec.toml: model.nuerons: unknown field (did you mean neurons?) (set by model.nuerons=3)"]
    assert problems(base(runs=0), ["runs=0"]) == ["spec.toml: runs: must be >= 1, got 0 (set by runs=0)"]


def test_field_path_drops_the_union_tag():
    assert field_path(("model", "imro", "mutation_rate")) == "model.mutation_rate"
    assert field_path(("plant",)) == "plant" and field_path(()) == "<spec>"
    assert field_path(("budget", "evaluations")) == "budget.evaluations"


@pytest.mark.parametrize("text, line", [
    ("runs = 2\n[plant\n", "bad.toml: line 2, column 7: invalid TOML: Expected ']' at the end of a table declaration"),
    ("a = ", "bad.toml: invalid TOML: Invalid value at the end of the file"),
])
def test_toml_syntax_errors_name_the_line(tmp_path, text, line):
    import tomllib
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(tomllib.TOMLDecodeError) as info:
        load_spec(p)
    assert format_errors(info.value, "bad.toml") == [line]


def test_unreadable_files_are_one_line(tmp_path):
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe")
    with pytest.raises(UnicodeDecodeError) as info:
        load_spec(tmp_path / "bin.toml")
    assert format_errors(info.value, "bin.toml") == ["bin.toml: not a text file (invalid UTF-8 at byte 0)"]
    with pytest.raises(FileNotFoundError) as missing:
        load_spec(tmp_path / "none.toml")
    assert format_errors(missing.value, "none.toml") == ["none.toml: no such file"]
    with pytest.raises(IsADirectoryError) as folder:
        load_spec(tmp_path)
    assert format_errors(folder.value, "x") == ["x: is a directory, not a spec file"]

