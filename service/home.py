"""The taught home: tau* per source with its spread, the sources' identities, and the spacing and
sample rate they were measured with. Versioned JSON, validated on load."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from service.errors import HomeFileError

HOME_FILE_VERSION = 1


class HomeFile(BaseModel):
    """Contents of home.json (version 1)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    version: Literal[1] = HOME_FILE_VERSION
    created_utc: str = Field(description="ISO 8601 time of teaching")
    spacing_m: float = Field(gt=0, description="microphone spacing d used [m]")
    speed_of_sound: float = Field(gt=0, description="c used [m/s]")
    sample_rate: int = Field(gt=0, description="sample rate used [Hz]")
    tau_star_s: tuple[float, ...] = Field(description="desired TDOA per source [s]")
    tau_spread_s: tuple[float, ...] = Field(description="robust std of tau over teaching [s]")
    desired_distance_m: tuple[float, ...] | None = Field(
        None, description="distance of each source at home, if known [m]"
    )
    condition_number: float = Field(description="condition number of J_tau / A at home [1]")
    identity: dict[str, Any] = Field(
        default_factory=dict, description="what the tracker learned to tell the sources apart"
    )

    @model_validator(mode="after")
    def _consistent(self) -> HomeFile:
        n = len(self.tau_star_s)
        if n == 0:
            raise ValueError("tau_star_s is empty")
        if len(self.tau_spread_s) != n:
            raise ValueError("tau_spread_s and tau_star_s differ in length")
        if self.desired_distance_m is not None and len(self.desired_distance_m) != n:
            raise ValueError("desired_distance_m and tau_star_s differ in length")
        values = (*self.tau_star_s, *self.tau_spread_s)
        if not all(math.isfinite(v) for v in values):
            raise ValueError("tau values must be finite")
        limit = self.spacing_m / self.speed_of_sound
        if any(abs(t) > limit * 1.05 for t in self.tau_star_s):
            raise ValueError(f"|tau*| exceeds d / c = {limit * 1e6:.1f} us")
        return self

    @property
    def n_sources(self) -> int:
        return len(self.tau_star_s)

    def tau_star(self) -> npt.NDArray[np.float64]:
        return np.array(self.tau_star_s, dtype=float)

    def check_matches(
        self,
        spacing_m: float,
        sample_rate: int,
        n_sources: int,
        origin: str = "home",
        *,
        speed_of_sound: float | None = None,
    ) -> None:
        """Raise HomeFileError when the running configuration differs from the taught one:
        sources, spacing [m], rate [Hz] and, when given, speed of sound [m/s] (the d / c that
        scales tau*); ``origin`` (the file's path) starts the message."""
        if n_sources != self.n_sources:
            raise HomeFileError(
                f"{origin}: has {self.n_sources} sources, the configuration {n_sources}"
            )
        if not math.isclose(spacing_m, self.spacing_m, rel_tol=1e-6):
            raise HomeFileError(
                f"{origin}: taught with spacing {self.spacing_m} m, the configuration has "
                f"{spacing_m} m"
            )
        if speed_of_sound is not None and not math.isclose(
            speed_of_sound, self.speed_of_sound, rel_tol=1e-6
        ):
            raise HomeFileError(
                f"{origin}: taught with speed of sound {self.speed_of_sound} m/s, the "
                f"configuration has {speed_of_sound} m/s (microphones.speed_of_sound)"
            )
        if sample_rate != self.sample_rate:
            raise HomeFileError(
                f"{origin}: taught at {self.sample_rate} Hz, the configuration runs at "
                f"{sample_rate} Hz"
            )


def save_home(home: HomeFile, path: Path) -> None:
    path.write_text(home.model_dump_json(indent=2) + "\n")


def load_home(path: Path) -> HomeFile:
    """Read and validate a home file; every problem is a HomeFileError naming the file."""
    try:
        raw = json.loads(path.read_text())
    except FileNotFoundError:
        hint = "teach one with 'aural-servo teach'"
        raise HomeFileError(f"{path}: no such home file ({hint})") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise HomeFileError(f"{path}: not a readable JSON home file ({exc})") from None
    if not isinstance(raw, dict):
        raise HomeFileError(f"{path}: a home file is a JSON object")
    if raw.get("version") != HOME_FILE_VERSION:
        raise HomeFileError(
            f"{path}: home file version {raw.get('version')!r}, this aural-servo reads "
            f"version {HOME_FILE_VERSION}; teach the home again"
        )
    try:
        return HomeFile.model_validate(raw)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "file"
        raise HomeFileError(f"{path}: {where}: {first['msg']}") from None
