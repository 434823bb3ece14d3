"""The Python API (grn, grn.client, docs/api.md): docs/api.md's example runs as written and does what it says;
specs in every form; a client waits for a coordinator and fails with the documented one-line message."""
from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

import grn
from coordinator.experiment import run_one
from coordinator.service import Coordinator
from coordinator.store import experiment_id
from grn import BusOptions, Client, ClientError, Event, ExperimentSpec, Progress, SpecError, as_spec, load_spec
from grn.errors import without_source_location
from workers.evaluate import evaluate

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "api.md"

SPEC_TOML = """\
title = "api test"
runs = 2
seed = 4
[plant]
name = "pattern"
[model]
name = "imro"
[budget]
evaluations = 60
"""


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def doc_example() -> str:
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)
    assert len(blocks) == 1, "docs/api.md has one runnable (```python) example"
    return blocks[0]


# ------------------------------------------------------------------------------------------- the example


def test_the_documented_example_runs_and_matches_an_in_process_run(capsys):
    ns: dict = {"__name__": "api_example"}
    exec(compile(doc_example(), str(DOC), "exec"), ns)
    out = capsys.readouterr().out.splitlines()
    spec = load_spec_text(ns["SPEC"])
    eid, summary, messages = ns["eid"], ns["summary"], ns["messages"]

    assert eid == experiment_id(spec) and summary["experiment"] == eid
    assert summary["run_count"] == spec.runs == len(summary["runs"]) == 3
    # the distributed runs are the in-process runs, field for field
    local = [json.loads(json.dumps(run_one(spec, r, evaluate).summary())) for r in range(spec.runs)]
    assert summary["runs"] == local
    solved = sum(r["solved"] for r in local)
    assert 0 < solved < spec.runs, "the example should show solved and unsolved runs"
    assert summary["success_rate"] == pytest.approx(solved / spec.runs)

    # typed messages: progress of every run, a run_done per run, the summary last
    assert all(isinstance(m, (Progress, Event)) for m in messages)
    assert {m.run for m in messages if isinstance(m, Progress)} == set(range(spec.runs))
    done = {m.run: m.data for m in messages if isinstance(m, Event) and m.kind == "run_done"}
    assert done == {r["run"]: r for r in local}
    assert isinstance(messages[-1], Event) and messages[-1].kind == "experiment_done"
    assert messages[-1].data == summary

    last = f"{eid}: 3 runs, {solved} solved, success rate {solved / spec.runs:.0%}"
    assert out[-1] == last
    assert f"It ends with `{last}`" in DOC.read_text().replace("\n", " "), "docs/api.md quotes the real output"
    assert not ns["worker_thread"].is_alive()


def load_spec_text(text: str) -> ExperimentSpec:
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as fh:
        fh.write(text)
    try:
        return load_spec(fh.name)
    finally:
        Path(fh.name).unlink()


# ------------------------------------------------------------------------------------------ the package


def test_import_grn_loads_neither_zenoh_nor_pydantic_nor_numpy():
    code = "import grn, sys; print([m for m in ('zenoh', 'pydantic', 'numpy') if m in sys.modules])"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]"


def test_every_public_name_resolves_and_nothing_else():
    for name in grn.__all__:
        assert getattr(grn, name) is not None, name
        assert name in dir(grn)
    assert grn.Client is Client and grn.BusOptions is BusOptions
    with pytest.raises(AttributeError, match="no_such_name"):
        grn.no_such_name  # noqa: B018


# ----------------------------------------------------------------------------------------------- specs


def test_a_spec_in_every_form_is_the_same_spec(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SPEC_TOML)
    want = load_spec(path)
    data = {"title": "api test", "runs": 2, "seed": 4, "plant": {"name": "pattern"}, "model": {"name": "imro"},
            "budget": {"evaluations": 60}}
    for source in (path, str(path), SPEC_TOML, data, want):
        assert as_spec(source) == want, type(source)
    assert as_spec(want) is want
    assert as_spec(SPEC_TOML, ["runs=5", "plant.pattern=2"]) == want.model_copy(
        update={"runs": 5, "plant": want.plant.model_copy(update={"pattern": 2})})
    assert as_spec(want, ["seed=9"]).seed == 9


@pytest.mark.parametrize("source, field, words", [
    (SPEC_TOML.replace('name = "pattern"', 'name = "pattern"\npatern = 2'), "plant.patern", "unknown field"),
    (SPEC_TOML.replace("evaluations = 60", "evaluations = 0"), "budget.evaluations", "must be > 0, got 0"),
    (SPEC_TOML.replace('name = "pattern"', 'name = "patern"'), "plant.name", "patern"),
    ({"model": {"name": "imro"}}, "plant", "required"),
])
def test_an_invalid_spec_is_a_one_line_error_naming_the_field(source, field, words):
    with pytest.raises(SpecError) as info:
        as_spec(source)
    err = info.value
    assert isinstance(err, ValueError) and isinstance(err, ClientError) and err.code == "invalid_spec"
    assert err.field == field
    assert "\n" not in str(err) and f"{field}: " in str(err) and words in str(err)


def test_unreadable_specs_are_one_line_errors(tmp_path):
    cases = {
        str(tmp_path / "missing.toml"): "cannot read spec",
        "runs = \n": "not TOML",
        42: "not int",
    }
    for source, words in cases.items():
        with pytest.raises(SpecError, match=words) as info:
            as_spec(source)
        assert "\n" not in str(info.value)
    with pytest.raises(SpecError, match="expected KEY=VALUE"):
        as_spec(SPEC_TOML, ["runs"])


def test_submit_refuses_a_bad_spec_before_asking_anyone():
    with Client(BusOptions(connect=(free_endpoint(),)), wait_s=30) as client:
        t0 = time.monotonic()
        with pytest.raises(SpecError, match="budget.evaluations"):
            client.submit({"plant": {"name": "pattern"}, "model": {"name": "imro"}, "budget": {"evaluations": -1}})
        assert time.monotonic() - t0 < 1


# ------------------------------------------------------------------------------- waiting for a coordinator


def test_no_coordinator_is_waited_for_then_named_in_one_line():
    endpoint = free_endpoint()
    with Client(BusOptions(connect=(endpoint,)), wait_s=1.5) as client:
        t0 = time.monotonic()
        with pytest.raises(ClientError) as info:
            client.status()
        took = time.monotonic() - t0
    assert info.value.code == "no_reply"
    assert str(info.value) == f"no coordinator answered at {endpoint} within 1.5 s; start one with `grn coordinator`"
    assert 1.5 <= took < 5
    with Client(BusOptions(connect=(endpoint,), namespace="lab"), wait_s=0) as client:
        with pytest.raises(ClientError) as info:
            client.submit(SPEC_TOML, retries=1)  # the older keyword: one attempt
    assert str(info.value) == (f"no coordinator answered at {endpoint} in namespace lab; start one with "
                               "`grn coordinator --namespace lab`")


def test_a_client_mode_session_with_nothing_to_connect_to_fails_without_rust_paths():
    endpoint = free_endpoint()
    t0 = time.monotonic()
    with pytest.raises(ClientError) as info:
        Client(BusOptions(mode="client", connect=(endpoint,)), wait_s=1)
    assert time.monotonic() - t0 >= 1
    message = str(info.value)
    assert info.value.code == "no_session" and endpoint in message and "`grn coordinator`" in message
    assert ".rs:" not in message and ".cargo" not in message and "\n" not in message


def test_zenoh_source_locations_are_stripped():
    raw = ("Unable to connect to any of [Single(tcp/127.0.0.1:7999)]!  at /root/.cargo/git/checkouts/"
           "zenoh-9c599d5ef3e0480e/cc83980/zenoh/src/net/runtime/orchestrator.rs:447.")
    assert without_source_location(raw) == "Unable to connect to any of [Single(tcp/127.0.0.1:7999)]!"


@pytest.mark.parametrize("mode", ["client", "peer"])
def test_a_client_started_before_its_coordinator_waits_for_it(tmp_path, mode):
    """client mode: the session open is retried; peer mode: the session opens, the query is retried."""
    endpoint, namespace = free_endpoint(), f"api-{mode}"
    started: list[Coordinator] = []
    late = threading.Timer(1.5, lambda: started.append(
        Coordinator(BusOptions(listen=(endpoint,), namespace=namespace), str(tmp_path / "db.sqlite")).start()))
    t0 = time.monotonic()
    late.start()
    try:
        with Client(BusOptions(mode=mode, connect=(endpoint,), namespace=namespace), wait_s=20) as client:
            reply = client.status()
            eid = client.submit(SPEC_TOML)
            assert eid == experiment_id(as_spec(SPEC_TOML)) and client.summary(eid) is None  # no worker: running
        assert reply.experiments == [] and time.monotonic() - t0 >= 1.5
    finally:
        late.join()
        for c in started:
            c.stop()
