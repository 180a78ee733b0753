"""Helpers of the security tests: a throw-away PKI, Zenoh configurations and the shipped configs.

Certificates are made here with ``cryptography`` (ECDSA P-256, valid for one day): a CA, leaf
certificates signed by it with subjectAltName ``localhost`` / ``127.0.0.1`` and the usages
serverAuth + clientAuth, so one leaf can act as router or client.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import threading
from dataclasses import dataclass
from pathlib import Path

import zenoh
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
ZENOH_DIR = DEPLOY / "zenoh"

_KEY_USAGE_CA = x509.KeyUsage(
    digital_signature=True,
    content_commitment=False,
    key_encipherment=False,
    data_encipherment=False,
    key_agreement=False,
    key_cert_sign=True,
    crl_sign=True,
    encipher_only=False,
    decipher_only=False,
)


@dataclass(frozen=True)
class Authority:
    """A certificate authority on disk: ``cert`` is the PEM path handed to Zenoh."""

    key: ec.EllipticCurvePrivateKey
    certificate: x509.Certificate
    cert: Path


@dataclass(frozen=True)
class Identity:
    """A leaf certificate (``cert``) and its private key (``key``), PEM files."""

    common_name: str
    cert: Path
    key: Path


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _builder(subject: str, issuer: x509.Name, public_key: ec.EllipticCurvePublicKey):
    now = datetime.datetime.now(datetime.UTC)
    return (
        x509.CertificateBuilder()
        .subject_name(_name(subject))
        .issuer_name(issuer)
        .public_key(public_key)
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=1))
    )


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    path.write_bytes(
        key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )
    )
    path.chmod(0o600)


def make_authority(directory: Path, common_name: str) -> Authority:
    """A self-signed CA ``common_name``; writes ``<directory>/<common_name>-ca.pem``."""
    key = ec.generate_private_key(ec.SECP256R1())
    certificate = (
        _builder(common_name, _name(common_name), key.public_key())
        .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
        .add_extension(_KEY_USAGE_CA, critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    path = directory / f"{common_name}-ca.pem"
    path.write_bytes(certificate.public_bytes(serialization.Encoding.PEM))
    return Authority(key=key, certificate=certificate, cert=path)


def make_identity(directory: Path, stem: str, common_name: str, ca: Authority) -> Identity:
    """A leaf ``common_name`` signed by ``ca``, for localhost / 127.0.0.1; ``<stem>.pem/.key``."""
    key = ec.generate_private_key(ec.SECP256R1())
    names = [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
    usages = [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
    certificate = (
        _builder(common_name, ca.certificate.subject, key.public_key())
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.SubjectAlternativeName(names), critical=False)
        .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca.key.public_key()),
            critical=False,
        )
        .sign(ca.key, hashes.SHA256())
    )
    cert_path, key_path = directory / f"{stem}.pem", directory / f"{stem}.key"
    cert_path.write_bytes(certificate.public_bytes(serialization.Encoding.PEM))
    _write_key(key_path, key)
    return Identity(common_name=common_name, cert=cert_path, key=key_path)


def load_shipped(name: str, overrides: dict[str, object]) -> zenoh.Config:
    """``deploy/zenoh/<name>`` parsed by Zenoh itself, then each ``path -> value`` inserted.

    Only ports and file paths are meant to be overridden, so the test runs the shipped config.
    """
    config = zenoh.Config.from_file(str(ZENOH_DIR / name))
    for path, value in overrides.items():
        config.insert_json5(path, json.dumps(value))
    return config


def tls_overrides(root_ca: Path, identity: Identity | None, side: str) -> dict[str, object]:
    """Certificate paths for ``side`` 'listen' (router) or 'connect' (client); None: no cert."""
    overrides: dict[str, object] = {"transport/link/tls/root_ca_certificate": str(root_ca)}
    keys = (f"transport/link/tls/{side}_certificate", f"transport/link/tls/{side}_private_key")
    if identity is None:
        overrides.update({keys[0]: None, keys[1]: None, "transport/link/tls/enable_mtls": False})
    else:
        overrides.update({keys[0]: str(identity.cert), keys[1]: str(identity.key)})
    return overrides


def wait_matching(publisher: zenoh.Publisher, timeout: float = 5.0) -> bool:
    """True once ``publisher`` has a matching subscriber, False after ``timeout`` [s]."""
    matched = threading.Event()
    listener = publisher.declare_matching_listener(
        lambda status: matched.set() if status.matching else None
    )
    try:
        return publisher.matching_status.matching or matched.wait(timeout)
    finally:
        listener.undeclare()


def router_config(root_ca: Path, router: Identity, port: int) -> zenoh.Config:
    """The shipped TLS + ACL router on ``tls/127.0.0.1:<port>`` with the test certificates."""
    return load_shipped(
        "router-tls-acl.json5",
        {
            "listen/endpoints": [f"tls/127.0.0.1:{port}"],
            **tls_overrides(root_ca, router, "listen"),
        },
    )


def client_config(
    name: str, root_ca: Path, identity: Identity | None, port: int, *, give_up: bool = False
) -> zenoh.Config:
    """A shipped ``*-tls-client.json5`` pointed at ``tls/localhost:<port>`` with ``identity``.

    ``give_up``: one connection attempt instead of the file's 10 s of retries, for the tests
    that expect a refusal.
    """
    overrides = {
        "connect/endpoints": [f"tls/localhost:{port}"],
        **tls_overrides(root_ca, identity, "connect"),
    }
    if give_up:
        overrides["connect/timeout_ms"] = 0
    return load_shipped(name, overrides)


class Inbox:
    """Thread-safe record of received samples, with one event per payload text."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._events: dict[str, threading.Event] = {}
        self.samples: list[tuple[str, str]] = []

    def _event(self, payload: str) -> threading.Event:
        with self._lock:
            return self._events.setdefault(payload, threading.Event())

    def __call__(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_string()
        with self._lock:
            self.samples.append((str(sample.key_expr), payload))
        self._event(payload).set()

    def wait_for(self, payload: str, timeout: float = 5.0) -> bool:
        """True once a sample with this payload arrived, False after ``timeout`` [s]."""
        return self._event(payload).wait(timeout)

    def payloads(self) -> set[str]:
        """Every payload received so far."""
        with self._lock:
            return {payload for _, payload in self.samples}
