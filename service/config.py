"""One settings object for the daemon, one section per stage, loaded from one TOML file.

Precedence: environment variables ``AURAL_SERVO__SECTION__KEY`` over the TOML file over the
defaults. Unknown keys are rejected with their dotted path. Every value carries its unit in
its field description; ``deploy/config/*.toml`` shows them commented.
"""

from __future__ import annotations

import logging
import math
import os
import re
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator
from pydantic_settings import (
    BaseSettings,
    PydanticBaseSettingsSource,
    SettingsConfigDict,
    SettingsError,
)

from service.beacons.config import BeaconsConfig
from service.bus.config import BusConfig
from service.config_paths import dotted, written_path
from service.control.config import ControlConfig
from service.dsp.config import GccPhatConfig
from service.errors import ConfigError
from service.geometry import SPEED_OF_SOUND, MicPair
from service.kinematics import DriveModel, Mounting
from service.pipeline.supervisor import SupervisorConfig
from service.sources.config import SimSourceConfig, SourceConfig
from service.tracking.config import AssociationMode, TdoaConfig

log = logging.getLogger("aural_servo.config")

ENV_PREFIX = "AURAL_SERVO__"


class MicrophonesConfig(BaseModel):
    """The microphone pair and its mounting on the base (see README, 'Frames and signs')."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    spacing_m: float = Field(0.2, gt=0, le=5, description="distance d between the mics [m]")
    speed_of_sound: float = Field(
        SPEED_OF_SOUND, gt=200, lt=500, description="speed of sound c [m/s]"
    )
    offset_x_m: float = Field(0.0, description="mic mid-point ahead of the base origin [m]")
    offset_y_m: float = Field(0.0, description="mic mid-point left of the base origin [m]")
    yaw_deg: float = Field(
        -90.0,
        ge=-180,
        le=180,
        description="angle of x_M (towards mic 1) from the base's x axis [deg]; -90: mic 1 right",
    )
    base_model: DriveModel = Field(
        DriveModel.HOLONOMIC, description="DOF of the base: holonomic | unicycle"
    )

    def mic_pair(self) -> MicPair:
        return MicPair(self.spacing_m, self.speed_of_sound)

    def mounting(self) -> Mounting:
        return Mounting(self.offset_x_m, self.offset_y_m, math.radians(self.yaw_deg))


def _format_error(origin: str, exc: ValidationError, given: dict[str, Any]) -> str:
    """One line: where the first error's value came from, its path as written, the message,
    and which kind of a union it was checked as (and where that kind was chosen: the
    environment, ``origin``, whose content is ``given``, or the default)."""
    first = exc.errors()[0]
    written = written_path(ServiceConfig, first["loc"])
    loc, tagged = written.path, written.tagged
    message = first["msg"]
    if first["type"] == "union_tag_not_found" and written.expected:
        key = str(first.get("ctx", {}).get("discriminator", "type")).strip("'")
        tags = ", ".join(repr(t) for t in written.expected)
        message = f"no {key} given: set {dotted((*loc, key))} to one of {tags}"
    kind = ""
    if tagged is not None:
        chosen = _origin_of(tagged.key, origin)
        if chosen == origin and not _holds(given, tagged.key):
            chosen = "the default"
        where = f", from {chosen}" if chosen != _origin_of(loc, origin) else ""
        kind = f" ({dotted(tagged.key)} is {tagged.tag}{where})"
    more = f" (and {exc.error_count() - 1} more)" if exc.error_count() > 1 else ""
    return f"{_origin_of(loc, origin)}: {dotted(loc)}: {message}{kind}{more}"


def _holds(data: Any, path: tuple[Any, ...]) -> bool:
    """Whether nested mappings and lists ``data`` have a value at ``path``."""
    for part in path:
        in_list = isinstance(data, list) and isinstance(part, int) and 0 <= part < len(data)
        if not (in_list or (isinstance(data, dict) and part in data)):
            return False
        data = data[part]
    return True


def _environment() -> dict[str, str]:
    """The variables that override the configuration, by upper-case name (pydantic-settings
    matches them case-insensitively)."""
    return {k.upper(): v for k, v in os.environ.items() if k.upper().startswith(ENV_PREFIX)}


def _origin_of(loc: tuple[Any, ...], origin: str) -> str:
    """Where the value at ``loc`` came from: the environment variable that set it (or set the
    section holding it), else ``origin`` (the file)."""
    variables = _environment()
    for depth in range(len(loc), 0, -1):
        name = ENV_PREFIX + "__".join(str(part) for part in loc[:depth]).upper()
        if name in variables:
            return f"environment {name}"
    return origin


def _check_environment_sections(fields: set[str]) -> None:
    """ConfigError for an override whose first part names no section or field: pydantic-
    settings would ignore it silently, and the user would believe it applied."""
    for name in sorted(_environment()):
        section = name[len(ENV_PREFIX):].split("__", 1)[0].lower()
        if section not in fields:
            raise ConfigError(
                f"environment {name}: no section or field '{section}' (there are "
                f"{', '.join(sorted(fields))})"
            )


class _CheckedEnvironment(PydanticBaseSettingsSource):
    """pydantic-settings' environment source, with its mistakes as ConfigError naming the
    variables: an unknown section, or a nested value that is not valid JSON."""

    def __init__(self, inner: PydanticBaseSettingsSource) -> None:
        super().__init__(inner.settings_cls)
        self._inner = inner

    def get_field_value(self, field: Any, field_name: str) -> tuple[Any, str, bool]:
        return self._inner.get_field_value(field, field_name)

    def __call__(self) -> dict[str, Any]:
        _check_environment_sections(set(self.settings_cls.model_fields))
        try:
            return self._inner()
        except SettingsError as exc:
            names = ", ".join(_culprits(str(exc)))
            raise ConfigError(f"environment {names}: {exc} (a list or a section given in one "
                              "variable must be JSON)") from None


def _culprits(message: str) -> list[str]:
    """The variables of the section that pydantic-settings could not parse (its message
    names the field: 'error parsing value for field "control" ...'), else all of ours."""
    variables = sorted(_environment())
    match = re.search(r'for field "([^"]+)"', message)
    if match is None:
        return variables
    field = match.group(1).lower()
    named = [n for n in variables if n[len(ENV_PREFIX):].split("__", 1)[0].lower() == field]
    return named or variables


def read_toml(path: Path) -> dict[str, Any]:
    """Parse a TOML file; a missing or malformed file is a ConfigError naming it."""
    try:
        with path.open("rb") as handle:
            return tomllib.load(handle)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such configuration file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, not a TOML file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None


class _Sections(BaseSettings):
    """Base of ServiceConfig: environment overrides win over the TOML content (init values)."""

    model_config = SettingsConfigDict(
        env_prefix=ENV_PREFIX, env_nested_delimiter="__", extra="forbid", frozen=True,
        allow_inf_nan=False,
    )

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        return _CheckedEnvironment(env_settings), init_settings


class IdentificationConfig(BaseModel):
    """The identification phase at start-up: each source alone in turn, then all together
    (band-coded sources, ``tdoa.tracker.mode = "band_coded"``, have none)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    seconds_per_source: float = Field(
        2.0, gt=0, le=60, description="each source plays alone for this long, in order [s]"
    )
    gap_s: float = Field(
        0.0, ge=0, le=10,
        description="each source's slot starts with this much silence (its player waits), "
        "so its onset is heard after the previous one's reverberation: the onset's TDOA then "
        "picks its direct path among reflections [s]; 0 = none; about RT60 / 2 in a "
        "reverberant room",
    )
    from_home: bool = Field(
        False,
        description="skip the phase and use the identities stored in the home file (sources "
        "told apart by their spectral signatures only)",
    )
    speakers: Literal["none", "bus"] = Field(
        "none",
        description="who starts the schedule: 'none' = the sources follow it on their own "
        "from the first captured sample; 'bus' = a live capture waits for every speaker "
        "node's liveliness token <ns>/alive/speaker/<k> (aural-servo speaker) and publishes "
        "the schedule on <ns>/identification/schedule for them to play",
    )
    speakers_timeout_s: float = Field(
        30.0, gt=0, le=3600,
        description="speakers = 'bus': longest wait for all the speaker nodes [s]",
    )

    @model_validator(mode="after")
    def _gap_inside_the_slot(self) -> IdentificationConfig:
        if self.gap_s >= self.seconds_per_source / 2:
            raise ValueError(
                "gap_s must be shorter than half of seconds_per_source (the second half of "
                "each slot identifies)"
            )
        return self


class ServiceConfig(_Sections):
    """Everything the daemon needs, one section per stage of the data flow."""

    source: SourceConfig = Field(
        default_factory=SimSourceConfig, description="where the stereo frames come from"
    )
    n_sources: int | None = Field(
        None, ge=1, le=16, description="number of sources; None: from the simulated room"
    )
    identification: IdentificationConfig = Field(default_factory=IdentificationConfig)
    tdoa: TdoaConfig = Field(default_factory=TdoaConfig, description="GCC-PHAT and tracker")
    microphones: MicrophonesConfig = Field(default_factory=MicrophonesConfig)
    control: ControlConfig = Field(default_factory=ControlConfig)
    supervisor: SupervisorConfig = Field(default_factory=SupervisorConfig)
    bus: BusConfig = Field(default_factory=BusConfig)
    beacons: BeaconsConfig = Field(
        default_factory=BeaconsConfig, description="known coded signals instead of unknown ones"
    )

    @model_validator(mode="after")
    def _gcc_at_source_rate(self) -> ServiceConfig:
        # the GCC defaults are for 16 kHz: a configuration built for another rate scales the
        # window, hop and band it did not give (``gcc_at_rate``), as one read from a file does
        gcc = gcc_at_rate(self.tdoa.gcc, self.source.sample_rate)
        if gcc is not self.tdoa.gcc:
            object.__setattr__(self, "tdoa", self.tdoa.model_copy(update={"gcc": gcc}))
        return self

    def source_count(self) -> int:
        """Number of sources: ``n_sources`` or the simulated room's; ConfigError otherwise."""
        if self.n_sources is not None:
            if isinstance(self.source, SimSourceConfig) and self.n_sources != len(
                self.source.sources
            ):
                raise ConfigError(
                    f"n_sources = {self.n_sources} but the simulated room has "
                    f"{len(self.source.sources)} sources"
                )
            return self.n_sources
        if isinstance(self.source, SimSourceConfig):
            return len(self.source.sources)
        raise ConfigError("set n_sources (the number of sound sources) in the configuration")


def load_config(path: Path | None = None, **overrides: Any) -> ServiceConfig:
    """ServiceConfig from a TOML file (None: defaults), environment overrides on top.

    Unknown keys, wrong types and out-of-range values raise ConfigError with the dotted path.
    """
    data = read_toml(path) if path is not None else {}
    data.update(overrides)
    given = {**data}
    # no [source] table: the default (simulated) source, which an environment override of one
    # of its keys (AURAL_SERVO__SOURCE__BLOCK_SIZE) then changes; a table always names its
    # type, lest a device's settings without it drive the robot from a simulated room
    data.setdefault("source", {"type": SimSourceConfig.model_fields["type"].default})
    origin = str(path) if path is not None else "configuration"
    try:
        config = ServiceConfig(**data)
    except ValidationError as exc:
        raise ConfigError(_format_error(origin, exc, given)) from None
    config = gcc_at_source_rate(config)
    if config.beacons.enabled:
        config = beacons_in_room(config)
        if "identification" in given:
            log.warning("%s: [identification] is ignored in beacon mode (every beacon plays "
                        "from the start; its code is its identity)", origin)
    _check_consistency(config, origin)
    return config


def beacons_in_room(config: ServiceConfig) -> ServiceConfig:
    """``config`` with its simulated room, if any, looping the ``[beacons]`` codes from the
    start (no identification slots); any other source as it is."""
    if not isinstance(config.source, SimSourceConfig):
        return config
    room = config.source.model_copy(update={"beacons": config.beacons, "identification_s": 0.0,
                                            "identification_gap_s": 0.0})
    return config.model_copy(update={"source": room})


def gcc_at_source_rate(config: ServiceConfig) -> ServiceConfig:
    """``config`` with the GCC window, hop and band that its file did not set scaled to the
    source's rate (``gcc_at_rate``); every command that changes the source's rate calls it."""
    gcc = gcc_at_rate(config.tdoa.gcc, config.source.sample_rate)
    if gcc is config.tdoa.gcc:
        return config
    return config.model_copy(update={"tdoa": config.tdoa.model_copy(update={"gcc": gcc})})


def gcc_at_rate(gcc: GccPhatConfig, rate: int) -> GccPhatConfig:
    """The GCC window, hop and band that were not set, scaled to ``rate`` [Hz] (``gcc`` itself
    when nothing changes).

    The defaults (2048 / 512 samples, 50-8000 Hz) are for 16 kHz; at 48 kHz they would give a
    43 ms window and a third of the band. Unset values keep their durations (128 ms / 32 ms)
    and the band goes to Nyquist, as ``GccPhatConfig.for_sample_rate``. A file that sets the
    window or the hop keeps both as they are. Scaled values count as set: scaling twice, or
    for the rate it was scaled to, changes nothing.
    """
    if rate == 16000:
        return gcc
    scaled = GccPhatConfig.for_sample_rate(rate)
    given = gcc.model_fields_set
    names = ["band_hz"] if {"frame_length", "hop"} & given else ["frame_length", "hop", "band_hz"]
    update = {name: getattr(scaled, name) for name in names if name not in given}
    if not update:
        return gcc
    return GccPhatConfig.model_validate({**gcc.model_dump(), **update})


def _check_sim_identification(config: ServiceConfig, source: SimSourceConfig, origin: str) -> None:
    """The simulated sources play alone for as long as the service identifies each one; with
    band-coded sources or beacons the service identifies nothing, so they must all play from
    the start (``beacons_in_room`` makes a room's beacons do so)."""
    if config.beacons.enabled:
        return
    if config.tdoa.tracker.mode is AssociationMode.BAND_CODED:
        if source.identification_s != 0:
            raise ConfigError(
                f"{blame(origin, ('source', 'identification_s'))}: source.identification_s "
                "must be 0 with band-coded sources "
                f"(tdoa.tracker.mode): they are told apart by their bands, not identified"
            )
    elif config.identification.from_home and source.identification_s == 0:
        return  # run with the identities of the home: all sources play from the start
    elif not math.isclose(source.identification_s, config.identification.seconds_per_source):
        where = blame(origin, ("source", "identification_s"), ("identification",))
        raise ConfigError(
            f"{where}: source.identification_s ({source.identification_s} s) differs from "
            f"identification.seconds_per_source "
            f"({config.identification.seconds_per_source} s)"
            + (" (or is 0 with identification.from_home)" if config.identification.from_home
               else "")
        )
    elif not math.isclose(source.identification_gap_s, config.identification.gap_s):
        where = blame(origin, ("source", "identification_gap_s"), ("identification", "gap_s"))
        raise ConfigError(
            f"{where}: source.identification_gap_s ({source.identification_gap_s} s) differs "
            f"from identification.gap_s ({config.identification.gap_s} s)"
        )


def _check_audio_timeout(config: ServiceConfig, origin: str) -> None:
    """A hop comes every ``tdoa.gcc.hop`` samples (as scaled to the source's rate); a timeout
    [s] shorter than two of them lets the last hop go stale between two hops, and the twist
    alternates between the command and zero while the robot is driven."""
    hop_s = config.tdoa.gcc.hop / config.source.sample_rate
    timeout_s = config.supervisor.audio_timeout_s
    if timeout_s < 2 * hop_s:
        where = _origin_of(("supervisor", "audio_timeout_s"), origin)
        raise ConfigError(
            f"{where}: supervisor.audio_timeout_s ({timeout_s} s) is shorter than two hops of "
            f"tdoa.gcc.hop ({config.tdoa.gcc.hop} samples = {hop_s * 1e3:g} ms at "
            f"{config.source.sample_rate} Hz): the twist would alternate between the command "
            "and zero"
        )


def blame(origin: str, *locs: tuple[Any, ...]) -> str:
    """Where a cross-check's values came from: the first variable that set one of ``locs``,
    else ``origin`` (the file)."""
    return next((o for o in (_origin_of(loc, origin) for loc in locs) if o != origin), origin)


def _check_consistency(config: ServiceConfig, origin: str) -> None:
    """Cross-section checks that one section's model cannot make on its own."""
    source = config.source
    gcc = config.tdoa.gcc
    max_delay = config.microphones.spacing_m / config.microphones.speed_of_sound
    if gcc.frame_length / source.sample_rate <= 2 * max_delay:
        where = blame(origin, ("tdoa", "gcc", "frame_length"), ("microphones",), ("source",))
        raise ConfigError(
            f"{where}: tdoa.gcc.frame_length: {gcc.frame_length} samples at "
            f"{source.sample_rate} Hz is shorter than twice the largest delay "
            f"{max_delay * 1e6:.0f} us of a {config.microphones.spacing_m} m pair"
        )
    _check_audio_timeout(config, origin)
    bus_speakers = config.identification.speakers == "bus" and not config.beacons.enabled
    if bus_speakers and source.type != "alsa":
        where = blame(origin, ("identification", "speakers"), ("source", "type"))
        raise ConfigError(
            f"{where}: identification.speakers = 'bus' times the speaker nodes against a live "
            f"capture (source.type = 'alsa'), not {source.type!r}"
        )
    if isinstance(source, SimSourceConfig):
        if not math.isclose(source.mic_spacing, config.microphones.spacing_m):
            where = blame(origin, ("source", "mic_spacing"), ("microphones", "spacing_m"))
            raise ConfigError(
                f"{where}: source.mic_spacing ({source.mic_spacing} m) differs from "
                f"microphones.spacing_m ({config.microphones.spacing_m} m)"
            )
        _check_sim_identification(config, source, origin)
    try:
        config.source_count()
    except ConfigError as exc:
        raise ConfigError(f"{blame(origin, ('n_sources',), ('source',))}: {exc}") from None
