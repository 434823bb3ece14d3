"""A grn "site": the CA, certificates and Zenoh configs of a mutual-TLS bus whose router enforces each role's rights.

    site = init_site(Path("site"), ["bus.example.org", "10.0.0.5"])   # grn site init site --router-host ...
    issue(Path("site"), "worker", "gpu1")                              # grn site issue site worker gpu1
    role_config(Path("site"), "worker", "gpu1")                        # -> site/zenoh-worker-gpu1.json5

Everything connects to the router in Zenoh client mode over ``tls/HOST:PORT`` and shows a certificate of the
site's CA (a connection without one, or with one of another CA, fails the TLS handshake). The router's
``access_control`` denies by default and allows each role, by its certificates' common names, only what it
does (``*`` stands for the namespace, so one site serves every namespace):

- coordinator: serve (queryables and replies) submit, status, work, result and ``exp/*/summary``; its liveliness
  token; watch worker tokens; publish progress and events, and learn of their subscribers (matching);
- worker: its liveliness token; find the coordinator's token; query work and result;
- client: find the coordinator's token; query submit, status and ``exp/*/summary``; subscribe to progress and
  events.

The default certificates' common names are the role names; ``issue`` adds ``worker-NAME`` / ``client-NAME``
and rewrites the router's config to admit it (the router must then be restarted). ``site.json`` records the
router hosts, the port and the issued names.
"""
from __future__ import annotations

import datetime
import ipaddress
import json
import os
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

__all__ = ["Site", "Issued", "ROLES", "ISSUABLE_ROLES", "DEFAULT_PORT", "init_site", "issue", "load_site",
           "role_config", "tls_paths", "access_control"]

ROLES = ("router", "coordinator", "worker", "client")
ISSUABLE_ROLES = ("worker", "client")      # the roles `issue` makes further certificates for
DEFAULT_PORT = 7447
MANIFEST = "site.json"
FORMAT = 1
NAME_MAX_LENGTH = 56                        # "client-" + 56 = 63: within X.509's 64-character common name
_NAME_RE = re.compile(r"[a-z0-9_-]+")
_LABEL_RE = re.compile(r"(?!-)[a-z0-9-]{1,63}(?<!-)")
_ALWAYS_HOSTS = ("localhost", "127.0.0.1")

# Each role's rights: (rule id suffix, flow, messages, key expressions under grn/<ns>/). Verified on zenoh 1.10.2
# with the router alone enforcing: ingress is what the router accepts from that role's sessions, egress what
# it forwards to them (both are needed: declarations, replies, tokens and matching all cross the router).
_SERVED = ("submit", "status", "work", "result", "exp/*/summary")
_WATCHED = ("exp/*/progress", "exp/*/events")
_RIGHTS: dict[str, tuple[tuple[str, str, tuple[str, ...], tuple[str, ...]], ...]] = {
    "coordinator": (
        ("serve", "ingress", ("declare_queryable", "reply"), _SERVED),
        ("queries", "egress", ("query",), _SERVED),
        ("token", "ingress", ("liveliness_token",), ("coordinator",)),
        ("watch-workers", "ingress", ("declare_liveliness_subscriber",), ("workers/*",)),
        ("worker-tokens", "egress", ("liveliness_token",), ("workers/*",)),
        ("publish", "ingress", ("put",), _WATCHED),
        ("subscribers", "egress", ("declare_subscriber",), _WATCHED),
    ),
    "worker": (
        ("token", "ingress", ("liveliness_token",), ("workers/*",)),
        ("find-coordinator", "ingress", ("liveliness_query",), ("coordinator",)),
        ("coordinator-token", "egress", ("liveliness_token",), ("coordinator",)),
        ("ask", "ingress", ("query",), ("work", "result")),
        ("replies", "egress", ("reply",), ("work", "result")),
    ),
    "client": (
        ("find-coordinator", "ingress", ("liveliness_query",), ("coordinator",)),
        ("coordinator-token", "egress", ("liveliness_token",), ("coordinator",)),
        ("ask", "ingress", ("query",), ("submit", "status", "exp/*/summary")),
        ("replies", "egress", ("reply",), ("submit", "status", "exp/*/summary")),
        ("watch", "ingress", ("declare_subscriber",), _WATCHED),
        ("updates", "egress", ("put",), _WATCHED),
    ),
}


@dataclass(frozen=True)
class Site:
    """A site directory as its ``site.json`` describes it."""

    directory: Path
    router_hosts: tuple[str, ...]
    port: int = DEFAULT_PORT
    issued: dict[str, tuple[str, ...]] = field(default_factory=lambda: {r: () for r in ISSUABLE_ROLES})

    def common_names(self, role: str) -> list[str]:
        """The certificate common names of ``role``: the role's own, then ``role-NAME`` per issued name."""
        return [role, *(f"{role}-{n}" for n in self.issued.get(role, ()))]

    def config(self, role: str, name: str | None = None) -> Path:
        """The Zenoh config file of ``role`` (of its issued certificate ``name``)."""
        return self.directory / f"zenoh-{_stem(role, name)}.json5"

    @property
    def endpoint(self) -> str:
        """Where the role configs connect: ``tls/<first router host>:<port>``."""
        return _endpoint(self.router_hosts[0] if self.router_hosts else "localhost", self.port)


@dataclass(frozen=True)
class Issued:
    """What :func:`issue` wrote; the router must be restarted with ``router_config`` to admit ``common_name``."""

    role: str
    name: str
    common_name: str
    certificate: Path
    private_key: Path
    config: Path
    router_config: Path


def init_site(directory: Path, router_hosts: list[str], *, days: int = 825, port: int = DEFAULT_PORT) -> Site:
    """Make a site in ``directory`` (new or empty): CA, a certificate and key per role, a Zenoh config per role.

    ``router_hosts`` are the DNS names and IP addresses the router is reached at (its certificate's SANs, with
    localhost and 127.0.0.1 always added; the role configs connect to the first, else localhost).

    Raises:
        ValueError: a directory that is not empty, a bad host name, port or number of days (one line).
    """
    directory = Path(directory)
    hosts = _hosts(router_hosts)
    if not isinstance(port, int) or isinstance(port, bool) or not 1 <= port <= 65535:
        raise ValueError(f"port must be a whole number 1-65535; got {port!r}")
    _check_days(days)
    if directory.exists() and (not directory.is_dir() or any(directory.iterdir())):
        raise ValueError(f"{directory} is not an empty directory; a site is made in a new or empty one")
    directory.mkdir(mode=0o700, parents=True, exist_ok=True)
    directory = directory.resolve()
    site = Site(directory, hosts, port)

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = _ca_certificate(ca_key, days)
    _write_key(directory / "ca-key.pem", ca_key)
    (directory / "ca.pem").write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    for role in ROLES:
        sans = [*hosts, *(h for h in _ALWAYS_HOSTS if h not in hosts)] if role == "router" else []
        _make_leaf(directory, role, role, ca, ca_key, days, sans)
    _write_manifest(site)
    for role in ROLES:
        _write_config(site, role)
    return site


def issue(directory: Path, role: str, name: str, *, days: int = 825) -> Issued:
    """Issue a further certificate of a worker or client, common name ``<role>-<name>``, and its Zenoh config.

    Rewrites the router's config so that its access control admits the new common name: a running router
    must be restarted to take it.

    Raises:
        ValueError: not a site, a role other than worker or client, a name not 1-56 characters of a-z, 0-9,
            '-', '_', a name already issued (one line).
    """
    site = load_site(directory)
    if role not in ISSUABLE_ROLES:
        raise ValueError(f"certificates are issued for {' or '.join(ISSUABLE_ROLES)}, not {role!r}")
    if not isinstance(name, str) or not 1 <= len(name) <= NAME_MAX_LENGTH or not _NAME_RE.fullmatch(name):
        raise ValueError(f"name must be 1-{NAME_MAX_LENGTH} characters of a-z, 0-9, '-', '_'; got {name!r}")
    if name in site.issued[role]:
        raise ValueError(f"{role} {name!r} is already issued in {site.directory}")
    _check_days(days)
    stem = _stem(role, name)
    if any((site.directory / f).exists() for f in (f"{stem}-cert.pem", f"{stem}-key.pem")):
        raise ValueError(f"{site.directory} already holds a certificate or key of {stem}; remove it first")
    ca_key = serialization.load_pem_private_key((site.directory / "ca-key.pem").read_bytes(), password=None)
    ca = x509.load_pem_x509_certificate((site.directory / "ca.pem").read_bytes())
    if not isinstance(ca_key, ec.EllipticCurvePrivateKey):
        raise ValueError(f"{site.directory / 'ca-key.pem'} is not an EC private key")
    cert, key = _make_leaf(site.directory, stem, f"{role}-{name}", ca, ca_key, days, [])
    site = Site(site.directory, site.router_hosts, site.port,
                {**site.issued, role: (*site.issued[role], name)})
    _write_config(site, role, name)
    _write_manifest(site)
    _write_config(site, "router")
    return Issued(role, name, f"{role}-{name}", cert, key, site.config(role, name), site.config("router"))


def load_site(directory: Path) -> Site:
    """The site in ``directory``, from its ``site.json``.

    Raises:
        ValueError: ``directory`` is not a site (no readable ``site.json`` of this format).
    """
    directory = Path(directory).resolve()
    try:
        data = json.loads((directory / MANIFEST).read_text())
        if data.get("format") != FORMAT:
            raise ValueError
        issued = {r: tuple(data["issued"].get(r, ())) for r in ISSUABLE_ROLES}
        return Site(directory, tuple(data["router_hosts"]), int(data["port"]), issued)
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        raise ValueError(f"{directory} is not a grn site (no valid {MANIFEST}; make one with "
                         f"`grn site init DIR --router-host HOST`)") from None


def role_config(directory: Path, role: str, name: str | None = None) -> Path:
    """The Zenoh config file a command of ``role`` (with issued certificate ``name``) uses in site ``directory``.

    Raises:
        ValueError: not a site, an unknown role, a name not issued, or a config file missing (one line).
    """
    site = load_site(directory)
    if role not in ROLES:
        raise ValueError(f"unknown role {role!r}; one of {', '.join(ROLES)}")
    if name is not None and name not in site.issued.get(role, ()):
        raise ValueError(f"site {site.directory} has no {role} certificate {name!r}"
                         + (f" (issue one with `grn site issue DIR {role} {name}`)" if role in ISSUABLE_ROLES
                            else ""))
    path = site.config(role, name)
    if not path.is_file():
        raise ValueError(f"site {site.directory} has no {path.name}")
    return path


def tls_paths(directory: Path, role: str, name: str | None = None) -> dict[str, str]:
    """Zenoh config keys -> the role's TLS files in ``directory`` as it is found now: applied over the config
    file, so that a site directory copied to another path or host works as it is."""
    d, stem = Path(directory).resolve(), _stem(role, name)
    side = "listen" if role == "router" else "connect"
    return {"transport/link/tls/root_ca_certificate": str(d / "ca.pem"),
            f"transport/link/tls/{side}_certificate": str(d / f"{stem}-cert.pem"),
            f"transport/link/tls/{side}_private_key": str(d / f"{stem}-key.pem")}


def access_control(common_names: dict[str, list[str]]) -> dict:
    """The router's Zenoh 1.x ``access_control`` section: deny by default, each role's rights to its CNs."""
    rules, policies = [], []
    for role, rights in _RIGHTS.items():
        ids = []
        for suffix, flow, messages, tails in rights:
            ids.append(f"{role}-{suffix}")
            rules.append({"id": ids[-1], "messages": list(messages), "flows": [flow], "permission": "allow",
                          "key_exprs": [f"grn/*/{t}" for t in tails]})
        policies.append({"id": role, "rules": ids, "subjects": [role]})
    subjects = [{"id": role, "cert_common_names": list(common_names[role])} for role in _RIGHTS]
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


# --------------------------------------------------------------------------------------------- helpers
def _stem(role: str, name: str | None) -> str:
    return role if name is None else f"{role}-{name}"


def _endpoint(host: str, port: int) -> str:
    try:
        if ipaddress.ip_address(host).version == 6:
            return f"tls/[{host}]:{port}"
    except ValueError:
        pass
    return f"tls/{host}:{port}"


def _hosts(router_hosts: list[str]) -> tuple[str, ...]:
    if isinstance(router_hosts, str):
        raise ValueError(f"router_hosts must be a list of host names, not the string {router_hosts!r}")
    out: list[str] = []
    for raw in router_hosts:
        host = str(raw).strip().lower()
        if host.startswith("[") and host.endswith("]"):
            host = host[1:-1]
        try:
            host = str(ipaddress.ip_address(host))
        except ValueError:
            if not (len(host) <= 253 and all(_LABEL_RE.fullmatch(p) for p in host.split("."))):
                raise ValueError(f"router host must be a DNS name or an IP address; got {raw!r}") from None
        if host not in out:
            out.append(host)
    return tuple(out)


def _check_days(days: int) -> None:
    if not isinstance(days, int) or isinstance(days, bool) or days < 1:
        raise ValueError(f"days must be a positive whole number; got {days!r}")


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _validity(days: int) -> tuple[datetime.datetime, datetime.datetime]:
    now = datetime.datetime.now(datetime.UTC)
    return now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=days)


def _key_usage(ca: bool) -> x509.KeyUsage:
    return x509.KeyUsage(digital_signature=True, key_cert_sign=ca, crl_sign=ca, content_commitment=False,
                         key_encipherment=False, data_encipherment=False, key_agreement=False,
                         encipher_only=False, decipher_only=False)


def _ca_certificate(key: ec.EllipticCurvePrivateKey, days: int) -> x509.Certificate:
    start, end = _validity(days)
    name = _name("grn site CA")
    return (x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(key.public_key())
            .serial_number(x509.random_serial_number()).not_valid_before(start).not_valid_after(end)
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(_key_usage(ca=True), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .sign(key, hashes.SHA256()))


def _make_leaf(directory: Path, stem: str, common_name: str, ca: x509.Certificate,
               ca_key: ec.EllipticCurvePrivateKey, days: int, sans: list[str]) -> tuple[Path, Path]:
    """``<stem>-cert.pem`` and ``<stem>-key.pem`` (0600): a P-256 certificate of ``common_name`` signed by the CA;
    with ``sans`` (a router) it is also a server certificate for those names."""
    key = ec.generate_private_key(ec.SECP256R1())
    start, end = _validity(days)
    usages = [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH] if sans else \
        [ExtendedKeyUsageOID.CLIENT_AUTH]
    builder = (x509.CertificateBuilder().subject_name(_name(common_name)).issuer_name(ca.subject)
               .public_key(key.public_key()).serial_number(x509.random_serial_number())
               .not_valid_before(start).not_valid_after(min(end, ca.not_valid_after_utc))
               .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
               .add_extension(_key_usage(ca=False), critical=True)
               .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
               .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
               .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()),
                              critical=False))
    if sans:
        builder = builder.add_extension(x509.SubjectAlternativeName([_san(h) for h in sans]), critical=False)
    cert = builder.sign(ca_key, hashes.SHA256())
    key_path, cert_path = directory / f"{stem}-key.pem", directory / f"{stem}-cert.pem"
    _write_key(key_path, key)
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return cert_path, key_path


def _san(host: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    """A new file of mode 0600 (made so, never chmod-ed) holding the PKCS#8 PEM of ``key``."""
    pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                            serialization.NoEncryption())
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(pem)


def _write_text(path: Path, text: str) -> None:
    """Replace ``path`` atomically (a reader never sees half a file)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.chmod(tmp, 0o644)   # a public file: mkstemp makes 0600
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _write_manifest(site: Site) -> None:
    data = {"format": FORMAT, "router_hosts": list(site.router_hosts), "port": site.port, "roles": list(ROLES),
            "issued": {r: list(site.issued[r]) for r in ISSUABLE_ROLES}}
    _write_text(site.directory / MANIFEST, json.dumps(data, indent=2) + "\n")


def _config(site: Site, role: str, name: str | None = None) -> dict:
    d, stem = site.directory, _stem(role, name)
    tls = {"root_ca_certificate": str(d / "ca.pem"), "enable_mtls": True}
    common = {"scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}
    if role == "router":
        tls.update(listen_certificate=str(d / "router-cert.pem"), listen_private_key=str(d / "router-key.pem"),
                   close_link_on_expiration=True)
        return {"mode": "router", "listen": {"endpoints": [f"tls/0.0.0.0:{site.port}"]}, **common,
                "transport": {"link": {"protocols": ["tls"], "tls": tls}},
                "access_control": access_control({r: site.common_names(r) for r in _RIGHTS})}
    tls.update(connect_certificate=str(d / f"{stem}-cert.pem"), connect_private_key=str(d / f"{stem}-key.pem"),
               verify_name_on_connect=True)
    return {"mode": "client", "connect": {"endpoints": [site.endpoint]}, "listen": {"endpoints": []}, **common,
            "transport": {"link": {"protocols": ["tls"], "tls": tls}}}


def _write_config(site: Site, role: str, name: str | None = None) -> None:
    who = role if name is None else f"{role} {name!r} (common name {role}-{name})"
    head = (f"// grn site: the Zenoh config of the {who}; made by `grn site`, "
            + ("rewritten by every `grn site issue`.\n" if role == "router" else "paths are absolute.\n"))
    _write_text(site.config(role, name), head + json.dumps(_config(site, role, name), indent=2) + "\n")
