"""A spec is data and the coordinator holds only what it must: ids that would import a module are refused unless
the host's operator allows it, the coordinator makes no environment, a batch a worker cannot evaluate ends its
experiment with the worker's reason, only a lease holder's result counts, a client's work is bounded, and no
session listens beyond loopback without TLS and authentication. Driven without a bus (the integration tests
in tests/integration/test_site.py do it over a real site)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import msgpack
import numpy as np
import pytest

from coordinator.service import Coordinator
from coordinator.store import Store, experiment_id
from grn.errors import SpecError
from grn.spec_input import as_spec
from plants import gymnasium_env
from plants.gymnasium_env import check_id_form
from plants.kinds import STATUS_REFUSED
from protocol import codec
from protocol.bus import BusOptions
from protocol.messages import Batch, ErrorReply, StatusReply, SubmitReply, SubmitRequest
from protocol.session import ExposureError, check_exposure, is_loopback, zenoh_config
from protocol.spec import parse_spec
from workers.service import _Setups, evaluate_batch, pull_request

ROOT = Path(__file__).resolve().parents[1]
CANARY_PLANT = {"name": "gymnasium", "id": "subprocess:getoutput", "max_episode_steps": 10}
SMALL = parse_spec({"title": "small", "plant": {"name": "pattern", "pattern": 1}, "model": {"name": "imro"},
                    "runs": 2, "seed": 1, "budget": {"evaluations": 200, "stop_at_success": False}})


def _canary_plant(canary: Path) -> dict:
    return {**CANARY_PLANT, "kwargs": {"cmd": f"echo ran >> {canary}"}}


def _grn(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "grn.cli", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=240, **kw)


# ---- specs name no code ------------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", ["subprocess:getoutput", "subprocess:Popen", "os:system", "builtins:eval"])
def test_an_id_that_imports_a_module_not_allowed_is_refused_naming_module_and_flag(env_id):
    module = env_id.split(":")[0]
    with pytest.raises(ValueError) as err:
        check_id_form(env_id)
    assert str(err.value) == (f"importing module {module!r} is not allowed on this host (its operator allows it "
                              f"with --allow-import {module}, or GRN_ALLOW_IMPORT={module})")
    assert module != "builtins" or "builtins" in sys.modules   # nothing was imported to say so


def test_only_the_projects_own_envs_module_is_allowed_by_default():
    assert gymnasium_env.DEFAULT_ALLOWED_IMPORTS == {"grn.envs"}
    assert check_id_form("grn.envs:grn/DoublePole-v0") == "grn.envs:grn/DoublePole-v0"
    assert check_id_form("CartPole-v1") == "CartPole-v1" and check_id_form("ALE/Pong-v5") == "ALE/Pong-v5"
    for bad in ("a b", "x:", ":Env-v0", "m.:E", "os:system;", "x" * 201):
        with pytest.raises(ValueError):
            check_id_form(bad)


def test_grn_run_on_the_canary_spec_runs_nothing_and_exits_2(tmp_path):
    canary = tmp_path / "canary.txt"
    spec = tmp_path / "canary.toml"
    spec.write_text('[plant]\nname = "gymnasium"\nid = "subprocess:getoutput"\n'
                    f'kwargs = {{cmd = "echo ran >> {canary}"}}\nmax_episode_steps = 10\n[model]\nname = "imro"\n')
    proc = _grn("run", str(spec), "--workers", "0", "--db", str(tmp_path / "r.sqlite"))
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.splitlines() == [
        f"{spec}: plant.id: importing module 'subprocess' is not allowed on this host (its operator allows it with "
        "--allow-import subprocess, or GRN_ALLOW_IMPORT=subprocess)"]
    # allowed, the module is imported but its callable is no gymnasium.Env subclass: still nothing runs
    proc = _grn("run", str(spec), "--workers", "0", "--db", str(tmp_path / "r.sqlite"), "--allow-import", "subprocess")
    assert proc.returncode == 2
    assert "neither registers 'getoutput' nor defines it as a gymnasium.Env subclass" in proc.stderr
    assert not canary.exists()


def test_allow_imports_is_the_operators_setting_and_reaches_child_processes(monkeypatch):
    monkeypatch.setattr(gymnasium_env, "_allowed", gymnasium_env.DEFAULT_ALLOWED_IMPORTS)
    monkeypatch.setenv(gymnasium_env.ALLOW_IMPORT_ENV, "")   # restored (unset) after the test
    assert gymnasium_env.allow_imports(["gymnasium.envs.classic_control"]) >= {"grn.envs",
                                                                               "gymnasium.envs.classic_control"}
    assert os.environ[gymnasium_env.ALLOW_IMPORT_ENV] == "gymnasium.envs.classic_control"
    with pytest.raises(ValueError, match="is not a module name"):
        gymnasium_env.allow_imports(["os; rm"])
    spec = as_spec({"plant": {"name": "gymnasium", "id": "gymnasium.envs.classic_control:CartPoleEnv",
                              "obs_scale": [0, 3, 0, 3], "max_episode_steps": 50}, "model": {"name": "imro"}})
    assert spec.plant.environment.action_n == 2


def test_kwargs_go_to_the_entry_point_only():
    with pytest.raises(SpecError, match="kwargs disable_env_checker: gymnasium.make's own keyword"):
        as_spec({"plant": {"name": "gymnasium", "id": "CartPole-v1", "obs_scale": [0, 3, 0, 3],
                           "kwargs": {"disable_env_checker": True}}, "model": {"name": "imro"}})


# ---- the coordinator makes no environment ------------------------------------------------------------------
def _described_cartpole():
    return as_spec({"title": "cp", "plant": {"name": "gymnasium", "id": "CartPole-v1", "obs_scale": [0, 3, 0, 3],
                                             "max_episode_steps": 30},
                    "model": {"name": "imro"}, "runs": 2, "budget": {"evaluations": 100}})


def test_the_client_describes_the_environment_and_the_experiment_id_ignores_the_description():
    spec = _described_cartpole()
    env = spec.plant.environment
    assert (env.discrete, env.action_n, env.max_episode_steps, env.reward_threshold) == (True, 2, 30, 475.0)
    assert env.observation_low[1] == -3.0 and env.observation_high[3] == 3.0
    bare = parse_spec(spec.model_dump(mode="json", exclude={"plant": {"environment"}}))
    assert bare.plant.environment is None and experiment_id(bare) == experiment_id(spec)


def test_a_coordinator_process_takes_a_gymnasium_spec_without_importing_gymnasium(tmp_path):
    spec = _described_cartpole()
    (tmp_path / "spec.json").write_text(spec.model_dump_json())
    code = ("import sys, json\n"
            "from coordinator.service import Coordinator\n"
            "from protocol import codec\n"
            "from protocol.bus import BusOptions\n"
            "from protocol.messages import SubmitRequest\n"
            "from protocol.spec import ExperimentSpec\n"
            f"spec = ExperimentSpec.model_validate_json(open({str(tmp_path / 'spec.json')!r}).read())\n"
            f"c = Coordinator(BusOptions(namespace='t'), {str(tmp_path / 'c.sqlite')!r})\n"
            "reply = codec.decode(codec.encode(c._on_submit(codec.encode(SubmitRequest(spec=spec)), 'k')))\n"
            "from coordinator.experiment import RunDriver\n"
            "req = RunDriver(spec, 0).request()\n"
            "print(type(reply).__name__, req.genomes.shape[0], 'gymnasium' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=240)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["SubmitReply", "25", "False"]


def test_a_gymnasium_spec_the_submitter_did_not_describe_is_refused(tmp_path):
    spec = _described_cartpole()
    bare = parse_spec(spec.model_dump(mode="json", exclude={"plant": {"environment"}}))
    coord = Coordinator(BusOptions(namespace="t"), str(tmp_path / "c.sqlite"))
    reply = coord._on_submit(codec.encode(SubmitRequest(spec=bare)), "grn/t/submit")
    assert isinstance(reply, ErrorReply) and reply.field == "plant.environment"
    assert reply.message.startswith("plant.environment: missing: the submitting client describes")


def test_a_direct_submit_of_the_canary_spec_is_refused_and_runs_nothing(tmp_path):
    canary = tmp_path / "canary.txt"
    message = msgpack.unpackb(codec.encode(SubmitRequest(spec=SMALL)))
    message["spec"]["plant"] = _canary_plant(canary)     # what a client skipping its own checks would put
    coord = Coordinator(BusOptions(namespace="t"), str(tmp_path / "c.sqlite"))
    reply = coord._on_submit(msgpack.packb(message), "grn/t/submit")
    assert isinstance(reply, ErrorReply) and reply.code == "invalid_spec"
    assert "importing module 'subprocess' is not allowed on this host" in reply.message
    assert not canary.exists()


# ---- a batch a worker cannot evaluate ends its experiment ----------------------------------------------------
def _batch(plant: dict, spec=SMALL) -> Batch:
    n = 3
    return Batch(batch="b" * 32, experiment="e", run=0, generation=0, plant=plant,
                 model=spec.model.model_dump(mode="json"), genomes=np.zeros((n, 4)), starts=np.zeros((n, 1)),
                 indices=np.arange(n, dtype=np.int64), lease_s=30.0, seed=1)


def test_a_worker_refuses_a_rogue_batch_with_a_reason_and_runs_nothing(tmp_path):
    canary = tmp_path / "canary.txt"
    result = evaluate_batch(_batch(_canary_plant(canary)), _Setups(), "w")
    assert (result.status == STATUS_REFUSED).all() and np.isneginf(result.fitness).all()
    assert "importing module 'subprocess' is not allowed on this host" in result.reasons[0]
    assert not canary.exists()


def test_a_worker_whose_environment_differs_from_the_submitters_refuses_the_batch():
    spec = _described_cartpole()
    plant = spec.plant.model_dump(mode="json")
    plant["environment"]["max_episode_steps"] = 31   # as if the submitter's package were another version
    result = evaluate_batch(_batch(plant, spec), _Setups(), "w")
    assert (result.status == STATUS_REFUSED).all()
    assert result.reasons[0].endswith("plant.environment: CartPole-v1 on this host differs from the submitter's "
                                      "(max_episode_steps)")


def _serve_refusing(coord: Coordinator, store: Store, reason: str) -> None:
    """Answer the first queued batch with a refused Result from its lease holder, and let the loop take it."""
    batch = coord._on_work(codec.encode(pull_request("w", 4096)), "grn/t/work")
    assert isinstance(batch, Batch)
    from workers.service import refused_result
    ack = coord._on_result(codec.encode(refused_result(batch, "w", reason)), "grn/t/result")
    assert ack.accepted
    coord._deliver_finished(store)


def test_a_refused_batch_ends_the_experiment_failed_with_the_workers_reason(tmp_path):
    db = tmp_path / "c.sqlite"
    coord = Coordinator(BusOptions(namespace="t"), str(db))
    store = Store(db)
    eid = experiment_id(SMALL)
    coord._admit(store, eid, SMALL, resume=False)
    coord._feed(store)
    _serve_refusing(coord, store, "batch refused: ValueError: gymnasium is not installed")
    assert store.status_of(eid) == "failed" and eid not in coord.experiments
    assert store.failure(eid) == "batch refused: ValueError: gymnasium is not installed"
    assert coord.dispatcher.queued_rows == 0                         # not re-queued, ever
    assert store.overview()[0]["reason"] == store.failure(eid)
    summary = coord._on_summary(b"", f"grn/t/exp/{eid}/summary")
    assert summary.code == "experiment_failed" and summary.message.endswith("gymnasium is not installed")
    listed = _grn("list", "--db", str(db))
    assert listed.stdout.split("\t")[1] == "failed" and "(batch refused: ValueError: gymnasium" in listed.stdout
    report = _grn("report", eid, "--db", str(db))
    assert f"experiment {eid} failed: batch refused: ValueError: gymnasium is not installed" in report.stdout


# ---- only the lease holder's result counts -------------------------------------------------------------------
def test_results_not_from_the_lease_holder_are_dropped_counted_and_logged_once_per_worker(tmp_path, caplog):
    db = tmp_path / "c.sqlite"
    coord = Coordinator(BusOptions(namespace="t"), str(db))
    store = Store(db)
    coord._admit(store, experiment_id(SMALL), SMALL, resume=False)
    coord._feed(store)
    batch = coord._on_work(codec.encode(pull_request("holder", 4096)), "grn/t/work")
    good = evaluate_batch(batch, _Setups(), "holder")
    for worker in ("intruder", "intruder", "other"):
        ack = coord._on_result(codec.encode(good.model_copy(update={"worker": worker})), "grn/t/result")
        assert not ack.accepted and "leased to another worker" in ack.reason
    forged = good.model_copy(update={"batch": "f" * 32})
    assert not coord._on_result(codec.encode(forged), "grn/t/result").accepted
    assert coord.refused_results == 4
    assert sum("intruder" in r.message for r in caplog.records) == 1   # once per worker id
    status = coord._on_status(b"", "grn/t/status")
    assert isinstance(status, StatusReply) and status.refused_results == 4
    assert coord._on_result(codec.encode(good), "grn/t/result").accepted   # the holder's still counts


def test_the_set_of_workers_said_refused_stays_bounded_under_invented_ids(tmp_path):
    from coordinator.limits import REFUSED_WORKERS_KEPT
    coord = Coordinator(BusOptions(namespace="t"), str(tmp_path / "c.sqlite"))
    for i in range(3 * REFUSED_WORKERS_KEPT):
        coord._refused_result(f"invented-{i}", "x")
    assert len(coord._refused_said) == REFUSED_WORKERS_KEPT and coord.refused_results == 3 * REFUSED_WORKERS_KEPT


# ---- one client cannot exhaust the coordinator --------------------------------------------------------------
def test_a_spec_beyond_max_work_and_a_submit_beyond_max_experiments_are_refused_in_one_line(tmp_path):
    coord = Coordinator(BusOptions(namespace="t"), str(tmp_path / "c.sqlite"), max_experiments=2, max_work=1000)
    big = parse_spec({**SMALL.model_dump(mode="json"), "runs": 6})
    reply = coord._on_submit(codec.encode(SubmitRequest(spec=big)), "k")
    assert reply.code == "too_much_work" and reply.field == "budget.evaluations"
    assert reply.message == ("runs x budget.evaluations = 1,200 evaluations; this coordinator takes at most 1,000 "
                             "per spec (grn coordinator --max-work)")
    specs = [parse_spec({**SMALL.model_dump(mode="json"), "seed": s}) for s in range(3)]
    assert [type(coord._on_submit(codec.encode(SubmitRequest(spec=s)), "k")) for s in specs[:2]] == [SubmitReply] * 2
    again = coord._on_submit(codec.encode(SubmitRequest(spec=specs[0])), "k")
    assert isinstance(again, SubmitReply)                                  # one it holds: not a new one
    reply = coord._on_submit(codec.encode(SubmitRequest(spec=specs[2])), "k")
    assert reply.code == "busy" and "holds 2 experiments queued or running, its limit" in reply.message


# ---- no open door beyond loopback ----------------------------------------------------------------------------
@pytest.mark.parametrize("endpoint, local", [
    ("tcp/127.0.0.1:7447", True), ("tcp/localhost:7447", True), ("tcp/[::1]:7447", True),
    ("unixsock-stream//tmp/z.sock", True), ("tcp/0.0.0.0:7447", False), ("tcp/[::]:7447", False),
    ("tcp/10.1.2.3:7447", False), ("tls/router.lab:7447", False), ("tcp/127.0.0.1:7447#iface=lo", True)])
def test_loopback_endpoints(endpoint, local):
    assert is_loopback(endpoint) is local


def test_listening_beyond_loopback_needs_tls_and_authentication_or_insecure(tmp_path):
    open_tcp = BusOptions(mode="router", listen=("tcp/0.0.0.0:7447",))
    with pytest.raises(ExposureError) as err:
        check_exposure(zenoh_config(open_tcp))
    assert "\n" not in str(err.value) and "grn site init" in str(err.value) and "--insecure" in str(err.value)
    check_exposure(zenoh_config(open_tcp), insecure=True)
    check_exposure(zenoh_config(BusOptions(mode="router", listen=("tcp/127.0.0.1:7447",))))
    tls_only = tmp_path / "tls.json5"
    tls_only.write_text('{transport: {link: {tls: {enable_mtls: false}}}}')
    with pytest.raises(ExposureError):   # TLS without authenticating the peers is still an open door
        check_exposure(zenoh_config(BusOptions(mode="router", listen=("tls/0.0.0.0:7447",),
                                               config_file=str(tls_only))))
    mtls = tmp_path / "mtls.json5"
    mtls.write_text('{transport: {link: {tls: {enable_mtls: true}}}}')
    check_exposure(zenoh_config(BusOptions(mode="router", listen=("tls/0.0.0.0:7447",), config_file=str(mtls))))
    with pytest.raises(ExposureError):   # plain tcp beside it is not covered by the TLS settings
        check_exposure(zenoh_config(BusOptions(mode="router", listen=("tls/0.0.0.0:7447", "tcp/0.0.0.0:7448"),
                                               config_file=str(mtls))))


@pytest.mark.parametrize("command", ["router", "coordinator"])
def test_a_service_told_to_listen_on_the_network_without_a_site_refuses_to_start(command, tmp_path):
    proc = _grn(command, "--listen", "tcp/0.0.0.0:17499", "--db", str(tmp_path / "c.sqlite"))
    assert proc.returncode == 2
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("refusing to listen on tcp/0.0.0.0:17499 without TLS")
    assert "grn site init" in lines[0] and "--insecure" in lines[0]
    assert not (tmp_path / "c.sqlite").exists()


def test_a_stored_spec_is_read_without_the_import_policy_but_submitted_with_it(monkeypatch):
    from coordinator.store import stored_spec
    data = {"plant": {"name": "gymnasium", "id": "my_envs:Env-v0", "max_episode_steps": 5}, "model": {"name": "imro"}}
    with pytest.raises(ValueError, match="importing module 'my_envs' is not allowed"):
        parse_spec(data)
    assert stored_spec(json.dumps(data)).plant.id == "my_envs:Env-v0"     # grn report, list, export: read only
    with pytest.raises(ValueError, match="importing module 'my_envs' is not allowed"):
        gymnasium_env.resolve("my_envs:Env-v0")                            # making it still asks


def test_batch_commands_with_a_site_go_to_its_coordinator():
    from grn.bus_commands import on_running_bus
    from grn.cli import build_parser
    assert on_running_bus(build_parser().parse_args(["reproduce", "6.2", "--site", "site"]))
    assert on_running_bus(build_parser().parse_args(["sweep", "s.toml", "--vary", "runs=1,2", "--site", "site"]))
    assert not on_running_bus(build_parser().parse_args(["reproduce", "6.2"]))


def test_a_grn_id_without_its_module_is_told_how_to_write_it(monkeypatch):
    import gymnasium
    # as in a process that has not imported grn.envs (an earlier test may have: its ids are registered then)
    monkeypatch.delitem(gymnasium.envs.registry, "grn/DoublePole-v0", raising=False)
    with pytest.raises(SpecError, match=r"registered by grn.envs: write grn.envs:grn/DoublePole-v0"):
        as_spec({"plant": {"name": "gymnasium", "id": "grn/DoublePole-v0"}, "model": {"name": "imro"}})
