"""``--secure``: TLS on every link, a certificate per process, Zenoh access control.

For a local run the tool makes its own throw-away certificate authority (cryptography, EC
P-256) under ``<out>/certs/<run-id>/`` (never committed: logs/ is ignored by git). Every
process gets its own certificate whose common name is its role (``router``, ``fusion``,
``recorder``, ``launcher``, ``uav-<J>``). The router requires client certificates (mTLS) and
applies an access-control policy by common name, default deny: a UAV may publish only its own
RSS, events and liveliness token, and subscribe only to its own waypoints and the estimates;
a client without a certificate cannot even connect.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
from pathlib import Path

ROLES_FIXED = ("router", "fusion", "recorder", "launcher")
DEFAULT_PERMISSION = "deny"


def _key():
    from cryptography.hazmat.primitives.asymmetric import ec

    return ec.generate_private_key(ec.SECP256R1())


def _write_key(key, path: Path) -> None:
    from cryptography.hazmat.primitives import serialization

    path.write_bytes(key.private_bytes(serialization.Encoding.PEM,
                                       serialization.PrivateFormat.PKCS8,
                                       serialization.NoEncryption()))
    path.chmod(0o600)


def _write_cert(cert, path: Path) -> None:
    from cryptography.hazmat.primitives import serialization

    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def make_pki(directory: Path, names: list[str], days: int = 2) -> dict[str, dict[str, str]]:
    """A CA and one certificate per name; returns {name: {"cert": path, "key": path}} + "ca"."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    directory.mkdir(parents=True, exist_ok=True)
    now = datetime.datetime.now(datetime.timezone.utc)
    ca_key = _key()
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "swarm local CA")])
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name)
          .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
          .not_valid_before(now - datetime.timedelta(minutes=5))
          .not_valid_after(now + datetime.timedelta(days=days))
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .sign(ca_key, hashes.SHA256()))
    out = {"ca": {"cert": str(directory / "ca.pem")}}
    _write_cert(ca, directory / "ca.pem")
    san = x509.SubjectAlternativeName([x509.DNSName("localhost"), x509.DNSName("router"),
                                       x509.IPAddress(ipaddress.ip_address("127.0.0.1"))])
    for name in names:
        key = _key()
        cert = (x509.CertificateBuilder()
                .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
                .issuer_name(ca_name).public_key(key.public_key())
                .serial_number(x509.random_serial_number())
                .not_valid_before(now - datetime.timedelta(minutes=5))
                .not_valid_after(now + datetime.timedelta(days=days))
                .add_extension(san, critical=False)
                .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                      ExtendedKeyUsageOID.CLIENT_AUTH]),
                               critical=False)
                .sign(ca_key, hashes.SHA256()))
        _write_cert(cert, directory / f"{name}.pem")
        _write_key(key, directory / f"{name}.key")
        out[name] = {"cert": str(directory / f"{name}.pem"), "key": str(directory / f"{name}.key")}
    return out


def _rule(rid, messages, keys, flows=("ingress", "egress")):
    return {"id": rid, "permission": "allow", "flows": list(flows), "messages": list(messages),
            "key_exprs": list(keys)}


def acl(run_id: str, uav_ids: list[int]) -> dict:
    """The router's access_control block for one run (default deny)."""
    p = f"swarm/{run_id}"
    block = AclBlock(p)
    for j in uav_ids:
        block.grant(f"uav-{j}",
                    _sends([f"{p}/uav/{j}/rss", f"{p}/event"]),
                    *_receives([f"{p}/uav/{j}/waypoint", f"{p}/fusion/estimate"]),
                    _token(f"{p}/alive/uav/{j}"), *_serves(f"{p}/uav/{j}/history"),
                    *_asks(f"{p}/fusion/poses"))
    watch_alive = [_rule("", ["declare_liveliness_subscriber", "liveliness_query"],
                         [f"{p}/alive/**"], flows=("ingress",)),
                   _rule("", ["liveliness_token"], [f"{p}/alive/**"], flows=("egress",))]
    block.grant("fusion",
                _sends([f"{p}/uav/*/waypoint", f"{p}/fusion/estimate", f"{p}/event"]),
                *_receives([f"{p}/uav/*/rss"]), *watch_alive, _token(f"{p}/alive/fusion/*"),
                *_asks(f"{p}/uav/*/history"), *_serves(f"{p}/fusion/poses"))
    block.grant("recorder",
                *_receives([f"{p}/**"]), *watch_alive, _sends([f"{p}/truth", f"{p}/event"]),
                _token(f"{p}/alive/recorder/*"),
                *_asks(f"{p}/uav/*/history"),  # --backfill
                *_serves(f"{p}/recorder/status"), *_serves(f"{p}/recorder/sync"))
    block.grant("launcher",
                _sends([f"{p}/truth", f"{p}/event"]),
                *_receives([f"{p}/fusion/estimate"]), *watch_alive,
                *_asks(f"{p}/recorder/status"), *_asks(f"{p}/recorder/sync"))
    return {"enabled": True, "default_permission": DEFAULT_PERMISSION, "rules": block.rules,
            "subjects": block.subjects, "policies": block.policies}


class AclBlock:
    """Rules, subjects and policies of an access_control block, a subject at a time."""

    def __init__(self, prefix: str):
        self.prefix = prefix
        self.rules, self.subjects, self.policies = [], [], []

    def grant(self, subject: str, *rule_list) -> None:
        # Everyone may learn where subscribers and queryables are (declarations only, no
        # data): a publisher that is not told of a subscriber sends nothing to it.
        rule_list = rule_list + (_rule("", ["declare_subscriber", "declare_queryable"],
                                       [f"{self.prefix}/**"], flows=("egress",)),)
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


def tls_block(pki: dict, name: str, listen: bool) -> dict:
    block = {"root_ca_certificate": pki["ca"]["cert"], "enable_mtls": True,
             "connect_certificate": pki[name]["cert"], "connect_private_key": pki[name]["key"],
             "verify_name_on_connect": False}
    if listen:
        block["listen_certificate"] = pki[name]["cert"]
        block["listen_private_key"] = pki[name]["key"]
    return block


def write_configs(directory: Path, run_id: str, uav_ids: list[int], endpoint: str) -> dict:
    """Certificates plus one Zenoh JSON5 config per process; returns {name: config path}."""
    names = list(ROLES_FIXED) + [f"uav-{j}" for j in uav_ids]
    pki = make_pki(directory, names)
    paths = {}
    for name in names:
        is_router = name == "router"
        conf = {"mode": "router" if is_router else "client",
                "scouting": {"multicast": {"enabled": False}},
                "transport": {"link": {"tls": tls_block(pki, name, listen=is_router)}}}
        if is_router:
            conf["listen"] = {"endpoints": [endpoint]}
            conf["access_control"] = acl(run_id, uav_ids)
        else:
            conf["connect"] = {"endpoints": [endpoint]}
        path = directory / f"{name}.json5"
        path.write_text(json.dumps(conf, indent=2))
        paths[name] = str(path)
    paths["_pki"] = pki
    return paths
