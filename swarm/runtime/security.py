"""``--secure``: TLS on every link, a certificate per process, Zenoh access control.

The tool makes a throw-away certificate authority for the run (cryptography, EC P-256) under
``<out>/certs/<run-id>/``. Every process gets its own certificate whose common name is its
identity (``router`` or ``router@HOST``, ``fusion`` or ``fusion-R`` for replicas,
``recorder``, ``launcher``, ``uav-J``, ``injector``, ``etcd-J``), with the addresses it serves
at in its subject alternative names. Every router requires client certificates (mutual TLS,
router-to-router links included) and applies one access-control policy by common name,
default deny (``acl``): a UAV publishes only its own samples, events and token and hears only
its own waypoints and the estimates; only the fusion's identities publish waypoints and
estimates; the recorder only reads (and says what it saw: events, the truth); the injector
exists, and may forge samples, only when a schedule asks for it. A client without a
certificate of the run's CA cannot even open a session.

Over a cluster (``swarm run --hosts --secure``) the controller makes the certificates and
sends each host the files of its own processes over the ssh connection it already has (mode
0600, never through the bus); they live in the run's directory there and go with it.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
from dataclasses import dataclass, field
from pathlib import Path

from swarm.kernel.files import write_atomic
from swarm.kernel.keys import Keys

DEFAULT_PERMISSION = "deny"
LOCAL_ROLES = ("router", "fusion", "recorder", "launcher")  # a local run's fixed identities
ALL_MESSAGES = ("put", "delete", "declare_subscriber", "declare_queryable", "query", "reply",
                "liveliness_token", "liveliness_query", "declare_liveliness_subscriber")


@dataclass(frozen=True)
class BusRoles:
    """Who holds a certificate of the run, and so what the access control grants."""

    run_id: str
    uavs: tuple[int, ...]
    fusions: tuple[str, ...] = ("fusion",)  # replicas: fusion-1, fusion-2, ...
    routers: tuple[str, ...] = ("router",)  # a cluster: router@HOST, one per host
    injector: bool = False  # a schedule's inject faults: the only forger, only then
    etcd: tuple[str, ...] = ()  # etcd-J: members with TLS links (replicas)

    @property
    def names(self) -> list[str]:
        return [*self.routers, *self.fusions, "recorder", "launcher", "viewer",
                *(f"uav-{j}" for j in self.uavs), *(["injector"] if self.injector else []),
                *self.etcd]


# -- certificates ---------------------------------------------------------------------------
def _key():
    from cryptography.hazmat.primitives.asymmetric import ec

    return ec.generate_private_key(ec.SECP256R1())


def _write_private(path: Path, data: bytes) -> None:
    """A file only its owner reads (created so: never readable by others, not even briefly)."""
    import os

    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    path.chmod(0o600)


def make_pki(directory: Path, names: list[str], addresses: dict[str, list[str]] | None = None,
             days: int = 2) -> dict[str, dict[str, str]]:
    """A CA and one certificate per name (its common name; ``addresses[name]``: the IP
    addresses or host names it serves at, beside localhost); returns {name: {"cert": path,
    "key": path}} and "ca"."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    directory.mkdir(parents=True, exist_ok=True)
    directory.chmod(0o700)
    now = datetime.datetime.now(datetime.timezone.utc)
    ca_key = _key()
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "swarm run CA")])
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name)
          .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
          .not_valid_before(now - datetime.timedelta(minutes=5))
          .not_valid_after(now + datetime.timedelta(days=days))
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .sign(ca_key, hashes.SHA256()))
    out = {"ca": {"cert": str(directory / "ca.pem")}}
    (directory / "ca.pem").write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    for name in names:
        key = _key()
        sans = [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
        for a in (addresses or {}).get(name, []):
            try:
                sans.append(x509.IPAddress(ipaddress.ip_address(a)))
            except ValueError:
                sans.append(x509.DNSName(a))
        cert = (x509.CertificateBuilder()
                .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
                .issuer_name(ca_name).public_key(key.public_key())
                .serial_number(x509.random_serial_number())
                .not_valid_before(now - datetime.timedelta(minutes=5))
                .not_valid_after(now + datetime.timedelta(days=days))
                .add_extension(x509.SubjectAlternativeName(sans), critical=False)
                .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                      ExtendedKeyUsageOID.CLIENT_AUTH]),
                               critical=False)
                .sign(ca_key, hashes.SHA256()))
        (directory / f"{name}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        _write_private(directory / f"{name}.key", key.private_bytes(
            serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption()))
        out[name] = {"cert": str(directory / f"{name}.pem"),
                     "key": str(directory / f"{name}.key")}
    return out


def pki_at(directory: str, names: list[str]) -> dict[str, dict[str, str]]:
    """The paths ``make_pki`` wrote, as they are in ``directory`` (a host's copy)."""
    d = directory.rstrip("/")
    return {"ca": {"cert": f"{d}/ca.pem"},
            **{n: {"cert": f"{d}/{n}.pem", "key": f"{d}/{n}.key"} for n in names}}


# -- access control -------------------------------------------------------------------------
def _rule(rid, messages, keys, flows=("ingress", "egress")):
    return {"id": rid, "permission": "allow", "flows": list(flows), "messages": list(messages),
            "key_exprs": list(keys)}


def acl(roles: BusRoles) -> dict:
    """Every router's access_control block for one run (default deny)."""
    k = Keys(roles.run_id)
    block = AclBlock(k)
    for j in roles.uavs:
        block.grant(f"uav-{j}",
                    _sends([k.rss(j), k.event]),
                    *_receives([k.waypoint(j), k.tick(j), k.estimate]),
                    _token(k.alive("uav", j)), *_serves(k.history(j)),
                    *_asks(k.poses), *_asks(k.estimate),
                    *_asks(k.recorder_flush))
    watch_alive = [_rule("", ["declare_liveliness_subscriber", "liveliness_query"],
                         [k.tokens], flows=("ingress",)),
                   _rule("", ["liveliness_token"], [k.tokens], flows=("egress",))]
    for fusion in roles.fusions:
        block.grant(fusion,
                    _sends([k.waypoint("*"), k.tick("*"), k.estimate, k.event,
                            k.control]),
                    *_receives([k.rss("*"), k.control, k.estimate, k.waypoint("*"),
                                k.tick("*")]),  # (a standby hears the leader's word)
                    *watch_alive, _token(k.alive("fusion", "*")),
                    _token(k.alive("standby", "*")),
                    *_asks(k.history("*")), *_asks(k.recorder_history),
                    *_asks(k.recorder_flush), *_asks(k.estimate),
                    *_serves(k.poses), *_serves(k.estimate),
                    *_serves(k.fusion_history))
    block.grant("recorder",
                *_receives([k.all]), *watch_alive, _sends([k.truth, k.event]),
                _token(k.alive("recorder", "*")),
                *_asks(k.history("*")), *_asks(k.fusion_history),
                *_asks(k.launcher_history),  # a backfill
                *(r for key in (k.recorder_status, k.recorder_sync, k.recorder_flush,
                                k.recorder_history) for r in _serves(key)))
    block.grant("launcher",
                _sends([k.truth, k.event, k.control]),
                *_receives([k.estimate, k.control]), *watch_alive,
                *_asks(k.recorder_status), *_asks(k.recorder_sync),
                *_asks(k.recorder_flush), *_serves(k.launcher_history))
    block.grant("viewer", *_receives([k.all]), *watch_alive,
                *_asks(k.estimate), *_asks(k.recorder_status))
    if roles.injector:
        block.grant("injector", _sends([k.rss("*"), k.waypoint("*")]),
                    *_receives([k.rss("*")]), _token(k.alive("injector", "*")),
                    *_asks(k.history("*")))
    for router in roles.routers if len(roles.routers) > 1 else ():
        # the mesh: what a router forwards was checked where it entered the bus
        block.grant(router, _rule("", ALL_MESSAGES, [k.all]), add_declarations=False)
    return {"enabled": True, "default_permission": DEFAULT_PERMISSION, "rules": block.rules,
            "subjects": block.subjects, "policies": block.policies}


class AclBlock:
    """Rules, subjects and policies of an access_control block, a subject at a time."""

    def __init__(self, keys: Keys):
        self.keys = keys
        self.rules, self.subjects, self.policies = [], [], []

    def grant(self, subject: str, *rule_list, add_declarations: bool = True) -> None:
        # Everyone may learn where subscribers and queryables are (declarations only, no
        # data): a publisher that is not told of a subscriber sends nothing to it.
        if add_declarations:
            rule_list = rule_list + (_rule("", ["declare_subscriber", "declare_queryable"],
                                           [self.keys.all], flows=("egress",)),)
        self.subjects.append({"id": subject, "cert_common_names": [subject]})
        ids = []
        for i, r in enumerate(rule_list):
            r = dict(r, id=f"{subject}-{i}")  # (rule templates are shared between subjects)
            self.rules.append(r)
            ids.append(r["id"])
        self.policies.append({"id": f"{subject}-policy", "rules": ids, "subjects": [subject]})


def _sends(keys) -> dict:  # publish on keys
    return _rule("", ["put", "delete"], keys, flows=("ingress",))


def _receives(keys) -> list:  # subscribe to keys and be sent their data
    return [_rule("", ["declare_subscriber"], keys, flows=("ingress",)),
            _rule("", ["put", "delete"], keys, flows=("egress",))]


def _token(key: str) -> dict:  # hold a liveliness token
    return _rule("", ["liveliness_token"], [key], flows=("ingress",))


def _serves(key: str) -> list:  # answer queries on key
    return [_rule("", ["declare_queryable", "reply"], [key], flows=("ingress",)),
            _rule("", ["query"], [key], flows=("egress",))]


def _asks(key: str) -> list:  # query key and be sent the replies
    return [_rule("", ["query"], [key], flows=("ingress",)),
            _rule("", ["reply"], [key], flows=("egress",))]


# -- Zenoh configurations -------------------------------------------------------------------
def tls_block(pki: dict, name: str, listen: bool) -> dict:
    block = {"root_ca_certificate": pki["ca"]["cert"], "enable_mtls": True,
             "connect_certificate": pki[name]["cert"], "connect_private_key": pki[name]["key"],
             "verify_name_on_connect": False}
    if listen:
        block["listen_certificate"] = pki[name]["cert"]
        block["listen_private_key"] = pki[name]["key"]
    return block


def zenoh_config(pki: dict, name: str, *, router: bool, listen=(), connect=(),
                 access: dict | None = None, lease_ms: int | None = None) -> dict:
    """One process's Zenoh configuration: TLS with its own certificate; a router listens
    (and connects to the other routers) and applies ``access``."""
    conf = {"mode": "router" if router else "client",
            "scouting": {"multicast": {"enabled": False}},
            "transport": {"link": {"tls": tls_block(pki, name, listen=router)},
                          # (as every session of the tool: swarm.kernel.bus.make_config)
                          "shared_memory": {"enabled": False}}}
    if lease_ms is not None:
        conf["transport"]["link"]["tx"] = {"lease": lease_ms}
    if listen:
        conf["listen"] = {"endpoints": list(listen)}
    if connect:
        conf["connect"] = {"endpoints": list(connect)}
    if access is not None:
        conf["access_control"] = access
    return conf


@dataclass
class SecurePlan:
    """The certificates and Zenoh configurations of one secure run: made here
    (``directory``), each written as its process will read it (its paths under
    ``paths_of(name)``: here, or a host's copy)."""

    roles: BusRoles
    directory: Path
    addresses: dict[str, list[str]] = field(default_factory=dict)
    pki: dict = field(default_factory=dict)

    def make(self) -> "SecurePlan":
        self.pki = make_pki(self.directory, self.roles.names, self.addresses)
        return self

    def write_config(self, name: str, conf: dict, filename: str | None = None) -> Path:
        # (whole or absent: a process that finds the file reads all of it)
        return write_atomic(self.directory / (filename or f"{name}.json5"),
                            json.dumps(conf, indent=2))

    def files_of(self, names: list[str]) -> list[Path]:
        """What a host running ``names`` needs of the certificates: the CA and theirs."""
        return [self.directory / "ca.pem",
                *(self.directory / f"{n}.{ext}" for n in names for ext in ("pem", "key"))]


def write_configs(directory: Path, run_id: str, uav_ids: list[int], endpoint: str,
                  fusions=("fusion",), injector: bool = False) -> dict:
    """A local run: certificates plus one Zenoh JSON5 config per process; returns {name:
    config path} and "_pki"."""
    plan = SecurePlan(BusRoles(run_id, tuple(uav_ids), tuple(fusions), injector=injector),
                      directory).make()
    paths = {}
    for name in plan.roles.names:
        router = name == "router"
        conf = zenoh_config(plan.pki, name, router=router,
                            listen=[endpoint] if router else (),
                            connect=() if router else [endpoint],
                            access=acl(plan.roles) if router else None)
        paths[name] = str(plan.write_config(name, conf))
    paths["_pki"] = plan.pki
    return paths
