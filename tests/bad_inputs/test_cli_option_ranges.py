"""Numbers and key expressions that make no sense, through real ``python -m service`` processes:
one usage line on stderr and exit 2 before any work (these used to be a traceback after the
bench had run, or a silent exit 0). They run two at a time (imports cost seconds).

No test here needs a router: each value is refused before a session opens. The bus commands
get a loopback endpoint nobody listens on, so a regression fails fast instead of hanging."""

from __future__ import annotations

import socket

import pytest

from tests.helpers.bad_inputs import CliResult, assert_one_line_error, run_all

pytestmark = pytest.mark.timeout(300)  # the fixture runs every process: seconds each

# (case, command line, command named in the error line, fragments of that line)
CASES: tuple[tuple[str, tuple[str, ...], str, tuple[str, ...]], ...] = (
    ("daemon no latency run", ("bench", "daemon", "--seconds", "0"),
     "bench daemon", ("--seconds", "at least 1 s")),
    ("room negative rt60", ("bench", "room", "--rt60", "-1"),
     "bench room", ("--rt60", "greater than 0")),
    ("room empty blocks", ("bench", "room", "--block", "0"),
     "bench room", ("--block", "at least 1")),
    ("soak no hours", ("bench", "soak", "--hours", "0"),
     "bench soak", ("--hours", "positive")),
    ("soak negative hours", ("bench", "soak", "--hours", "-1"),
     "bench soak", ("--hours", "positive")),
    ("tdoa no layouts", ("bench", "tdoa", "--layouts", "0"),
     "bench tdoa", ("--layouts", "at least 1")),
    ("listen empty key", ("listen", "--key", "", "--duration", "1"),
     "listen", ("--key ''", "not a valid key expression")),
    ("listen empty chunk", ("listen", "--key", "a//b", "--duration", "1"),
     "listen", ("--key 'a//b'", "not a valid key expression", "empty chunks")),
    ("listen negative duration", ("listen", "--duration", "-1"),
     "listen", ("--duration", "positive")),
    ("listen no samples", ("listen", "--count", "0"),
     "listen", ("--count", "at least 1")),
    ("router negative duration", ("router", "--duration", "-1"),
     "router", ("--duration", "positive")),
)


def _free_loopback_endpoint() -> str:
    """A TCP endpoint on 127.0.0.1 that nobody listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{probe.getsockname()[1]}"


def _command_line(args: tuple[str, ...], endpoint: str) -> tuple[str, ...]:
    """Bus commands on a loopback endpoint of their own (never the default 7447)."""
    if args[0] == "listen":
        return (*args, "--connect", endpoint, "--connect-timeout", "1")
    if args[0] == "router":
        return (*args, "--listen", endpoint)
    return args


@pytest.fixture(scope="module")
def results() -> dict[str, CliResult]:
    return run_all(
        {name: _command_line(args, _free_loopback_endpoint()) for name, args, _, _ in CASES}
    )


@pytest.mark.parametrize(
    ("name", "command", "fragments"),
    [(name, command, fragments) for name, _, command, fragments in CASES],
    ids=[case[0] for case in CASES],
)
def test_refused_in_one_line_with_exit_2(
    results: dict[str, CliResult], name: str, command: str, fragments: tuple[str, ...]
) -> None:
    result = results[name]
    assert result.returncode == 2, result
    assert_one_line_error(result, command, *fragments)
    assert result.stdout == "", f"it ran before refusing: {result.stdout[:300]!r}"
