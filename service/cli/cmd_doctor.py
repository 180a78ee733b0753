"""``aural-servo doctor``: is this machine ready? The environment overrides, config, tracker,
PortAudio and every capture device, the configured source (audio file or capture device, found
as ``run`` finds it), Zenoh (and what to start when no router answers), home."""

from __future__ import annotations

import argparse
import json
import os
import re
import types
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Union, get_args, get_origin

from pydantic import BaseModel

from service.cli.common import add_config_argument
from service.errors import AuralServoError

if TYPE_CHECKING:
    from service.config import ServiceConfig

# a name a user may have meant as an override: any spelling of "aural servo" first
_LOOK_ALIKE = re.compile(r"^AURAL[_-]?SERVO", re.IGNORECASE)


def _models_in(annotation: Any) -> list[type[BaseModel]]:
    """The pydantic models an annotation may hold (``X | None``, a discriminated union ...)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    if get_origin(annotation) in (Union, types.UnionType) or hasattr(annotation, "__metadata__"):
        return [m for arg in get_args(annotation) for m in _models_in(arg)]
    return []


def _unknown_part(parts: list[str]) -> str | None:
    """The first of ``parts`` (a variable's name after the prefix, split at ``__``) that names
    no field of the ServiceConfig models along the way, None when every part does (a union
    accepts the fields of any of its members)."""
    from service.config import ServiceConfig

    models: list[type[BaseModel]] = [ServiceConfig]
    for depth, part in enumerate(parts):
        fields = [m.model_fields[part] for m in models if part in m.model_fields]
        if not fields:
            return ".".join(parts[: depth + 1])
        models = [m for f in fields for m in _models_in(f.annotation)]
        if not models:  # a value: what follows cannot be a key
            return ".".join(parts[: depth + 2]) if depth + 1 < len(parts) else None
    return None


def check_environment(environ: Mapping[str, str]) -> tuple[bool, str]:
    """The ``AURAL_SERVO__SECTION__KEY`` overrides in effect, each with the key it sets, and
    the look-alikes: a name pydantic-settings ignores silently (one underscore after the
    prefix, ``AURALSERVO_...``), a key no section has, a name not in upper case (read, as the
    match ignores case, but unlike the documented spelling). Not ok when a variable is
    ignored or names an unknown key."""
    from service.config import ENV_PREFIX

    in_effect: list[str] = []
    mistakes: list[str] = []  # variables that set nothing
    notes: list[str] = []
    for name in sorted(n for n in environ if _LOOK_ALIKE.match(n)):
        if not name.upper().startswith(ENV_PREFIX):
            mistakes.append(f"{name} is ignored (overrides start with {ENV_PREFIX}, two "
                            "underscores, e.g. AURAL_SERVO__SOURCE__TYPE)")
            continue
        parts = name[len(ENV_PREFIX):].lower().split("__")
        unknown = _unknown_part(parts)
        if unknown is not None:
            mistakes.append(f"{name}: the configuration has no key {unknown}")
            continue
        if name != name.upper():
            notes.append(f"{name} is read, but spell it {name.upper()}")
        in_effect.append(f"{name}={environ[name]!r} sets {'.'.join(parts)}")
    head = f"{len(in_effect)} {ENV_PREFIX}* override(s) in effect" + (
        f", {len(mistakes)} variable(s) that set nothing" if mistakes else ""
    )
    return not mistakes, "\n".join([head, *in_effect, *mistakes, *notes])


def _check_portaudio() -> tuple[bool, str]:
    from service.sources.alsa import list_input_devices

    try:
        devices = list_input_devices()
    except AuralServoError as exc:
        return False, str(exc)
    lines = [
        f"[{d['index']}] {d['name']} ({d['hostapi']}, {d['max_input_channels']} ch, "
        f"{d['default_samplerate']:.0f} Hz)"
        for d in devices
    ]
    return True, "\n".join([f"PortAudio loaded; {len(devices)} capture device(s)", *lines])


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
    try:  # a missing or unreadable Zenoh file fails here, before any endpoint is known
        mode, listen, connect = resolved_endpoints(probe)
    except AuralServoError as exc:
        return False, str(exc)
    try:
        with open_session(probe) as session:
            routers = list(session.info.routers_zid())
            peers = list(session.info.peers_zid())
    except AuralServoError as exc:  # it names the mode and endpoints
        return False, f"{exc}\n{_what_to_start(connect)}"
    reached = len(routers) + len(peers)
    ok = reached > 0 or not connect
    file = probe.zenoh_config_file
    origin = f" (Zenoh file {file})" if file is not None else ""
    hint = "" if ok else f"\n{_what_to_start(connect)}"
    return ok, (
        f"{mode.value} session{origin}, listen {list(listen)}, connect {list(connect)}: "
        f"{len(routers)} router(s), {len(peers)} peer(s) reachable{hint}"
    )


def _what_to_start(connect: tuple[str, ...]) -> str:
    """What to start when nothing answers at ``connect``: the router this package has."""
    command = " ".join(["aural-servo router", *(f"--listen {e}" for e in connect)])
    return (f"nothing answers there: start a router, '{command}' (or zenohd, or the ROS "
            "bridge in router mode)")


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


class _Report(dict[str, tuple[bool, str]]):
    """The checks' results by name; in text mode each is printed as it comes (the tracker's
    and Zenoh's checks take seconds), its detail's further lines indented below it."""

    def __init__(self, as_text: bool) -> None:
        super().__init__()
        self._as_text = as_text

    def __setitem__(self, name: str, result: tuple[bool, str]) -> None:
        super().__setitem__(name, result)
        if self._as_text:
            ok, detail = result
            first, *more = detail.split("\n")
            print(f"{'ok  ' if ok else 'FAIL'} {name}: {first}", flush=True)
            for line in more:
                print(f"       {line}", flush=True)


def handle(args: argparse.Namespace) -> int:
    """Run every check (a failed one does not stop the others); exit 1 if any failed."""
    from service.config import load_config

    checks = _Report(as_text=not args.json)
    checks["environment"] = check_environment(os.environ)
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
    if args.json:
        print(json.dumps({k: {"ok": ok, "detail": d} for k, (ok, d) in checks.items()}))
    return 0 if all(ok for ok, _ in checks.values()) else 1
