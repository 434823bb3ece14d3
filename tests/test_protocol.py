"""The wire contract (protocol.messages, protocol.codec, protocol.keys): every message round-trips, hostile or
broken bytes only ever raise CodecError naming the problem, and no key can carry a wildcard.

Hostile inputs are built with msgpack directly (the wire format is the contract, not the codec's internals).
"""
from __future__ import annotations

import ast
import math
import pathlib
import re

import msgpack
import numpy as np
import pydantic
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from pydantic import ValidationError

from protocol import codec
from protocol.codec import CodecError, decode, encode
from protocol.keys import Keys, check_id
from protocol.messages import (
    MESSAGE_TYPES,
    Ack,
    Batch,
    ErrorReply,
    Event,
    ExperimentStatus,
    NoWork,
    Progress,
    PullRequest,
    Result,
    StatusReply,
    StatusRequest,
    SubmitReply,
    SubmitRequest,
)
from protocol.results_version import RESULTS_VERSION
from protocol.spec import IMROSpec, PoleSpec, parse_spec

FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SPEC = parse_spec({"title": "t", "plant": {"name": "single-pole"}, "model": {"name": "imro"}, "runs": 3,
                   "seed": 7})


def batch(**over) -> Batch:
    d = dict(batch="b-1", experiment="exp-1", run=2, generation=5, plant=SPEC.plant.model_dump(),
             model=SPEC.model.model_dump(), genomes=np.arange(12.0).reshape(3, 4), starts=np.zeros((3, 2)),
             indices=np.array([10, 11, 12], dtype=np.int64), lease_s=30.0)
    d.update(over)
    return Batch(**d)


def result(**over) -> Result:
    d = dict(batch="b-1", worker="w-1", results_version=RESULTS_VERSION, fitness=np.array([1.0, -np.inf, 0.5]),
             steps=np.array([100, 0, 7], dtype=np.int64), status=np.array([0, 2, 0], dtype=np.int64),
             reasons=[None, "genome holds NaN", None])
    d.update(over)
    return Result(**d)


SAMPLES = [
    SubmitRequest(spec=SPEC),
    SubmitReply(experiment="exp-1"),
    StatusRequest(),
    StatusRequest(experiment="exp-1"),
    StatusReply(experiments=[ExperimentStatus(experiment="exp-1", title="IMRO", state="running", runs=50,
                                              runs_done=3, solved=2, evaluations=12345, workers=4)]),
    PullRequest(worker="w-1", capacity=64, results_version=RESULTS_VERSION),
    batch(),
    NoWork(retry_after_s=0.5),
    result(),
    Ack(batch="b-1", accepted=False, reason="duplicate"),
    Progress(experiment="exp-1", run=0, generation=3, evaluations=300, best_fitness=-math.inf, solved=False,
             layers=[{"layer": 0, "best": 1.5, "size": 25}]),
    Event(experiment="exp-1", kind="run_solved", run=4, data={"evaluations": 812, "genome": [0.1, 0.2]}),
    ErrorReply(code="invalid_spec", message="plant.pole_length: must be > 0", field="plant.pole_length"),
]


def raw(obj) -> bytes:
    """msgpack bytes of a hand-built message."""
    return msgpack.packb(obj, use_bin_type=True)


def ext(dtype, shape, data: bytes, code: int = 1) -> msgpack.ExtType:
    return msgpack.ExtType(code, msgpack.packb([dtype, shape, data], use_bin_type=True))


def wire_dict(msg) -> dict:
    """The map a message travels as, arrays replaced by their ExtType."""
    d = msg.model_dump()
    for k, v in d.items():
        if isinstance(v, np.ndarray):
            d[k] = ext(v.dtype.name, list(v.shape), v.astype(v.dtype.newbyteorder("<")).tobytes())
    return d


def refused(data: bytes, *words: str, **kw) -> str:
    with pytest.raises(CodecError) as info:
        decode(data, **kw)
    text = str(info.value)
    for w in words:
        assert w in text, f"{w!r} not in {text!r}"
    return text


# ----------------------------------------------------------------------------------------- round trips


def test_every_message_type_has_a_sample():
    assert {m.type for m in SAMPLES} == set(MESSAGE_TYPES)


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: m.type)
def test_round_trip(msg):
    back = decode(encode(msg))
    assert type(back) is type(msg) and back == msg
    assert back.schema_version == 1
    for name in type(msg).model_fields:
        a, b = getattr(msg, name), getattr(back, name)
        if isinstance(a, np.ndarray):
            assert b.dtype == a.dtype and b.shape == a.shape and np.array_equal(a, b, equal_nan=True)
            assert b.flags.writeable and b.flags.c_contiguous and b.flags.owndata


def test_decoded_arrays_are_fresh():
    data = encode(batch())
    one, two = decode(data), decode(data)
    one.genomes[0, 0] = 99.0
    assert two.genomes[0, 0] == 0.0 and not np.shares_memory(one.genomes, two.genomes)


def test_spec_survives_the_trip():
    back = decode(encode(SubmitRequest(spec=SPEC)), expected=SubmitRequest)
    assert back.spec == SPEC and isinstance(back.spec.plant, PoleSpec)


def test_batch_parts_validate_with_protocol_spec():
    b = decode(encode(batch()), expected=Batch)
    assert isinstance(b.plant_spec(), PoleSpec) and isinstance(b.model_spec(), IMROSpec) and b.size == 3
    with pytest.raises(ValidationError):
        batch(plant={"name": "single-pole", "pole_lenght": 2.0}).plant_spec()


def test_nan_genomes_are_accepted_and_kept():
    g = np.array([[np.nan, 1.0], [np.inf, -np.inf]])
    back = decode(encode(batch(genomes=g, starts=np.zeros((2, 0)), indices=np.array([0, 1]))))
    assert np.isnan(back.genomes[0, 0]) and back.genomes[1, 0] == np.inf and back.starts.shape == (2, 0)


def test_expected_type():
    data = encode(Ack(batch="b", accepted=True))
    assert isinstance(decode(data, expected=(Result, Ack)), Ack)
    refused(data, "unexpected message type 'ack'", "Result", expected=Result)


def test_numpy_scalars_and_arrays_inside_dicts():
    e = Event(experiment="e", kind="run_done", data={"best": np.float64(2.5), "n": np.int64(3), "ok": np.bool_(1),
                                                     "mask": np.array([True, False])})
    back = decode(encode(e))
    assert back.data["best"] == 2.5 and back.data["n"] == 3 and back.data["ok"] is True
    assert back.data["mask"].dtype == np.bool_ and back.data["mask"].tolist() == [True, False]


def test_json_keeps_minus_infinity():
    p = next(m for m in SAMPLES if isinstance(m, Progress) and m.best_fitness == -np.inf)
    assert '"-Infinity"' in p.model_dump_json() and Progress.model_validate_json(p.model_dump_json()) == p


# ----------------------------------------------------------------------------------------- properties

_genomes = st.integers(1, 6).flatmap(lambda b: st.tuples(
    hnp.arrays(np.float64, st.tuples(st.just(b), st.integers(1, 8)), elements=st.floats(allow_nan=True)),
    hnp.arrays(np.float64, st.tuples(st.just(b), st.integers(0, 5)),
               elements=st.floats(allow_nan=False, allow_infinity=False)),
    hnp.arrays(np.int64, st.just((b,)), elements=st.integers(0, 2**63 - 1))))


@FAST
@given(parts=_genomes, run=st.integers(0, 2**63 - 1), lease=st.floats(1e-3, 1e6),
       ident=st.from_regex(r"[a-z0-9_-]{1,128}", fullmatch=True))
def test_batch_round_trip_property(parts, run, lease, ident):
    g, s, i = parts
    msg = batch(batch=ident, genomes=g, starts=s, indices=i, run=run, lease_s=lease)
    back = decode(encode(msg), expected=Batch)
    assert back == msg and back.genomes.dtype == np.float64 and back.indices.dtype == np.int64
    assert np.array_equal(np.isnan(back.genomes), np.isnan(g))


_results = st.integers(1, 8).flatmap(lambda b: st.tuples(
    hnp.arrays(np.float64, (b,), elements=st.floats(allow_nan=False, max_value=1e300) | st.just(-math.inf)),
    hnp.arrays(np.int64, (b,), elements=st.integers(0, 2**63 - 1)),
    hnp.arrays(np.int64, (b,)),
    st.lists(st.none() | st.text(max_size=20), min_size=b, max_size=b)))


@FAST
@given(parts=_results)
def test_result_round_trip_property(parts):
    f, steps, status, reasons = parts
    msg = result(fitness=f, steps=steps, status=status, reasons=reasons)
    back = decode(encode(msg), expected=Result)
    assert back == msg and back.reasons == reasons and back.status.dtype == np.int64


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_arbitrary_bytes_only_raise_codec_error(data):
    try:
        decode(data)
    except CodecError:
        pass


_leaf = (st.none() | st.booleans() | st.integers(-2**64, 2**64) | st.floats() | st.text(max_size=8)
         | st.binary(max_size=8)
         | st.builds(lambda c, p: msgpack.ExtType(c, p), st.sampled_from([1, 1, 2, 127]), st.binary(max_size=12))
         | st.builds(msgpack.Timestamp, st.integers(0, 2**34), st.integers(0, 999_999_999))
         | st.builds(lambda d, s, b: ext(d, s, b), st.sampled_from(["float64", "int64", "bool", "float32", "<f8"]),
                     st.lists(st.integers(-2, 4), max_size=5) | st.just("3"), st.binary(max_size=40)))
_tree = st.recursive(_leaf, lambda kids: st.lists(kids, max_size=4)
                     | st.dictionaries(st.text(max_size=6) | st.sampled_from(["type", "batch", "genomes"]), kids,
                                       max_size=4), max_leaves=20)


@FAST
@given(tag=st.sampled_from(sorted(MESSAGE_TYPES)), version=st.sampled_from([1, 1, 1, 2, True, "1"]),
       fields=st.dictionaries(st.sampled_from(["batch", "experiment", "worker", "genomes", "starts", "indices",
                                               "fitness", "steps", "spec", "data", "layers", "capacity", "x"]),
                              _tree, max_size=6))
def test_structured_garbage_only_raises_codec_error(tag, version, fields):
    obj = {"type": tag, "schema_version": version, **fields}
    try:
        data = raw(obj)
    except (OverflowError, ValueError):
        assume(False)
    try:
        decode(data)
    except CodecError:
        pass


@FAST
@given(msg=st.sampled_from(SAMPLES), data=st.data())
def test_corrupted_bytes_only_raise_codec_error(msg, data):
    buf = bytearray(encode(msg))
    for _ in range(data.draw(st.integers(1, 4))):
        buf[data.draw(st.integers(0, len(buf) - 1))] = data.draw(st.integers(0, 255))
    try:
        decode(bytes(buf))
    except CodecError:
        pass


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: m.type)
def test_every_truncation_is_refused(msg):
    data = encode(msg)
    for n in range(len(data)):
        with pytest.raises(CodecError, match="truncated"):
            decode(data[:n])


# ----------------------------------------------------------------------------------------- refusals


def test_trailing_bytes():
    refused(encode(SAMPLES[1]) + b"\x00", "trailing")


def test_wrong_schema_version():
    d = Ack(batch="b", accepted=True).model_dump()
    refused(raw({**d, "schema_version": 2}), "schema version 2")
    refused(raw({**d, "schema_version": True}), "schema version True")
    refused(raw({k: v for k, v in d.items() if k != "schema_version"}), "missing schema_version")


def test_unknown_or_missing_type():
    refused(raw({"type": "launch_missiles", "schema_version": 1}), "unknown message type 'launch_missiles'")
    refused(raw({"schema_version": 1}), "missing message type")
    refused(raw([1, 2, 3]), "must be a msgpack map")


@pytest.mark.parametrize("dtype", ["float32", "object", "<f8", "O", "complex128"])
def test_disallowed_dtype_on_the_wire(dtype):
    d = wire_dict(result())
    d["fitness"] = ext(dtype, [3], bytes(24))
    refused(raw(d), "dtype", "not allowed")


@pytest.mark.parametrize("arr", [np.zeros(3, np.float32), np.array([None, 1], dtype=object), np.zeros(2, np.int32)])
def test_disallowed_dtype_on_encode(arr):
    with pytest.raises(CodecError, match="dtype .* not allowed"):
        encode(Event(experiment="e", kind="run_done", data={"x": arr}))


def test_disallowed_dtype_in_a_model_field():
    with pytest.raises(ValidationError, match="expected dtype float64, got float32"):
        result(fitness=np.zeros(3, np.float32))
    with pytest.raises(ValidationError, match="expected a numpy float64 array, got list"):
        result(fitness=[1.0, 2.0, 3.0])


def test_shape_bytes_mismatch():
    d = wire_dict(result())
    d["fitness"] = ext("float64", [3], bytes(16))
    refused(raw(d), "shape/bytes mismatch", "needs 24 bytes, got 16")


def test_malformed_arrays():
    d = wire_dict(result())
    for bad, word in [(ext("float64", [-1], b""), "negative"), (ext("float64", "3", bytes(24)), "shape"),
                      (ext("bool", [3], b"\x00\x01\x02"), "0 or 1"),
                      (msgpack.ExtType(1, b"\x93"), "malformed array header"),
                      (msgpack.ExtType(5, b""), "unknown ext type code 5")]:
        refused(raw({**d, "fitness": bad}), word)


def test_field_type_errors_name_the_field():
    d = wire_dict(batch())
    refused(raw({**d, "lease_s": -1.0}), "invalid batch", "lease_s")
    refused(raw({**d, "run": "2"}), "invalid batch", "run")  # strict: no string -> int coercion
    refused(raw({**d, "genomes": [[1.0]]}), "genomes", "expected a numpy float64 array")
    refused(raw({**d, "surprise": 1}), "surprise")
    spec = SubmitRequest(spec=SPEC).model_dump()
    spec["spec"]["plant"]["pole_length"] = -1.0
    with pytest.raises(CodecError, match="spec.plant.single-pole.pole_length") as info:
        decode(raw(spec))
    assert info.value.field == "spec.plant.single-pole.pole_length"


def test_timestamps_and_reserved_bytes_are_refused():
    d = {"type": "event", "schema_version": 1, "experiment": "e", "kind": "run_done", "data": {}}
    refused(raw({**d, "data": {"t": msgpack.Timestamp(5)}}), "Timestamp")
    refused(b"\xc1", "malformed msgpack")


def test_mismatched_batch_size_is_refused():
    with pytest.raises(ValidationError, match="starts has length 2 but genomes has 3"):
        batch(starts=np.zeros((2, 2)))
    with pytest.raises(ValidationError, match="indices has length 4"):
        batch(indices=np.arange(4))
    d = wire_dict(batch())
    d["indices"] = ext("int64", [2], bytes(16))
    refused(raw(d), "invalid batch", "indices", "B must match")
    with pytest.raises(ValidationError, match="reasons has length 1"):
        result(reasons=["x"])


def test_batch_and_result_content_rules():
    with pytest.raises(ValidationError, match="starts must be finite"):
        batch(starts=np.full((3, 2), np.nan))
    with pytest.raises(ValidationError, match="indices must be >= 0"):
        batch(indices=np.array([0, -1, 2]))
    with pytest.raises(ValidationError, match="B >= 1"):
        batch(genomes=np.zeros((0, 4)), starts=np.zeros((0, 2)), indices=np.zeros(0, np.int64))
    with pytest.raises(ValidationError, match="2 dimension"):
        batch(genomes=np.zeros(3))
    with pytest.raises(ValidationError, match="finite or -inf"):
        result(fitness=np.array([np.nan, 1.0, 2.0]))
    with pytest.raises(ValidationError, match="finite or -inf"):
        Progress(experiment="e", run=0, generation=0, evaluations=0, best_fitness=math.inf, solved=False)
    with pytest.raises(ValidationError):
        PullRequest(worker="w", capacity=4097, results_version=RESULTS_VERSION)
    with pytest.raises(ValidationError):
        ExperimentStatus(experiment="e", state="done", runs=2, runs_done=3)


def test_batch_runs_per_row():
    assert batch().row_runs().tolist() == [2, 2, 2]                      # no runs: every row is `run`
    b = batch(runs=np.array([2, 2, 7], dtype=np.int64))
    assert decode(encode(b), Batch).row_runs().tolist() == [2, 2, 7]
    with pytest.raises(pydantic.ValidationError, match="runs has length 2"):
        batch(runs=np.array([2, 7], dtype=np.int64))
    with pytest.raises(pydantic.ValidationError, match="runs must be >= 0"):
        batch(runs=np.array([2, -1, 7], dtype=np.int64))


def test_oversize_is_refused():
    big = batch(genomes=np.zeros((3, 1000)))
    with pytest.raises(CodecError, match="message too large"):
        encode(big, max_message_bytes=1000)
    data = encode(big)
    refused(data, "message too large", max_message_bytes=1000)
    refused(data, "array too large", max_array_elements=100)
    with pytest.raises(CodecError, match="array too large"):
        encode(big, max_array_elements=100)
    d = wire_dict(result())
    d["fitness"] = ext("float64", [2**62, 2**62], b"")
    refused(raw(d), "array too large")


def test_ndim_and_depth_limits():
    five = Event(experiment="e", kind="run_done", data={"x": np.zeros((1, 1, 1, 1, 1))})
    with pytest.raises(CodecError, match="5 dimensions"):
        encode(five)
    assert decode(encode(five, max_ndim=5), max_ndim=5).data["x"].shape == (1,) * 5
    refused(encode(five, max_ndim=5), "5 dimensions")
    nested: dict = {}
    node = nested
    for _ in range(40):
        node["k"] = {}
        node = node["k"]
    deep = Event(experiment="e", kind="run_done", data=nested)
    with pytest.raises(CodecError, match="nested deeper than 32"):
        encode(deep)
    data = encode(deep, max_depth=100)
    refused(data, "nested deeper than 32")
    refused(b"\x91" * 100_000 + b"\xc0", "nested")


def test_ids_in_messages_are_key_safe():
    for bad in ["", "a/b", "exp*", "E1", "x" * 129, "a$b"]:
        with pytest.raises(ValidationError):
            SubmitReply(experiment=bad)
    with pytest.raises(ValidationError):
        PullRequest(worker="w/**", capacity=1, results_version=RESULTS_VERSION)


def test_error_reply_from_validation_error():
    with pytest.raises(ValidationError) as info:
        parse_spec({"plant": {"name": "single-pole", "pole_length": -1}, "model": {"name": "imro"}})
    e = ErrorReply.from_validation_error(info.value, code="invalid_spec")
    assert e.field == "plant.single-pole.pole_length" and "pole_length" in e.message
    assert decode(encode(e)) == e


def test_encode_refuses_non_messages_and_decode_non_bytes():
    with pytest.raises(TypeError):
        encode({"type": "ack"})  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        decode("not bytes")  # type: ignore[arg-type]
    assert decode(bytearray(encode(SAMPLES[1]))) == SAMPLES[1]


# ----------------------------------------------------------------------------------------- keys


def test_keys():
    k = Keys()
    assert (k.submit, k.status, k.work, k.result) == ("grn/default/submit", "grn/default/status", "grn/default/work",
                                                       "grn/default/result")
    assert k.worker_token("w-1") == "grn/default/workers/w-1" and k.workers_any == "grn/default/workers/*"
    assert k.coordinator_token == "grn/default/coordinator"
    assert k.progress("exp_1") == "grn/default/exp/exp_1/progress" and k.events("e") == "grn/default/exp/e/events"
    assert k.progress_any == "grn/default/exp/*/progress" and k.events_any == "grn/default/exp/*/events"
    assert k.summary("e") == "grn/default/exp/e/summary" and k.summary_any == "grn/default/exp/*/summary"
    assert Keys("lab-2").submit == "grn/lab-2/submit"


@pytest.mark.parametrize("ns", ["", "A", "a/b", "a*", "**", "a$b", "#", "a?b", "x" * 65, " a", "ü", "@a", None, 1])
def test_bad_namespaces(ns):
    with pytest.raises(ValueError, match="namespace"):
        Keys(ns)  # type: ignore[arg-type]


_WILD = re.compile(r"[*$#?@]")


@FAST
@given(ns=st.text(max_size=70), ident=st.text(max_size=140))
def test_no_wildcard_injection(ns, ident):
    try:
        k = Keys(ns)
    except ValueError:
        return
    assert k.prefix.count("/") == 1 and not _WILD.search(k.prefix)
    for method, chunks in ((k.worker_token, 4), (k.progress, 5), (k.events, 5), (k.summary, 5)):
        try:
            key = method(ident)
        except ValueError:
            assert not re.fullmatch(r"[a-z0-9_-]{1,128}", ident)
            continue
        assert key.count("/") == chunks - 1 and not _WILD.search(key) and "" not in key.split("/")


def test_check_id():
    assert check_id("abc-1_2") == "abc-1_2"
    for bad in ["a b", "a/b", "*", "", "a\n"]:
        with pytest.raises(ValueError, match="id must be"):
            check_id(bad)


# ----------------------------------------------------------------------------------------- architecture


def test_protocol_imports_only_itself_pydantic_numpy_and_msgpack_in_codec_and_zenoh_in_session():
    """Layers: plants (their spec models with them) <- protocol <- models, workers, coordinator, grn. The spec
    imports the plant modules' ``[plant]`` models and their base; nothing else of ours."""
    root = pathlib.Path(__file__).resolve().parents[1] / "protocol"
    ours = {"coordinator", "workers", "grn", "models", "plants"}
    for path in root.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""] if node.level == 0 else []
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if path.name == "spec.py" and top == "plants":
                    continue
                assert top not in ours, f"{path.name} imports {name}"
                assert top != "zenoh" or path.name == "session.py", f"{path.name} imports zenoh"
                assert top != "msgpack" or path.name == "codec.py", f"{path.name} imports msgpack"


@pytest.mark.parametrize("arr", [np.zeros((0, 3)), np.arange(5), np.linspace(0, 1, 12).reshape(3, 4),
                                 np.linspace(0, 1, 31), np.linspace(0, 1, 8192), np.linspace(0, 1, 8193),
                                 np.linspace(0, 1, 1024 * 94).reshape(1024, 94), np.array([True, False]),
                                 np.linspace(0, 1, 20).reshape(4, 5).T, np.arange(10, dtype=">i8"), np.zeros(())],
                         ids=lambda a: f"{a.dtype}{list(a.shape)}")
def test_an_array_travels_as_msgpack_of_dtype_shape_and_its_little_endian_bytes(arr):
    """The ext payload is exactly msgpack [dtype, shape, bytes] (bin8, bin16 or bin32 by size), however built."""
    name = {"f": "float64", "i": "int64", "b": "bool"}[arr.dtype.kind]
    raw = np.ascontiguousarray(arr, dtype=codec.DTYPES[name]).tobytes()
    want = msgpack.ExtType(codec.ARRAY_EXT_CODE, msgpack.packb([name, list(arr.shape), raw], use_bin_type=True))
    assert codec._array_ext(arr, codec._limits(None, None, None, None)) == want
    assert codec._ext_hook(codec._limits(None, None, None, None), want.code, want.data).tobytes() == raw


def test_plants_import_nothing_of_the_protocol_or_above():
    root = pathlib.Path(__file__).resolve().parents[1] / "plants"
    above = {"protocol", "coordinator", "workers", "grn", "models"}
    for path in root.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                assert node.module.split(".")[0] not in above, f"plants/{path.name} imports {node.module}"
            elif isinstance(node, ast.Import):
                for a in node.names:
                    assert a.name.split(".")[0] not in above, f"plants/{path.name} imports {a.name}"
