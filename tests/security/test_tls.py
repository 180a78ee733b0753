"""Mutual TLS of the shipped router: who may open a session (real Zenoh sessions on 127.0.0.1).

The router runs deploy/zenoh/router-tls-acl.json5 and the clients deploy/zenoh/*-tls-client.json5,
with only the port and the certificate paths replaced by the ones made in the test.
"""

from __future__ import annotations

import socket
import ssl
from collections.abc import Iterator

import pytest
import zenoh
from security_helpers import Inbox, client_config, router_config, wait_matching

from tests.helpers.net import free_port

pytestmark = [pytest.mark.zenoh, pytest.mark.timeout(60)]

SERVICE = "service-tls-client.json5"
BASE = "base-tls-client.json5"


@pytest.fixture
def router(pki) -> Iterator[tuple[zenoh.Session, int]]:
    """The shipped TLS router on a free loopback port: (session, port)."""
    port = free_port()
    with zenoh.open(router_config(pki.ca.cert, pki.router, port)) as session:
        yield session, port


def _link_identities(session: zenoh.Session) -> set[str | None]:
    return {link.auth_identifier for link in session.info.links()}


def test_clients_with_our_certificates_connect_and_exchange_a_put(pki, router) -> None:
    """Service and base, each with its certificate from our CA, meet through the router."""
    router_session, port = router
    inbox = Inbox()
    with (
        zenoh.open(client_config(SERVICE, pki.ca.cert, pki.service, port)) as service,
        zenoh.open(client_config(BASE, pki.ca.cert, pki.base, port)) as base,
    ):
        subscriber = base.declare_subscriber("robot/cmd_vel", inbox)
        publisher = service.declare_publisher("robot/cmd_vel")
        assert wait_matching(publisher), "the base's subscription never reached the service"
        publisher.put("twist-1")
        assert inbox.wait_for("twist-1"), "a put from the service never reached the base"
        assert inbox.samples == [("robot/cmd_vel", "twist-1")]
        # The router authenticated both clients by the common names of their certificates.
        assert _link_identities(router_session) == {"aural-servo", "aural-servo-base"}
        subscriber.undeclare()


@pytest.mark.parametrize(
    ("identity", "trusted_ca"),
    [("none", "ours"), ("rogue_service", "ours")],
    ids=["without-certificate", "certificate-from-another-ca"],
)
def test_router_refuses_a_client_it_cannot_authenticate(pki, router, identity, trusted_ca) -> None:
    """No client certificate, or one signed by another CA (same CN): no session at all."""
    router_session, port = router
    cert = None if identity == "none" else getattr(pki, identity)
    ca = pki.ca.cert if trusted_ca == "ours" else pki.rogue_ca.cert
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(client_config(SERVICE, ca, cert, port, give_up=True)).close()
    assert list(router_session.info.transports()) == []


def test_control_without_mtls_the_certificateless_client_gets_in(pki) -> None:
    """Control for the test above: the same client does connect once the router stops demanding
    certificates (enable_mtls false), so the refusal there is mutual TLS at work."""
    port = free_port()
    config = router_config(pki.ca.cert, pki.router, port)
    config.insert_json5("transport/link/tls/enable_mtls", "false")
    with (
        zenoh.open(config) as router_session,
        zenoh.open(client_config(SERVICE, pki.ca.cert, None, port)),
    ):
        assert _link_identities(router_session) == {None}


def test_client_refuses_a_router_signed_by_another_ca(pki, router) -> None:
    """A client that trusts only the rogue CA does not accept our router (server authentication)."""
    router_session, port = router
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(
            client_config(SERVICE, pki.rogue_ca.cert, pki.rogue_service, port, give_up=True)
        ).close()
    assert list(router_session.info.transports()) == []


def _handshake(pki, port: int, with_certificate: bool) -> ssl.SSLSocket:
    context = ssl.create_default_context(ssl.Purpose.SERVER_AUTH, cafile=str(pki.ca.cert))
    if with_certificate:
        context.load_cert_chain(str(pki.service.cert), str(pki.service.key))
    raw = socket.create_connection(("127.0.0.1", port), timeout=5.0)
    return context.wrap_socket(raw, server_hostname="localhost")


def test_router_demands_a_client_certificate_at_the_tls_layer(pki, router) -> None:
    """Plain Python TLS: with our certificate the handshake passes and names the router; without
    one the router answers with the TLS 1.3 alert certificate_required (116)."""
    _, port = router
    with _handshake(pki, port, with_certificate=True) as good:
        subject = dict(item[0] for item in good.getpeercert()["subject"])
        assert subject["commonName"] == "aural-servo-router"
    with (
        _handshake(pki, port, with_certificate=False) as bad,
        pytest.raises(ssl.SSLError, match="CERTIFICATE_REQUIRED"),
    ):
        # TLS 1.3 finishes the client's side of the handshake first; the refusal is the next read.
        bad.recv(1)
