"""deploy/tls/make-certs.sh (openssl) makes certificates that the shipped configs accept."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
import zenoh
from security_helpers import DEPLOY, Identity, Inbox, client_config, router_config, wait_matching

from tests.helpers.net import free_port

pytestmark = [pytest.mark.zenoh, pytest.mark.timeout(60)]


def _identity(directory: Path, role: str, common_name: str) -> Identity:
    return Identity(common_name, directory / f"{role}.pem", directory / f"{role}.key")


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")
def test_certificates_from_the_script_pass_mutual_tls_and_the_acl(tmp_path: Path) -> None:
    """Router, service and base certificates made by the script: the service's put reaches the
    base through the TLS router, which knows both by the common names the ACL expects."""
    out = tmp_path / "tls"
    subprocess.run(
        ["sh", str(DEPLOY / "tls" / "make-certs.sh"), str(out), "localhost", "127.0.0.1"],
        check=True,
        capture_output=True,
        timeout=30,
    )
    assert (out / "ca.key").stat().st_mode & 0o077 == 0, "the CA key must be private"
    port = free_port()
    ca = out / "ca.pem"
    router = router_config(ca, _identity(out, "router", "aural-servo-router"), port)
    service = _identity(out, "service", "aural-servo")
    base = _identity(out, "base", "aural-servo-base")
    inbox = Inbox()
    with (
        zenoh.open(router) as router_session,
        zenoh.open(client_config("service-tls-client.json5", ca, service, port)) as svc,
        zenoh.open(client_config("base-tls-client.json5", ca, base, port)) as bs,
    ):
        subscriber = bs.declare_subscriber("robot/cmd_vel", inbox)
        publisher = svc.declare_publisher("robot/cmd_vel")
        assert wait_matching(publisher)
        publisher.put("twist")
        assert inbox.wait_for("twist")
        identities = {link.auth_identifier for link in router_session.info.links()}
        assert identities == {"aural-servo", "aural-servo-base"}
        subscriber.undeclare()
