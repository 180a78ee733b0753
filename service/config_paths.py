"""Where a validation error is, as the user wrote it.

pydantic puts the tag of a discriminated union into an error's location: a wrong block size
is at ``("source", "sim", "block_size")`` and a signal's at ``("source", "sources", 0,
"signal", "white", "level_db")``, while the TOML file and the environment variable
(``AURAL_SERVO__SOURCE__BLOCK_SIZE``) say ``source.block_size``. ``written_path`` walks the
models along the location and drops each tag, keeping the innermost one to name in the
message ("source.type is sim").
"""

from __future__ import annotations

import types
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Union, get_args, get_origin

from pydantic import BaseModel


@dataclass(frozen=True)
class UnionTag:
    """The tag pydantic took for the union at ``path``: ``path + (discriminator,)`` is the
    key that chose it (``source.type``), ``tag`` its value ("sim")."""

    path: tuple[Any, ...]
    discriminator: str
    tag: str

    @property
    def key(self) -> tuple[Any, ...]:
        return (*self.path, self.discriminator)


def dotted(path: Sequence[Any]) -> str:
    return ".".join(str(part) for part in path)


@dataclass(frozen=True)
class WrittenPath:
    """An error's location as written (``path``), the innermost union tag dropped from it
    (``tagged``), and the tags that the field at its end accepts when it is itself a
    discriminated union (``expected``: for "no type given")."""

    path: tuple[Any, ...]
    tagged: UnionTag | None
    expected: tuple[str, ...]


def written_path(model: type[BaseModel], loc: Sequence[Any]) -> WrittenPath:
    """``loc`` without the union tags pydantic put in it."""
    path: list[Any] = []
    last: UnionTag | None = None
    annotation: Any = model
    expected: tuple[str, ...] = ()
    parts = list(loc)
    while parts:
        part = parts.pop(0)
        path.append(part)
        annotation, expected = _without_none(annotation), ()
        if isinstance(part, int):  # an item of a list or a tuple
            args = [a for a in get_args(annotation) if a is not Ellipsis]
            annotation = args[0] if args else None
            continue
        fields = _model_fields(annotation)
        if part not in fields:  # not a model's field: the rest as it is
            path.extend(parts)
            break
        field = fields[part]
        annotation = field.annotation
        if isinstance(field.discriminator, str):
            expected = tuple(_tag_of(m, field.discriminator) for m in _members(annotation))
            if parts:
                tag = str(parts.pop(0))
                last = UnionTag(tuple(path), field.discriminator, tag)
                annotation = _member(annotation, field.discriminator, tag)
    return WrittenPath(tuple(path), last, expected)


def _without_none(annotation: Any) -> Any:
    """``X`` of ``X | None``; anything else as it is."""
    if get_origin(annotation) in (Union, types.UnionType):
        args = [a for a in get_args(annotation) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return annotation


def _model_fields(annotation: Any) -> dict[str, Any]:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return dict(annotation.model_fields)
    return {}


def _members(annotation: Any) -> list[type[BaseModel]]:
    return [a for a in get_args(annotation) if _model_fields(a)]


def _tag_of(member: type[BaseModel], discriminator: str) -> str:
    return str(member.model_fields[discriminator].default)


def _member(annotation: Any, discriminator: str, tag: str) -> Any:
    for member in _members(annotation):
        if _tag_of(member, discriminator) == tag:
            return member
    return None
