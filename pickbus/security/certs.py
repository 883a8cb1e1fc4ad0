"""Certificates for mutual TLS: one CA and, per service, a key and a certificate whose common name
is the service name (the ACL's ``cert_common_names`` subject), plus a random password per service
for Zenoh's user/password authentication.

Layout written by :func:`write_secrets` (``pickbus certs --out DIR``; the files are secrets: mode 0600,
never in the repository):

- ``DIR/ca.pem`` (the CA certificate, public), ``DIR/ca-key.pem`` (the CA's key: keep it offline)
- ``DIR/<service>/cert.pem``, ``DIR/<service>/key.pem``, ``DIR/<service>/password``
- ``DIR/router/users.txt``: the router's user/password dictionary (``user:password`` lines)

Keys are ECDSA P-256, certificates valid ``days`` (default 365) with ``127.0.0.1``, ``::1`` and
``localhost`` as subject alternative names (the router listens on loopback).
"""

from __future__ import annotations

import datetime
import ipaddress
import os
import secrets
from pathlib import Path
from typing import Iterable, NamedTuple

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from pickbus.errors import ConfigError

__all__ = ["CA", "make_ca", "issue", "write_secrets", "load_ca", "NAME_OK"]

#: Characters allowed in a service (identity) name: it becomes a file name and a certificate CN.
NAME_OK = frozenset("abcdefghijklmnopqrstuvwxyz0123456789-_")


class CA(NamedTuple):
    """A certificate authority: its key and self-signed certificate."""

    key: ec.EllipticCurvePrivateKey
    cert: x509.Certificate


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "pickbus"),
                      x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def make_ca(common_name: str = "pickbus-ca", days: int = 3650) -> CA:
    """A new self-signed CA (ECDSA P-256)."""
    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.timezone.utc)
    cert = (x509.CertificateBuilder().subject_name(_name(common_name)).issuer_name(_name(common_name))
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                         content_commitment=False, key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
            .sign(key, hashes.SHA256()))
    return CA(key, cert)


def issue(ca: CA, common_name: str, days: int = 365) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    """A key and a certificate for ``common_name`` signed by ``ca``, usable as TLS server and client."""
    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.timezone.utc)
    san = x509.SubjectAlternativeName([x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1")),
                                       x509.IPAddress(ipaddress.ip_address("::1"))])
    cert = (x509.CertificateBuilder().subject_name(_name(common_name)).issuer_name(ca.cert.subject)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(san, critical=False)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .sign(ca.key, hashes.SHA256()))
    return key, cert


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    # PKCS#8: what rustls (Zenoh's TLS) reads
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _cert_pem(cert: x509.Certificate) -> bytes:
    return cert.public_bytes(serialization.Encoding.PEM)


def _write(path: Path, data: bytes, mode: int = 0o600) -> None:
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(path, mode)


def load_ca(out: Path) -> CA | None:
    """The CA already in ``out`` (``ca.pem`` + ``ca-key.pem``), or None."""
    cp, kp = out / "ca.pem", out / "ca-key.pem"
    if not (cp.exists() and kp.exists()):
        return None
    key = serialization.load_pem_private_key(kp.read_bytes(), password=None)
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise ConfigError(f"{kp}: not an EC private key")
    return CA(key, x509.load_pem_x509_certificate(cp.read_bytes()))


def write_secrets(out: Path, services: Iterable[str], days: int = 365, ca: CA | None = None) -> list[str]:
    """Write (or complete) a secrets folder for ``services``: the CA (reused when ``out`` has one),
    per service a key, a certificate (CN = the service name) and a random password, and the router's
    user dictionary with every password of the folder. Returns the services written."""
    names = [s.strip() for s in services if s.strip()]
    for n in names:
        if not n or set(n) - NAME_OK:
            raise ConfigError(f"service name {n!r}: only lower-case letters, digits, - and _")
    out.mkdir(parents=True, exist_ok=True, mode=0o700)
    ca = ca or load_ca(out) or make_ca()
    if not (out / "ca.pem").exists():
        _write(out / "ca.pem", _cert_pem(ca.cert), 0o644)
        _write(out / "ca-key.pem", _key_pem(ca.key))
    for n in names:
        key, cert = issue(ca, n, days)
        _write(out / n / "key.pem", _key_pem(key))
        _write(out / n / "cert.pem", _cert_pem(cert), 0o644)
        if not (out / n / "password").exists():
            _write(out / n / "password", secrets.token_urlsafe(24).encode())
    users = []
    for d in sorted(p for p in out.iterdir() if (p / "password").is_file()):
        users.append(f"{d.name}:{(d / 'password').read_text().strip()}")
    _write(out / "router" / "users.txt", ("\n".join(users) + "\n").encode())
    return names
