"""A private CA and one key + certificate per identity, made with ``cryptography`` (no openssl subprocesses).

The certificate's common name is the identity's name: the router's ``access_control`` matches its subjects
by ``cert_common_names``, so the CN is what decides what a connection may do. Keys are ECDSA P-256, written
0600; certificates carry serverAuth and clientAuth so the same files serve a listener and a connector.
"""
from __future__ import annotations

import datetime as dt
import ipaddress
import os
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

SERVICES = ("params", "terrain", "planner", "step_control")
#: services that run beside the four on request (``footstep up --ros2``)
GATEWAYS = ("ros2",)
#: ``rosnode``: the ROS 2 nodes (rmw_zenoh) that talk to the gateway: RViz, a sensor driver, Nav2's clients
CLIENTS = ("operator", "viewer", "robot", "rosnode")
IDENTITIES = ("router", *SERVICES, *GATEWAYS, *CLIENTS)
DEFAULT_HOSTS = ("localhost", "127.0.0.1")
CA_DAYS = 3650
DEFAULT_DAYS = 365


class CertError(Exception):
    """The certificate directory cannot be written as asked (it exists, a host name is invalid...)."""


@dataclass(frozen=True)
class Issued:
    """One file set written by ``init``: what it is, where, and until when it is valid."""

    name: str
    cert: Path
    key: Path
    not_after: dt.datetime


def ca_paths(directory: Path) -> tuple[Path, Path]:
    """(certificate, key) of the CA inside ``directory``."""
    return directory / "ca.pem", directory / "ca-key.pem"


def identity_paths(directory: Path, name: str) -> tuple[Path, Path]:
    """(certificate, key) of identity ``name`` inside ``directory``."""
    return directory / f"{name}.pem", directory / f"{name}-key.pem"


def _san(host: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        pass
    label_ok = all(part and len(part) <= 63 and part.replace("-", "").isalnum() for part in host.split("."))
    if not host or len(host) > 253 or not label_ok:
        raise CertError(f"not a host name or IP address: {host[:80]!r}")
    return x509.DNSName(host)


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    data = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(tmp, 0o600)
    os.replace(tmp, path)


def _write_cert(path: Path, cert: x509.Certificate) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC).replace(microsecond=0)


def make_ca(common_name: str = "footstep CA", days: int = CA_DAYS) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    """A self-signed CA that may sign end-entity certificates only (path length 0)."""
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])
    now = _now()
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5)).not_valid_after(now + dt.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                         content_commitment=False, key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .sign(key, hashes.SHA256()))
    return cert, key


def make_leaf(name: str, hosts: list[str], ca_cert: x509.Certificate, ca_key: ec.EllipticCurvePrivateKey,
              days: int = DEFAULT_DAYS) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    """A certificate with CN ``name``, SANs ``hosts``, usable for TLS server and client authentication."""
    key = ec.generate_private_key(ec.SECP256R1())
    now = _now()
    not_after = min(now + dt.timedelta(days=days), ca_cert.not_valid_after_utc)
    cert = (x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
            .issuer_name(ca_cert.subject).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5)).not_valid_after(not_after)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=False, crl_sign=False,
                                         content_commitment=False, key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .add_extension(x509.SubjectAlternativeName([_san(h) for h in hosts]), critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
            .sign(ca_key, hashes.SHA256()))
    return cert, key


def load_ca(directory: Path) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    """The CA written earlier into ``directory`` (to issue or rotate identity certificates)."""
    cert_path, key_path = ca_paths(directory)
    cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
    key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise CertError(f"{key_path} is not an EC key")
    return cert, key


def existing_files(directory: Path, names: tuple[str, ...] = IDENTITIES) -> list[Path]:
    """The files ``init`` would overwrite."""
    paths = [*ca_paths(directory)] + [p for n in names for p in identity_paths(directory, n)]
    return [p for p in paths if p.exists()]


def init(directory: Path, hosts: list[str] | None = None, *, days: int = DEFAULT_DAYS, force: bool = False,
         names: tuple[str, ...] = IDENTITIES, reuse_ca: bool = False) -> list[Issued]:
    """Write the CA and one certificate per identity into ``directory``; refuse to overwrite unless ``force``.

    With ``reuse_ca`` the CA already in ``directory`` signs the new certificates (rotation without
    redistributing ``ca.pem``); otherwise a new CA is made.
    """
    if days < 1:
        raise CertError("--days must be at least 1")
    all_hosts = list(dict.fromkeys([*DEFAULT_HOSTS, *(hosts or [])]))
    for host in all_hosts:  # refuse a bad name before anything is written
        _san(host)
    directory.mkdir(parents=True, exist_ok=True)
    os.chmod(directory, 0o700)
    ca_cert_path, ca_key_path = ca_paths(directory)
    existing = [p for p in existing_files(directory, names) if not (reuse_ca and p in (ca_cert_path, ca_key_path))]
    if existing and not force:
        raise CertError(f"{directory} already holds {', '.join(p.name for p in existing[:4])}"
                        f"{' ...' if len(existing) > 4 else ''}; pass --force to replace them")
    issued: list[Issued] = []
    if reuse_ca:
        ca_cert, ca_key = load_ca(directory)
    else:
        ca_cert, ca_key = make_ca(days=max(CA_DAYS, days))
        _write_key(ca_key_path, ca_key)
        _write_cert(ca_cert_path, ca_cert)
    issued.append(Issued("ca", ca_cert_path, ca_key_path, ca_cert.not_valid_after_utc))
    for name in names:
        cert, key = make_leaf(name, all_hosts, ca_cert, ca_key, days)
        cert_path, key_path = identity_paths(directory, name)
        _write_key(key_path, key)
        _write_cert(cert_path, cert)
        issued.append(Issued(name, cert_path, key_path, cert.not_valid_after_utc))
    return issued


def common_name(cert_path: Path) -> str:
    """The CN of the certificate at ``cert_path``."""
    cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
    return str(cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value)
