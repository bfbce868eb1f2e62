"""TLS on the fleet link, with a throw-away CA made here (cryptography's x509): the gateway
serves https with --tls-cert/--tls-key, an agent trusting that CA (--ca) installs and uploads,
an agent trusting another CA is refused at the handshake, and plain http goes only to
loopback unless --insecure-http says otherwise."""

from __future__ import annotations

import ipaddress
from datetime import datetime, timedelta, timezone

import httpx
import pytest
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from fleet_support import T0, Clock, fix_lines, pack, public_pem
from hardware.agent import Agent, AgentConfig, check_gateway_url, load_config, log_path
from hardware.gateway.admin import add_identity
from hardware.gateway.app import create_app
from hardware.gateway.client import GatewayClient
from hardware.gateway.schemas import FileIn, PolicySetIn
from hardware.gateway.server import BackgroundServer, tls_options


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def make_ca(cn: str):
    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.now(timezone.utc)
    cert = (x509.CertificateBuilder().subject_name(_name(cn)).issuer_name(_name(cn)).public_key(key.public_key())
            .serial_number(x509.random_serial_number()).not_valid_before(now - timedelta(hours=1))
            .not_valid_after(now + timedelta(days=1))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                         content_commitment=False, key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
            .sign(key, hashes.SHA256()))
    return key, cert


def server_cert(ca_key, ca_cert, host="127.0.0.1"):
    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.now(timezone.utc)
    cert = (x509.CertificateBuilder().subject_name(_name("gateway")).issuer_name(ca_cert.subject)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - timedelta(hours=1)).not_valid_after(now + timedelta(days=1))
            .add_extension(x509.SubjectAlternativeName([x509.IPAddress(ipaddress.ip_address(host))]), critical=False)
            .add_extension(x509.ExtendedKeyUsage([x509.oid.ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
            .sign(ca_key, hashes.SHA256()))
    return key, cert


def pem(cert) -> bytes:
    return cert.public_bytes(serialization.Encoding.PEM)


@pytest.fixture(scope="module")
def tls_gw(tmp_path_factory):
    d = tmp_path_factory.mktemp("tls")
    ca_key, ca = make_ca("driftnav test CA")
    key, cert = server_cert(ca_key, ca)
    (d / "ca.pem").write_bytes(pem(ca))
    (d / "gw.pem").write_bytes(pem(cert) + pem(ca))
    (d / "gw.key").write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                                 serialization.NoEncryption()))
    _, other = make_ca("someone else's CA")
    (d / "other-ca.pem").write_bytes(pem(other))
    db = f"sqlite:///{d / 'gw.db'}"
    clock = Clock()
    op, tok = add_identity(db, "ops", role="operator"), add_identity(db, "fsn-t1")
    server = BackgroundServer(create_app(db, clock=clock), tls_cert=d / "gw.pem", tls_key=d / "gw.key").start()
    yield {"dir": d, "url": server.url, "op": op, "token": tok, "clock": clock}
    server.stop()


def test_agent_with_the_ca_installs_and_uploads_over_https(tls_gw, tmp_path):
    d, url = tls_gw["dir"], tls_gw["url"]
    assert url.startswith("https://127.0.0.1:")
    data = pack("west", "p0", version=9)
    with GatewayClient(url, tls_gw["op"], verify=str(d / "ca.pem")) as c:
        blob = c.put_blob(data)
        f = FileIn(variant="west", phase="p0", sha256=blob.sha256, size=blob.size, policy_id="pid-t", policy_version=9,
                   valid_from=T0 - timedelta(hours=3), valid_to=T0 + timedelta(hours=3), expires=T0 + timedelta(days=7))
        c.publish(PolicySetIn(name="tls", valid_from=T0 - timedelta(hours=6), valid_to=T0 + timedelta(hours=6),
                              default_variant="west", files=[f]))
    cfg = AgentConfig(gateway=url, drifter="fsn-t1", token=tls_gw["token"], state_dir=tmp_path, durable=False,
                      trusted_keys=[public_pem()], region_id="walnut_grove", ca=d / "ca.pem")
    a = Agent(cfg, clock=tls_gw["clock"])
    log_path(a.cfg.log_dir, "1" * 32, T0).write_text("".join(x + "\n" for x in fix_lines("fsn-t1", "1" * 32, 5)))
    sync, up = a.run_once()
    assert sync.status == "installed" and (up.chunks, up.accepted, up.pending) == (1, 5, 0)
    a.close()


def test_wrong_ca_is_refused_at_the_handshake(tls_gw, tmp_path):
    d = tls_gw["dir"]
    cfg = AgentConfig(gateway=tls_gw["url"], drifter="fsn-t1", token=tls_gw["token"], state_dir=tmp_path,
                      durable=False, trusted_keys=[public_pem()], region_id="walnut_grove", ca=d / "other-ca.pem")
    a = Agent(cfg, clock=tls_gw["clock"])
    with pytest.raises(httpx.ConnectError, match="CERTIFICATE_VERIFY_FAILED"):
        a.sync_policies()
    a.close()
    with pytest.raises(httpx.ConnectError, match="CERTIFICATE_VERIFY_FAILED"):  # the system CAs do not know it
        httpx.get(tls_gw["url"] + "/healthz")


def test_plain_http_only_to_loopback_or_when_asked(tmp_path):
    for ok in ("http://127.0.0.1:8080", "http://localhost:1", "http://[::1]:8080", "https://gw.example:8443"):
        check_gateway_url(ok)
    with pytest.raises(ValueError, match="--insecure-http"):
        check_gateway_url("http://gw.example:8080")
    with pytest.raises(ValueError, match="https://"):
        check_gateway_url("ftp://gw.example")
    check_gateway_url("http://10.0.0.5:8080", insecure_http=True)
    (tmp_path / "token").write_text("fsn-t2.secret\n")
    with pytest.raises(ValueError, match="plain http"):
        load_config("http://10.0.0.5:8080", "fsn-t2", tmp_path / "token", tmp_path / "s", pubkeys=[],
                    region_id="walnut_grove")
    assert not (tmp_path / "s" / "enrolment.json").exists()  # refused before anything was written
    with pytest.raises(ValueError, match="--tls-key"):
        tls_options(tmp_path / "token", None)
    with pytest.raises(ValueError, match="no such file"):
        tls_options(tmp_path / "nope.pem", tmp_path / "token")
