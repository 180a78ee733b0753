"""``aural-servo doctor``: is this machine ready? Config, tracker, PortAudio, the configured
source (audio file or capture device, found as ``run`` finds it), Zenoh, home."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from service.cli.common import add_config_argument
from service.errors import AuralServoError

if TYPE_CHECKING:
    from service.config import ServiceConfig


def _check_portaudio() -> tuple[bool, str]:
    from service.sources.alsa import list_input_devices

    try:
        devices = list_input_devices()
    except AuralServoError as exc:
        return False, str(exc)
    names = ", ".join(f"[{d['index']}] {d['name']}" for d in devices) or "none"
    return True, f"PortAudio loaded; {len(devices)} capture device(s): {names}"


def _check_source(config: ServiceConfig, origin: str | None) -> tuple[bool, str]:
    """Find the configured audio file or capture device the way ``run`` opens it, and, for a
    configuration file (``origin``; None: the defaults, which ``run`` never reads), check
    what ``run`` asks of a source beyond that (paced, blocks short enough for the timeout)."""
    from service.cli.cmd_run import check_block_spacing, check_paced, check_source

    try:
        found = check_source(config.source)
        if origin is not None:
            check_paced(config.source)
            check_block_spacing(config, origin)
    except AuralServoError as exc:
        return False, str(exc)
    return True, found


def _check_zenoh(config: ServiceConfig) -> tuple[bool, str]:
    """Open the session for 2 s at most; the mode and endpoints printed are those it uses."""
    from service.bus import BusConfig, open_session
    from service.bus.session import resolved_endpoints

    probe = BusConfig(**{**config.bus.model_dump(), "connect_timeout_s": 2.0})
    try:
        mode, listen, connect = resolved_endpoints(probe)
        with open_session(probe) as session:
            routers = list(session.info.routers_zid())
            peers = list(session.info.peers_zid())
    except AuralServoError as exc:  # it names the mode and endpoints
        return False, str(exc)
    reached = len(routers) + len(peers)
    ok = reached > 0 or not connect
    file = probe.zenoh_config_file
    origin = f" (Zenoh file {file})" if file is not None else ""
    return ok, (
        f"{mode.value} session{origin}, listen {list(listen)}, connect {list(connect)}: "
        f"{len(routers)} router(s), {len(peers)} peer(s) reachable"
    )


def _check_home(path: Path, config: ServiceConfig | None) -> tuple[bool, str]:
    """Validate the home file, and with a valid config check it as ``run`` does."""
    from service.cli.cmd_run import check_home
    from service.home import load_home

    try:
        home = load_home(path)
        if config is not None:
            check_home(config, home, str(path))
    except AuralServoError as exc:
        return False, str(exc)
    return True, f"{path}: {home.n_sources} sources, valid"


def _check_tracker(config: ServiceConfig) -> tuple[bool, str]:
    """Build the TDOA tracker as ``run`` would: the settings that depend on what is installed
    (pyFFTW) or on the rate and spacing (the FFT lag curve) are judged only there."""
    from service.pipeline.build import build_tracker

    try:
        gcc = build_tracker(config).front_end
    except AuralServoError as exc:
        return False, str(exc)
    curve = "one inverse FFT" if gcc.curve_by_fft else "the lag basis"
    return True, (
        f"{config.source.sample_rate} Hz, {gcc.config.frame_length}-sample window: FFT by "
        f"{gcc.fft_backend.value}, lag curve by {curve}"
    )


def register(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser("doctor", help="check PortAudio, devices, Zenoh and the config")
    add_config_argument(parser)
    parser.add_argument("--home", type=Path, help="also validate this home file")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    """Run every check (a failed one does not stop the others); exit 1 if any failed."""
    from service.config import load_config

    checks: dict[str, tuple[bool, str]] = {}
    config: ServiceConfig | None = None
    try:
        config = load_config(args.config)
        checks["config"] = (
            True,
            f"{args.config or 'defaults'}: valid, source {config.source.type}",
        )
    except AuralServoError as exc:
        checks["config"] = (False, str(exc))
    if config is not None:
        checks["tracker"] = _check_tracker(config)
    checks["portaudio"] = _check_portaudio()
    if config is not None:
        checks["source"] = _check_source(config, None if args.config is None else str(args.config))
        checks["zenoh"] = _check_zenoh(config)
    if args.home is not None:
        checks["home"] = _check_home(args.home, config)
    report: dict[str, Any] = {k: {"ok": ok, "detail": d} for k, (ok, d) in checks.items()}
    if args.json:
        print(json.dumps(report))
    else:
        for name, (ok, detail) in checks.items():
            print(f"{'ok  ' if ok else 'FAIL'} {name}: {detail}")
    return 0 if all(ok for ok, _ in checks.values()) else 1
