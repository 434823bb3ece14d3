"""grn.site: the files of a site (CA, per-role certificates and keys, Zenoh configs, the router's ACL), issue(),
role_config() and their one-line errors; and one in-process smoke test that zenoh opens the router with that ACL
and routes an issued worker's query (the full allow/deny matrix is the integration tests')."""
from __future__ import annotations

import ipaddress
import json
import socket
import stat
from pathlib import Path

import pytest
import zenoh
from cryptography import x509
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from grn.site import ROLES, init_site, issue, load_site, role_config

HOSTS = ["bus.example.org", "10.0.0.5", "::1"]

# The rights verified end to end on zenoh 1.10.2 (each rule, and each message of a rule, is needed by some allowed
# operation; making any rule two-way opens a denial): (id, flow, messages, key expressions).
EXPECTED_RULES = {
    "coordinator": [
        ("coordinator-serve", "ingress", ["declare_queryable", "reply"],
         ["grn/*/submit", "grn/*/status", "grn/*/work", "grn/*/result", "grn/*/exp/*/summary"]),
        ("coordinator-queries", "egress", ["query"],
         ["grn/*/submit", "grn/*/status", "grn/*/work", "grn/*/result", "grn/*/exp/*/summary"]),
        ("coordinator-token", "ingress", ["liveliness_token"], ["grn/*/coordinator"]),
        ("coordinator-watch-workers", "ingress", ["declare_liveliness_subscriber"], ["grn/*/workers/*"]),
        ("coordinator-worker-tokens", "egress", ["liveliness_token"], ["grn/*/workers/*"]),
        ("coordinator-publish", "ingress", ["put"], ["grn/*/exp/*/progress", "grn/*/exp/*/events"]),
        ("coordinator-subscribers", "egress", ["declare_subscriber"], ["grn/*/exp/*/progress", "grn/*/exp/*/events"]),
    ],
    "worker": [
        ("worker-token", "ingress", ["liveliness_token"], ["grn/*/workers/*"]),
        ("worker-find-coordinator", "ingress", ["liveliness_query"], ["grn/*/coordinator"]),
        ("worker-coordinator-token", "egress", ["liveliness_token"], ["grn/*/coordinator"]),
        ("worker-ask", "ingress", ["query"], ["grn/*/work", "grn/*/result"]),
        ("worker-replies", "egress", ["reply"], ["grn/*/work", "grn/*/result"]),
    ],
    "client": [
        ("client-find-coordinator", "ingress", ["liveliness_query"], ["grn/*/coordinator"]),
        ("client-coordinator-token", "egress", ["liveliness_token"], ["grn/*/coordinator"]),
        ("client-ask", "ingress", ["query"], ["grn/*/submit", "grn/*/status", "grn/*/exp/*/summary"]),
        ("client-replies", "egress", ["reply"], ["grn/*/submit", "grn/*/status", "grn/*/exp/*/summary"]),
        ("client-watch", "ingress", ["declare_subscriber"], ["grn/*/exp/*/progress", "grn/*/exp/*/events"]),
        ("client-updates", "egress", ["put"], ["grn/*/exp/*/progress", "grn/*/exp/*/events"]),
    ],
}


def _json5(path: Path) -> dict:
    """A site config: one leading // comment line, then JSON."""
    first, rest = path.read_text().split("\n", 1)
    assert first.startswith("//")
    return json.loads(rest)


def _cert(path: Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def _cn(cert: x509.Certificate) -> str:
    return cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value


@pytest.fixture(scope="module")
def site_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("s") / "site"
    init_site(d, HOSTS, days=30)
    return d


def test_files_keys_and_certificates(site_dir: Path):
    ca = _cert(site_dir / "ca.pem")
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    for stem in ("ca", *ROLES):
        mode = stat.S_IMODE((site_dir / f"{stem}-key.pem").stat().st_mode)
        assert mode == 0o600, (stem, oct(mode))
    for role in ROLES:
        cert = _cert(site_dir / f"{role}-cert.pem")
        cert.verify_directly_issued_by(ca)
        assert _cn(cert) == role
        key = serialization.load_pem_private_key((site_dir / f"{role}-key.pem").read_bytes(), None)
        assert isinstance(key, ec.EllipticCurvePrivateKey) and key.curve.name == "secp256r1"
        assert key.public_key().public_numbers() == cert.public_key().public_numbers()
        eku = list(cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value)
        assert eku == ([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH] if role == "router"
                       else [ExtendedKeyUsageOID.CLIENT_AUTH])
        assert 29 <= (cert.not_valid_after_utc - cert.not_valid_before_utc).days <= 30
    san = _cert(site_dir / "router-cert.pem").extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.DNSName) == ["bus.example.org", "localhost"]
    assert san.get_values_for_type(x509.IPAddress) == [ipaddress.ip_address(h) for h in ("10.0.0.5", "::1",
                                                                                         "127.0.0.1")]
    assert json.loads((site_dir / "site.json").read_text())["router_hosts"] == HOSTS


def test_role_configs(site_dir: Path):
    for role in ROLES:
        path = role_config(site_dir, role)
        assert path == site_dir.resolve() / f"zenoh-{role}.json5"
        zenoh.Config.from_file(str(path))   # zenoh parses it
        conf = _json5(path)
        tls = conf["transport"]["link"]["tls"]
        assert tls["enable_mtls"] is True and conf["transport"]["link"]["protocols"] == ["tls"]
        for key in ("root_ca_certificate", "listen_certificate", "listen_private_key", "connect_certificate",
                    "connect_private_key"):
            if key in tls:
                assert Path(tls[key]).is_absolute() and Path(tls[key]).is_file(), (role, key)
        assert conf["scouting"] == {"multicast": {"enabled": False}, "gossip": {"enabled": False}}
        if role == "router":
            assert conf["mode"] == "router" and tls["listen_certificate"].endswith("router-cert.pem")
            assert "connect_certificate" not in tls
        else:
            assert conf["mode"] == "client" and conf["listen"] == {"endpoints": []}
            assert conf["connect"]["endpoints"] == ["tls/bus.example.org:7447"]
            assert tls["verify_name_on_connect"] is True
            assert tls["connect_certificate"].endswith(f"/{role}-cert.pem")
            assert tls["connect_private_key"].endswith(f"/{role}-key.pem")
            assert "access_control" not in conf
    assert load_site(site_dir).endpoint == "tls/bus.example.org:7447"


def test_router_acl_shape(site_dir: Path):
    acl = _json5(role_config(site_dir, "router"))["access_control"]
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    assert len(rules) == len(acl["rules"])
    for expected in EXPECTED_RULES.values():
        for rule_id, flow, messages, keys in expected:
            assert rules.pop(rule_id) == {"id": rule_id, "messages": messages, "flows": [flow],
                                          "permission": "allow", "key_exprs": keys}
    assert not rules, f"unexpected rules {sorted(rules)}"
    assert acl["subjects"] == [{"id": r, "cert_common_names": [r]} for r in ("coordinator", "worker", "client")]
    assert acl["policies"] == [{"id": r, "rules": [x[0] for x in EXPECTED_RULES[r]], "subjects": [r]}
                               for r in ("coordinator", "worker", "client")]


def test_issue_adds_a_common_name_the_router_admits(tmp_path: Path):
    d = tmp_path / "site"
    init_site(d, ["localhost"])
    issued = issue(d, "worker", "gpu1")
    issue(d, "client", "alice")
    issue(d, "worker", "gpu_2")
    assert issued.common_name == "worker-gpu1" and issued.config == role_config(d, "worker", "gpu1")
    cert = _cert(issued.certificate)
    assert _cn(cert) == "worker-gpu1" and issued.certificate.name == "worker-gpu1-cert.pem"
    cert.verify_directly_issued_by(_cert(d / "ca.pem"))
    assert stat.S_IMODE(issued.private_key.stat().st_mode) == 0o600
    tls = _json5(issued.config)["transport"]["link"]["tls"]
    assert (tls["connect_certificate"], tls["connect_private_key"]) == (str(issued.certificate),
                                                                         str(issued.private_key))
    subjects = {s["id"]: s["cert_common_names"] for s in _json5(issued.router_config)["access_control"]["subjects"]}
    assert subjects == {"coordinator": ["coordinator"], "worker": ["worker", "worker-gpu1", "worker-gpu_2"],
                        "client": ["client", "client-alice"]}
    assert json.loads((d / "site.json").read_text())["issued"] == {"worker": ["gpu1", "gpu_2"], "client": ["alice"]}
    assert load_site(d).common_names("worker") == ["worker", "worker-gpu1", "worker-gpu_2"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _open(path: Path, mode: str, endpoints_key: str, endpoint: str) -> zenoh.Session:
    conf = zenoh.Config.from_file(str(path))
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5(endpoints_key, json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/shared_memory/enabled", "false")
    return zenoh.open(conf)


def test_router_enforces_the_acl_for_an_issued_worker(tmp_path: Path):
    d = tmp_path / "site"
    init_site(d, ["localhost"])
    issue(d, "worker", "w2")
    port = _free_port()
    sessions = [_open(role_config(d, "router"), "router", "listen/endpoints", f"tls/127.0.0.1:{port}")]
    try:
        coord, worker, client = (_open(role_config(d, r, n), "client", "connect/endpoints", f"tls/localhost:{port}")
                                 for r, n in (("coordinator", None), ("worker", "w2"), ("client", None)))
        sessions += [coord, worker, client]
        coord.declare_queryable("grn/lab/work", lambda q: q.reply(q.key_expr, b"batch"))
        coord.declare_queryable("grn/lab/submit", lambda q: q.reply(q.key_expr, b"accepted"))
        got = [r.ok.payload.to_bytes() for r in worker.get("grn/lab/work", timeout=5) if r.ok is not None]
        assert got == [b"batch"]
        assert [r for r in worker.get("grn/lab/submit", timeout=1) if r.ok is not None] == []
        assert [r for r in client.get("grn/lab/work", timeout=1) if r.ok is not None] == []
        foreign = init_site(tmp_path / "other", ["localhost"]).directory
        with pytest.raises(zenoh.ZError):   # a certificate of another CA: the TLS handshake fails
            sessions.append(_open(role_config(foreign, "worker"), "client", "connect/endpoints",
                                  f"tls/localhost:{port}"))
    finally:
        for s in reversed(sessions):
            s.close()


def _one_line(exc: pytest.ExceptionInfo) -> str:
    text = str(exc.value)
    assert text and "\n" not in text
    return text


def test_bad_inputs_give_one_line_value_errors(tmp_path: Path, site_dir: Path):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    cases = [
        (lambda: init_site(tmp_path / "full", ["localhost"]), "not an empty directory"),
        (lambda: init_site(tmp_path / "a", ["bad host!"]), "DNS name or an IP address"),
        (lambda: init_site(tmp_path / "b", "localhost"), "list of host names"),
        (lambda: init_site(tmp_path / "c", ["localhost"], days=0), "days"),
        (lambda: init_site(tmp_path / "d", ["localhost"], port=70000), "port"),
        (lambda: issue(site_dir, "coordinator", "x"), "worker or client"),
        (lambda: issue(site_dir, "worker", "Bad/Name"), "a-z, 0-9"),
        (lambda: issue(site_dir, "worker", ""), "a-z, 0-9"),
        (lambda: issue(tmp_path, "worker", "x"), "not a grn site"),
        (lambda: role_config(tmp_path, "worker"), "not a grn site"),
        (lambda: role_config(site_dir, "admin"), "unknown role"),
        (lambda: role_config(site_dir, "worker", "nobody"), "no worker certificate 'nobody'"),
        (lambda: role_config(site_dir, "router", "x"), "no router certificate"),
    ]
    for call, expected in cases:
        with pytest.raises(ValueError) as exc:
            call()
        assert expected in _one_line(exc), (expected, str(exc.value))
    assert not (tmp_path / "a").exists()   # nothing is written for a refused init


def test_issue_refuses_a_name_twice(tmp_path: Path):
    d = tmp_path / "site"
    init_site(d, [])
    issue(d, "client", "bob")
    with pytest.raises(ValueError) as exc:
        issue(d, "client", "bob")
    assert "already issued" in _one_line(exc)
    assert load_site(d).endpoint == "tls/localhost:7447"   # no router host: the configs connect to localhost
