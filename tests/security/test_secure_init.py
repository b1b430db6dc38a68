"""``footstep secure init``: CA, per-identity keys and certificates, one Zenoh config per identity."""
from __future__ import annotations

import ipaddress
import stat
import subprocess
import sys

import pytest
import zenoh
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec

from common.security import certs
from tests.procs import ROOT

NAMES = ("router", "params", "terrain", "planner", "step_control", "operator", "viewer", "robot")


def secure(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "common.apps.cli", "secure", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)


@pytest.fixture(scope="module")
def initialised(tmp_path_factory):
    d = tmp_path_factory.mktemp("certs") / "fs"
    out = secure("init", str(d), "--hosts", "router.lan", "10.0.0.5", "--days", "30")
    assert out.returncode == 0, out.stderr
    return d, out.stdout


def test_writes_a_ca_and_a_key_and_certificate_per_identity_with_private_keys_0600(initialised):
    d, _ = initialised
    assert stat.S_IMODE(d.stat().st_mode) == 0o700
    for name in ("ca", *NAMES):
        assert stat.S_IMODE((d / f"{name}-key.pem").stat().st_mode) == 0o600, name
        assert (d / f"{name}.pem").exists()
    ca = x509.load_pem_x509_certificate((d / "ca.pem").read_bytes())
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca is True
    for name in NAMES:
        cert = x509.load_pem_x509_certificate((d / f"{name}.pem").read_bytes())
        assert certs.common_name(d / f"{name}.pem") == name
        assert cert.issuer == ca.subject
        ca.public_key().verify(cert.signature, cert.tbs_certificate_bytes, ec.ECDSA(cert.signature_hash_algorithm))
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert set(san.get_values_for_type(x509.DNSName)) == {"localhost", "router.lan"}
        assert set(san.get_values_for_type(x509.IPAddress)) == {ipaddress.ip_address("127.0.0.1"),
                                                                ipaddress.ip_address("10.0.0.5")}
        days = (cert.not_valid_after_utc - cert.not_valid_before_utc).total_seconds() / 86400
        assert 30 <= days <= 30.01


def test_states_the_lifetimes(initialised):
    _, out = initialised
    assert "valid until" in out and "lifetime 30 days" in out
    for name in NAMES:
        assert f"CN={name}, valid until" in out


def test_one_zenoh_config_per_identity_that_zenoh_loads(initialised):
    d, _ = initialised
    for name in NAMES:
        text = (d / f"{name}.json5").read_text()
        cfg = zenoh.Config.from_file(str(d / f"{name}.json5"))
        assert str(d.resolve() / f"{name}-key.pem") in text
        assert cfg.get_json("scouting/multicast/enabled") == "false"
        assert cfg.get_json("transport/link/protocols") == '["tls"]'
    assert '"default_permission": "deny"' in (d / "router.json5").read_text()
    assert zenoh.Config.from_file(str(d / "router.json5")).get_json("transport/link/tls/enable_mtls") == "true"


def test_refuses_to_overwrite_without_force_and_rotation_keeps_the_ca(initialised):
    d, _ = initialised
    before = (d / "operator.pem").read_bytes()
    out = secure("init", str(d))
    assert out.returncode == 2 and "--force" in out.stderr
    assert (d / "operator.pem").read_bytes() == before
    ca = (d / "ca.pem").read_bytes()
    out = secure("init", str(d), "--rotate", "--hosts", "router.lan", "10.0.0.5", "--days", "30")
    assert out.returncode == 0, out.stderr
    assert (d / "ca.pem").read_bytes() == ca and (d / "operator.pem").read_bytes() != before


def test_refuses_a_bad_host_name_and_a_plain_endpoint(tmp_path):
    out = secure("init", str(tmp_path / "a"), "--hosts", "bad host!")
    assert out.returncode == 2 and "not a host name" in out.stderr
    out = secure("init", str(tmp_path / "b"), "--listen", "tcp/0.0.0.0:7447")
    assert out.returncode == 2 and "TLS only" in out.stderr
    assert not (tmp_path / "b" / "ca-key.pem").exists()
