"""compose/: the docker-compose file, the Dockerfile and the README (no Docker, no Zenoh: files and argparse).

The compose file is JSON (which is YAML) with whole-line ``#`` comments, so it is read here without PyYAML;
where PyYAML is installed it must read the same thing.
"""
from __future__ import annotations

import json
import re
import shlex
import tomllib
from pathlib import Path

import pytest

from grn.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = ROOT / "compose"
ROUTER_PORT = 7447
SITE = "/site"   # where every service mounts compose/site (made by `grn site init compose/site ...`) read-only


def load_compose(path: Path = COMPOSE / "docker-compose.yml") -> dict:
    text = path.read_text()
    data = json.loads("\n".join(line for line in text.splitlines() if not line.lstrip().startswith("#")))
    try:
        import yaml
    except ImportError:  # PyYAML is not a dependency: JSON is enough
        return data
    assert yaml.safe_load(text) == data, "YAML and JSON readings of the compose file differ"
    return data


@pytest.fixture(scope="module")
def compose() -> dict:
    return load_compose()


def command(service: dict) -> list[str]:
    cmd = service["command"]
    return shlex.split(cmd) if isinstance(cmd, str) else list(cmd)


def parse(argv: list[str]):
    """argparse's reading of ``grn ARGV`` (SystemExit, i.e. a failed test, if it is not a grn command line)."""
    return build_parser().parse_args(argv)


def test_services_exist_and_share_one_image(compose):
    services = compose["services"]
    assert {"router", "coordinator", "worker"} <= set(services)
    images = {s.get("image") for s in services.values()}
    assert len(images) == 1 and None not in images
    for name, s in services.items():
        assert s["build"] == {"context": "..", "dockerfile": "compose/Dockerfile"}, name
        assert (COMPOSE / s["build"]["context"] / s["build"]["dockerfile"]).resolve() == COMPOSE / "Dockerfile"


@pytest.mark.parametrize("name", ["router", "coordinator", "worker"])
def test_each_command_is_a_grn_command_line(compose, name):
    args = parse(command(compose["services"][name]))
    assert args.command == name
    assert args.func.__name__ == f"cmd_{name}"


def test_the_router_serves_the_site_on_the_published_port(compose):
    router = compose["services"]["router"]
    args = parse(command(router))
    assert args.site == SITE and args.role == "router" and not args.listen and not args.connect
    assert f"{ROUTER_PORT}:{ROUTER_PORT}" in router["ports"]
    assert f"./site:{SITE}:ro" in router["volumes"]


@pytest.mark.parametrize("name", ["coordinator", "worker"])
def test_coordinator_and_workers_reach_only_the_router_with_their_roles_certificate(compose, name):
    service = compose["services"][name]
    args = parse(command(service))
    # on a site: the role's certificate, client mode, the site's router (tls/router:7447), no listener
    assert args.site == SITE and args.role == name and not args.listen and not args.connect and not args.insecure
    assert f"./site:{SITE}:ro" in service["volumes"]
    # started once the router accepts connections: a coordinator's client-mode session that finds no router
    # fails to open (a worker's retries)
    assert service["depends_on"]["router"]["condition"] == "service_healthy"
    assert compose["services"]["router"]["healthcheck"]["test"][0] == "CMD"


# The property names that docker-compose 1.29.2 accepts where this file uses keys, from the schema it validates
# with (compose/config/compose_spec.json in its package; a file without "version" is read with it). Compose v2
# accepts all of them; 1.29 refuses any other key ("does not match any of the regexes: '^x-'").
COMPOSE_129_TOP = {"version", "services", "networks", "volumes", "secrets", "configs"}
COMPOSE_129_SERVICE = {
    "blkio_config", "build", "cap_add", "cap_drop", "cgroup_parent", "command", "configs", "container_name",
    "cpu_count", "cpu_percent", "cpu_period", "cpu_quota", "cpu_rt_period", "cpu_rt_runtime", "cpu_shares", "cpus",
    "cpuset", "credential_spec", "depends_on", "deploy", "device_cgroup_rules", "devices", "dns", "dns_opt",
    "dns_search", "domainname", "entrypoint", "env_file", "environment", "expose", "extends", "external_links",
    "extra_hosts", "group_add", "healthcheck", "hostname", "image", "init", "ipc", "isolation", "labels", "links",
    "logging", "mac_address", "mem_limit", "mem_reservation", "mem_swappiness", "memswap_limit", "network_mode",
    "networks", "oom_kill_disable", "oom_score_adj", "pid", "pids_limit", "platform", "ports", "privileged",
    "profiles", "pull_policy", "read_only", "restart", "runtime", "scale", "secrets", "security_opt", "shm_size",
    "stdin_open", "stop_grace_period", "stop_signal", "storage_opt", "sysctls", "tmpfs", "tty", "ulimits", "user",
    "userns_mode", "volumes", "volumes_from", "working_dir"}
COMPOSE_129_HEALTHCHECK = {"disable", "interval", "retries", "start_period", "test", "timeout"}
COMPOSE_129_BUILD = {"context", "dockerfile", "args", "labels", "cache_from", "network", "target", "shm_size",
                     "extra_hosts", "isolation"}
COMPOSE_129_DEPENDS_ON = {"condition"}
COMPOSE_129_CONDITIONS = {"service_started", "service_healthy", "service_completed_successfully"}
COMPOSE_129_VOLUME = {"driver", "driver_opts", "external", "labels", "name"}


def _unknown(keys, allowed: set[str]) -> set[str]:
    return {k for k in keys if k not in allowed and not k.startswith("x-")}


def test_only_keys_that_compose_1_29_accepts(compose):
    assert not _unknown(compose, COMPOSE_129_TOP), "top-level keys 1.29 rejects (a project `name`?)"
    assert "version" not in compose, "no version: both Compose v2 and 1.29 read the file as the Compose spec"
    for name, service in compose["services"].items():
        assert not _unknown(service, COMPOSE_129_SERVICE), name
        assert not _unknown(service.get("healthcheck", {}), COMPOSE_129_HEALTHCHECK), f"{name}: healthcheck"
        assert not _unknown(service.get("build", {}), COMPOSE_129_BUILD), f"{name}: build"
        for dep, cond in service.get("depends_on", {}).items():
            assert dep in compose["services"], f"{name} depends on an unknown service {dep}"
            assert not _unknown(cond, COMPOSE_129_DEPENDS_ON) and cond["condition"] in COMPOSE_129_CONDITIONS
    for name, volume in compose.get("volumes", {}).items():
        assert not _unknown(volume, COMPOSE_129_VOLUME), f"volume {name}"
    assert compose["volumes"]["grn-data"]["name"] == "grn-data", "the store's volume does not depend on -p NAME"


def test_the_router_health_check_probes_the_port_it_listens_on(compose):
    router = compose["services"]["router"]
    test = router["healthcheck"]["test"]
    assert test[0] == "CMD" and f"('127.0.0.1', {ROUTER_PORT})" in " ".join(test)  # 0.0.0.0 includes loopback


def test_the_worker_is_scalable(compose):
    worker = compose["services"]["worker"]
    assert "container_name" not in worker
    assert "hostname" not in worker
    assert not worker.get("ports"), "a fixed host port cannot be bound by more than one replica"
    assert worker.get("volumes") == [f"./site:{SITE}:ro"], "workers are stateless: only the site, read-only"
    assert parse(command(worker)).jobs == 1, "one process per container: scale with --scale worker=N"


def test_the_coordinator_keeps_its_store_in_a_volume(compose):
    coord = compose["services"]["coordinator"]
    args = parse(command(coord))
    db = Path(args.db_here or args.db)
    mounts = {v.split(":")[1]: v.split(":")[0] for v in coord["volumes"]}
    assert str(db.parent) in mounts
    assert mounts[str(db.parent)] in compose["volumes"]


def test_the_health_check_is_a_grn_status(compose):
    test = compose["services"]["coordinator"]["healthcheck"]["test"]
    assert test[:2] == ["CMD", "grn"]
    args = parse(test[2:])
    assert args.command == "status" and args.site == SITE and args.role == "client"


def test_namespaces_come_from_the_environment(compose):
    for name in ("coordinator", "worker"):
        env = compose["services"][name]["environment"]
        assert env["GRN_NAMESPACE"].startswith("${GRN_NAMESPACE")


def dockerfile() -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) of compose/Dockerfile, continuation lines joined, comments dropped."""
    text = re.sub(r"\\\n", " ", (COMPOSE / "Dockerfile").read_text())
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            word, _, rest = line.partition(" ")
            out.append((word.upper(), rest.strip()))
    return out


def test_dockerfile_builds_the_package_with_grn_as_entrypoint():
    steps = dockerfile()
    assert steps[0] == ("FROM", "python:3.11-slim")
    runs = [arg for ins, arg in steps if ins == "RUN"]
    assert any(re.search(r"\bpip install \.(\s|$)", r) for r in runs)
    entry = [arg for ins, arg in steps if ins == "ENTRYPOINT"]
    assert entry and json.loads(entry[-1]) == ["grn"]
    # every package pyproject installs is copied in (with pyproject.toml and the README it names)
    copied = {arg.split()[0].rstrip("/") for ins, arg in steps if ins == "COPY"}
    copied |= {w for ins, arg in steps if ins == "COPY" for w in arg.split()[:-1]}
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    packages = {p.rstrip("*") for p in project["tool"]["setuptools"]["packages"]["find"]["include"]}
    assert packages <= copied, packages - copied
    assert {"pyproject.toml", project["project"]["readme"]} <= copied
    for package in packages:
        assert (ROOT / package / "__init__.py").exists(), package


def test_readme_explains_scaling_other_hosts_and_security():
    text = (COMPOSE / "README.md").read_text()
    assert "docker compose up --scale worker=8" in text
    assert "grn site init compose/site --router-host router --router-host localhost" in text
    assert re.search(r"grn worker --site \S+", text) and "grn site issue" in text and "--insecure" in text
    assert "docs/security.md" in text
    # every grn command line shown in the README parses
    for line in text.splitlines():
        m = re.match(r"\s{4,}(grn \S.*)", line)
        if not m:
            continue
        argv = shlex.split(m.group(1).split("  #")[0])[1:]
        argv = [a.replace("EXP", "exp-1").replace("SPEC.toml", "spec.toml") for a in argv]
        parse(argv)
