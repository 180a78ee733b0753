"""Complete, commented example configurations, written from the pydantic models.

``example_toml(name)`` gives every key of ``ServiceConfig`` with its value and its field
description as a comment, for one of ``EXAMPLES``: a simulated room (``sim``), a laptop with
a USB stereo microphone (``laptop``) and a robot's capture card (``robot``). What it prints,
``load_config`` accepts as it is (``aural-servo config --example NAME``).
"""

from __future__ import annotations

import enum
import json
import textwrap
from pathlib import Path
from typing import Any

from pydantic import BaseModel, TypeAdapter

from service.config import ServiceConfig
from service.config_reference import is_model, model_list_item, union_members, without_none

_SIM = {
    "source": {
        "type": "sim",
        "block_size": 512,
        "realtime": True,  # the base moves in real time, so the room must be paced
        "room": {"absorption": 0.9},
    },
    "bus": {"mode": "client", "connect": ["tcp/127.0.0.1:7447"]},
}
_LAPTOP = {
    "n_sources": 3,
    "source": {"type": "alsa", "device": "USB"},
    "control": {"gain": 0.5, "max_linear_speed": 0.15, "max_angular_speed": 0.4},
    "bus": {"mode": "client", "connect": ["tcp/127.0.0.1:7447"]},
}
_ROBOT = {
    "n_sources": 3,
    "source": {"type": "alsa", "device": "hw:CARD=Array"},
    "microphones": {"spacing_m": 0.18, "offset_x_m": 0.05, "base_model": "unicycle"},
    "control": {"gain": 0.5, "max_linear_speed": 0.2, "max_angular_speed": 0.5},
    "bus": {"mode": "client", "connect": ["tcp/127.0.0.1:7447"], "twist_type": "twist_stamped"},
}

EXAMPLES: dict[str, tuple[str, dict[str, Any]]] = {
    "sim": ("a simulated room whose microphones follow the simulated base (`aural-servo base "
            "--sim`) through the router on 127.0.0.1", _SIM),
    "laptop": ("a laptop with a USB stereo microphone (two capsules about 0.2 m apart); set "
               "source.device to a name `aural-servo devices` prints", _LAPTOP),
    "robot": ("a robot's capture card, a unicycle base, TwistStamped for ROS 2 Jazzy's "
              "diff_drive_controller through zenoh-bridge-ros2dds on the robot", _ROBOT),
}

# keys whose defaults follow the source's rate (service.config.gcc_at_rate): written out, they
# would pin the 16 kHz values for every rate, so the examples leave them commented
_RATE_SCALED = {("tdoa", "gcc", "frame_length"), ("tdoa", "gcc", "hop"),
                ("tdoa", "gcc", "band_hz")}
_WIDTH = 96


def example_config(name: str) -> ServiceConfig:
    """The validated settings of example ``name``, defaults for every key it does not give
    (environment variables are not read: an example is the same on every machine)."""
    data = EXAMPLES[name][1]
    sections = {}
    for field_name, field in ServiceConfig.model_fields.items():
        if field_name in data:
            sections[field_name] = TypeAdapter(field.annotation).validate_python(data[field_name])
        else:
            sections[field_name] = field.get_default(call_default_factory=True)
    return ServiceConfig.model_construct(**sections)


def example_toml(name: str) -> str:
    """The TOML text of example ``name``: every key, each after its description."""
    title, _ = EXAMPLES[name]
    head = _comment(
        f"aural-servo configuration: {title}. Printed by `aural-servo config --example {name}`; "
        "every key is shown, with its default unless the example sets it. Units are in "
        "[brackets]. Any key can be overridden from the environment: AURAL_SERVO__SECTION__KEY, "
        "e.g. AURAL_SERVO__CONTROL__GAIN=0.5. Every key: docs/configuration-reference.md."
    )
    config = example_config(name)
    lines = head + _table(config, ServiceConfig, ())
    return "\n".join(lines).rstrip() + "\n"


def _comment(text: str) -> list[str]:
    return [f"# {line}" for line in textwrap.wrap(text, _WIDTH - 2)] if text else []


def _table(value: BaseModel, model: type[BaseModel], path: tuple[str, ...],
           array: bool = False) -> list[str]:
    """The lines of one table: its header, its own keys, then its sub-tables."""
    lines: list[str] = []
    if path:
        header = ".".join(path)
        lines += ["", f"[[{header}]]" if array else f"[{header}]"]
        if model.__doc__ and not array:
            lines += _comment(" ".join(model.__doc__.split()))
    nested: list[tuple[str, Any, Any]] = []
    for name, field in type(value).model_fields.items():
        item = getattr(value, name)
        annotation, _ = without_none(field.annotation)
        if isinstance(item, BaseModel):
            nested.append((name, item, type(item)))
            continue
        if model_list_item(annotation) is not None:
            nested.append((name, item, None))
            continue
        if is_model(annotation) or union_members(annotation):  # an unset optional table
            table = ".".join((*path, name))
            lines += [*_comment(field.description or ""), f"# [{table}] (unset)"]
            continue
        lines += _comment(field.description or "")
        if item is None:
            lines.append(f"# {name} =   (unset)")
        elif (*path, name) in _RATE_SCALED:
            lines.append(f"# {name} = {_value(item)}   (default: scaled to source.sample_rate)")
        else:
            lines.append(f"{name} = {_value(item)}")
    for name, item, kind in nested:
        if kind is None:
            for element in item:
                lines += _table(element, type(element), (*path, name), array=True)
        else:
            lines += _table(item, kind, (*path, name))
    return lines


def _value(item: Any) -> str:
    """``item`` as a TOML value."""
    if isinstance(item, bool):
        return "true" if item else "false"
    if isinstance(item, enum.Enum):
        return _value(item.value)
    if isinstance(item, Path):
        return json.dumps(str(item))
    if isinstance(item, str):
        return json.dumps(item)
    if isinstance(item, float):
        return repr(item)
    if isinstance(item, tuple | list):
        return "[" + ", ".join(_value(v) for v in item) + "]"
    if isinstance(item, BaseModel):  # a table inside an array: inline
        fields = item.model_dump(mode="python", exclude_none=True)
        return "{ " + ", ".join(f"{k} = {_value(v)}" for k, v in fields.items()) + " }"
    return str(item)
