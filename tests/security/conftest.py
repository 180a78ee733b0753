"""Fixtures of the security tests: one throw-away PKI per test session."""

from __future__ import annotations

from dataclasses import dataclass

import pytest
from security_helpers import Authority, Identity, make_authority, make_identity


@dataclass(frozen=True)
class Pki:
    """Our CA with the router's and each role's certificate, and a rogue CA with a look-alike.

    Common names are the ones the shipped ACL (deploy/zenoh/router-tls-acl.json5) knows.
    """

    ca: Authority
    router: Identity
    service: Identity
    base: Identity
    speaker: Identity
    observer: Identity
    stranger: Identity  # signed by our CA, but a common name the ACL does not know
    rogue_ca: Authority
    rogue_service: Identity  # CN "aural-servo", signed by the rogue CA


@pytest.fixture(scope="session")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Pki:
    """Certificates for localhost / 127.0.0.1, written to a temporary directory."""
    directory = tmp_path_factory.mktemp("pki")
    ca = make_authority(directory, "aural-servo-test")
    rogue = make_authority(directory, "rogue")
    return Pki(
        ca=ca,
        router=make_identity(directory, "router", "aural-servo-router", ca),
        service=make_identity(directory, "service", "aural-servo", ca),
        base=make_identity(directory, "base", "aural-servo-base", ca),
        speaker=make_identity(directory, "speaker", "aural-servo-speaker", ca),
        observer=make_identity(directory, "observer", "aural-servo-observer", ca),
        stranger=make_identity(directory, "stranger", "someone-else", ca),
        rogue_ca=rogue,
        rogue_service=make_identity(directory, "rogue-service", "aural-servo", rogue),
    )
