"""The access-control list of the shipped router: who may publish what (real Zenoh on 127.0.0.1).

Five clients with certificates from our CA connect to deploy/zenoh/router-tls-acl.json5: the
service, the base, a speaker node, an observer and a stranger (a CN the ACL does not know). Each
puts on every key of a table; a subscriber inside the router process records what the router let
in.

Denied puts are shown absent by ordering where the sender has an allowed key: on one link, at one
priority, Zenoh delivers in order, so once a later allowed put from the same client has arrived an
earlier denied one can no longer come. Senders with no allowed key at all (speaker, observer,
stranger) get a grace of ``GRACE`` seconds after a put of the service has arrived: loopback
delivery takes ~0.1 ms here (NOTES.md).
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
import zenoh
from security_helpers import Inbox, client_config, router_config, wait_matching

from tests.helpers.net import free_port

pytestmark = [pytest.mark.zenoh, pytest.mark.timeout(60)]

GRACE = 0.3  # [s]

CMD_VEL, STATUS, ODOM, POSE, BASE_STATE, SCHEDULE = (
    "robot/cmd_vel",
    "robot/status",
    "robot/odom",
    "robot/pose",
    "robot/base/state",
    "robot/identification/schedule",
)
OUTSIDE = ("robot/other", "robot/cmd_vel/extra", "robot", "elsewhere/cmd_vel")
ALLOWED = {
    "service": {CMD_VEL, STATUS, SCHEDULE},
    "base": {ODOM, POSE, BASE_STATE},
    "speaker": set(),
    "observer": set(),
    "stranger": set(),
}
KEYS = (CMD_VEL, STATUS, ODOM, POSE, BASE_STATE, SCHEDULE, *OUTSIDE)
CLIENT_FILE = {"service": "service-tls-client.json5", "base": "base-tls-client.json5"}


@pytest.fixture
def network(pki) -> Iterator[tuple[Inbox, dict[str, zenoh.Session]]]:
    """The router with a subscriber on ``**`` in its own session, and the five clients."""
    port = free_port()
    at_router = Inbox()
    with zenoh.open(router_config(pki.ca.cert, pki.router, port)) as router:
        subscriber = router.declare_subscriber("**", at_router)
        sessions: dict[str, zenoh.Session] = {}
        try:
            for role in ALLOWED:
                name = CLIENT_FILE.get(role, CLIENT_FILE["service"])
                identity = getattr(pki, role)
                sessions[role] = zenoh.open(client_config(name, pki.ca.cert, identity, port))
            yield at_router, sessions
        finally:
            for session in sessions.values():
                session.close()
            subscriber.undeclare()


def _put_all(session: zenoh.Session, role: str) -> None:
    for key in KEYS:
        session.put(key, f"{role}|{key}")


def test_router_lets_in_only_each_roles_own_keys(network) -> None:
    """The matrix role x key: exactly the ALLOWED puts reach the router, nothing else."""
    at_router, sessions = network
    for role in ("speaker", "observer", "stranger"):
        _put_all(sessions[role], role)
    for role in ("service", "base"):
        _put_all(sessions[role], role)
        last_allowed = f"{role}|{sorted(ALLOWED[role])[-1]}"
        sentinel = f"{role}|end"
        sessions[role].put(sorted(ALLOWED[role])[0], sentinel)
        assert at_router.wait_for(last_allowed), f"allowed put {last_allowed} never arrived"
        assert at_router.wait_for(sentinel), f"{sentinel} never arrived"
    # Observer and stranger have no key to flush their link with: the grace bounds the wait.
    assert not at_router.wait_for("stranger|robot/cmd_vel", GRACE)
    assert not at_router.wait_for("speaker|robot/identification/schedule", GRACE)
    expected = {f"{role}|{key}" for role, keys in ALLOWED.items() for key in keys}
    expected |= {"service|end", "base|end"}
    assert at_router.payloads() == expected


def test_base_receives_commands_of_the_service_and_not_of_a_stranger(network) -> None:
    """End to end: the base's twist subscription gets the service's put, never the stranger's."""
    _, sessions = network
    inbox = Inbox()
    subscriber = sessions["base"].declare_subscriber(CMD_VEL, inbox)
    publisher = sessions["service"].declare_publisher(CMD_VEL)
    assert wait_matching(publisher), "the base's subscription never reached the service"
    sessions["stranger"].put(CMD_VEL, "stranger-twist")
    sessions["observer"].put(CMD_VEL, "observer-twist")
    publisher.put("service-twist")
    assert inbox.wait_for("service-twist")
    assert not inbox.wait_for("stranger-twist", GRACE)
    assert inbox.payloads() == {"service-twist"}
    subscriber.undeclare()


def test_liveliness_tokens_follow_the_roles(network) -> None:
    """The service's token reaches a watcher; a token from the stranger on the same key does not.

    The ACL matches liveliness by the token's own key (robot/alive/...), as zenoh 1.10 does.
    """
    _, sessions = network
    seen = Inbox()
    token_watch = (
        sessions["observer"]
        .liveliness()
        .declare_subscriber("robot/alive/**", lambda sample: seen(_Token(sample)), history=True)
    )  # history: tokens that reached the router before this subscription count too
    stranger_token = sessions["stranger"].liveliness().declare_token("robot/alive/adapter/fake")
    service_token = sessions["service"].liveliness().declare_token("robot/alive/service")
    assert seen.wait_for("robot/alive/service"), "the service's liveliness token never arrived"
    assert not seen.wait_for("robot/alive/adapter/fake", GRACE)
    base_token = sessions["base"].liveliness().declare_token("robot/alive/adapter/sim")
    assert seen.wait_for("robot/alive/adapter/sim"), "the base's liveliness token never arrived"
    for token in (stranger_token, service_token, base_token):
        token.undeclare()
    token_watch.undeclare()


def test_a_speaker_announces_itself_and_asks_the_service_for_its_schedule(network) -> None:
    """The speaker node's token reaches a watcher; its query reaches the service's queryable
    and the answer comes back; a stranger's query gets no answer."""
    _, sessions = network
    seen = Inbox()
    token_watch = (
        sessions["observer"]
        .liveliness()
        .declare_subscriber("robot/alive/**", lambda sample: seen(_Token(sample)), history=True)
    )
    token = sessions["speaker"].liveliness().declare_token("robot/alive/speaker/1")
    assert seen.wait_for("robot/alive/speaker/1"), "the speaker's liveliness token never arrived"
    queryable = sessions["service"].declare_queryable(
        SCHEDULE, lambda query: query.reply(SCHEDULE, "the-schedule"))
    answers = []
    deadline = time.monotonic() + 5.0
    while not answers and time.monotonic() < deadline:  # until the queryable is known
        answers = [r.ok.payload.to_string() for r in sessions["speaker"].get(SCHEDULE, timeout=1.0)
                   if r.ok is not None]
    assert answers == ["the-schedule"]
    stranger = [r for r in sessions["stranger"].get(SCHEDULE, timeout=GRACE) if r.ok is not None]
    assert stranger == []
    queryable.undeclare()
    token.undeclare()
    token_watch.undeclare()


class _Token:
    """A liveliness sample seen as a sample whose payload is its key (for Inbox)."""

    def __init__(self, sample: zenoh.Sample) -> None:
        self.key_expr = sample.key_expr
        self.payload = zenoh.ZBytes(str(sample.key_expr))
