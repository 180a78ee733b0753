"""One settings object for the daemon, one section per stage, loaded from one TOML file.

Precedence: environment variables ``AURAL_SERVO__SECTION__KEY`` over the TOML file over the
defaults. Unknown keys are rejected with their dotted path. Every value carries its unit in
its field description; ``deploy/config/*.toml`` shows them commented.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError
from pydantic_settings import BaseSettings, PydanticBaseSettingsSource, SettingsConfigDict

from service.control.config import ControlConfig
from service.dsp.config import GccPhatConfig
from service.errors import ConfigError
from service.geometry import SPEED_OF_SOUND, MicPair
from service.kinematics import BaseModel as KinematicModel
from service.kinematics import Mounting
from service.pipeline.supervisor import SupervisorConfig

ENV_PREFIX = "AURAL_SERVO__"


class MicrophonesConfig(BaseModel):
    """The microphone pair and its mounting on the base (see README, 'Frames and signs')."""

    model_config = ConfigDict(extra="forbid", frozen=True)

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
    base_model: KinematicModel = Field(
        KinematicModel.HOLONOMIC, description="DOF of the base: holonomic | unicycle"
    )

    def mic_pair(self) -> MicPair:
        return MicPair(self.spacing_m, self.speed_of_sound)

    def mounting(self) -> Mounting:
        return Mounting(self.offset_x_m, self.offset_y_m, math.radians(self.yaw_deg))


def _format_error(origin: str, exc: ValidationError) -> str:
    first = exc.errors()[0]
    where = ".".join(str(p) for p in first["loc"])
    more = f" (and {exc.error_count() - 1} more)" if exc.error_count() > 1 else ""
    return f"{origin}: {where}: {first['msg']}{more}"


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
        env_prefix=ENV_PREFIX, env_nested_delimiter="__", extra="forbid", frozen=True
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
        return env_settings, init_settings
