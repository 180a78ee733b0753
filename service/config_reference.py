"""The configuration reference, generated from the pydantic models that ``ServiceConfig`` gathers.

``python -m service.config_reference`` writes ``docs/configuration-reference.md``;
``--check`` exits 1 when the committed file differs from what the models give (a test runs it).
Every key: its type, default, unit (the ``[...]`` of its field description), the values it
accepts and the environment variable that overrides it.
"""

from __future__ import annotations

import argparse
import enum
import re
import sys
import types
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Union, get_args, get_origin

import annotated_types
from pydantic import BaseModel
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined

from service.config import ENV_PREFIX, ServiceConfig

REFERENCE_PATH = Path(__file__).resolve().parent.parent / "docs" / "configuration-reference.md"
_UNIT = re.compile(r"\[([^\[\]]{1,16})\]")


@dataclass(frozen=True)
class KeyDoc:
    """One configuration key as the reference lists it.

    ``key`` is dotted as written in TOML (``source.room.size``; ``[]`` marks an item of an
    array of tables), ``variable`` the environment variable, or "" where none sets the key
    alone (inside an array of tables).
    """

    key: str
    type: str
    default: str
    unit: str
    allowed: str
    description: str
    variable: str
    kind: str = ""


def without_none(annotation: Any) -> tuple[Any, bool]:
    """(``X``, True) for ``X | None``; (``annotation``, False) otherwise."""
    if get_origin(annotation) in (Union, types.UnionType):
        args = [a for a in get_args(annotation) if a is not type(None)]
        if len(args) < len(get_args(annotation)):
            return (args[0] if len(args) == 1 else Union[tuple(args)]), True  # noqa: UP007
    return annotation, False


def is_model(annotation: Any) -> bool:
    return isinstance(annotation, type) and issubclass(annotation, BaseModel)


def union_members(annotation: Any) -> list[type[BaseModel]]:
    """The models of a (discriminated) union of models; [] for anything else."""
    if get_origin(annotation) in (Union, types.UnionType):
        members = [a for a in get_args(annotation) if is_model(a)]
        if members and len(members) == len(get_args(annotation)):
            return members
    return []


def model_list_item(annotation: Any) -> Any:
    """The item annotation of ``tuple[X, ...]`` / ``list[X]`` when X is a model or a union of
    models (an array of tables); None otherwise."""
    if get_origin(annotation) in (tuple, list):
        args = [a for a in get_args(annotation) if a is not Ellipsis]
        if len(args) == 1 and (is_model(args[0]) or union_members(args[0])):
            return args[0]
    return None


def tag_of(member: type[BaseModel], discriminator: str) -> str:
    return str(member.model_fields[discriminator].default)


def split_unit(description: str) -> tuple[str, str]:
    """(description without its unit, unit): the unit is the last ``[...]`` of the text."""
    units = _UNIT.findall(description)
    if not units:
        return description, ""
    unit = units[-1]
    text = description.replace(f" [{unit}]", "").replace(f"[{unit}]", "")
    return text.strip(), unit


def type_name(annotation: Any) -> str:
    annotation, optional = without_none(annotation)
    origin = get_origin(annotation)
    if isinstance(annotation, type) and issubclass(annotation, enum.Enum):
        name = "string"
    elif origin is Literal:
        name = "string" if all(isinstance(a, str) for a in get_args(annotation)) else "value"
    elif origin in (tuple, list):
        args = get_args(annotation)
        if len(args) == 2 and args[1] is Ellipsis:
            name = f"array of {type_name(args[0])}"
        else:
            name = "[" + ", ".join(type_name(a) for a in args) + "]"
    elif origin in (Union, types.UnionType):
        name = " or ".join(type_name(a) for a in get_args(annotation))
    elif get_origin(annotation) is not None and get_args(annotation):  # Annotated[...]
        name = type_name(get_args(annotation)[0])
    elif annotation is bool:
        name = "bool"
    elif annotation is int:
        name = "int"
    elif annotation is float:
        name = "float"
    elif annotation is str:
        name = "string"
    elif annotation is Path:
        name = "path"
    elif is_model(annotation):
        name = "table"
    else:
        name = getattr(annotation, "__name__", str(annotation))
    return f"{name} (optional)" if optional else name


def allowed_values(field: FieldInfo) -> str:
    """The values a field accepts beyond its type: enum members, literals, bounds."""
    annotation, _ = without_none(field.annotation)
    parts: list[str] = []
    for arg in [annotation, *get_args(annotation)]:
        if isinstance(arg, type) and issubclass(arg, enum.Enum):
            parts.append(" \\| ".join(f"`{m.value}`" for m in arg))
        elif get_origin(arg) is Literal:
            parts.append(" \\| ".join(f"`{v}`" for v in get_args(arg)))
    bounds = (("gt", ">"), ("ge", "≥"), ("lt", "<"), ("le", "≤"))
    for item in field.metadata:
        if isinstance(item, annotated_types.BaseMetadata):
            parts += [f"{symbol} {getattr(item, name):g}" for name, symbol in bounds
                      if hasattr(item, name)]
    return ", ".join(parts)


def default_text(field: FieldInfo) -> str:
    if field.default is PydanticUndefined and field.default_factory is None:
        return "required"
    value = field.get_default(call_default_factory=True)
    if isinstance(value, BaseModel):
        return "table"
    if value is None:
        return "unset"
    if isinstance(value, enum.Enum):
        value = value.value
    if isinstance(value, tuple) and value and isinstance(value[0], BaseModel):
        return f"{len(value)} tables"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, tuple):
        return "[" + ", ".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value) + "]"
    if isinstance(value, str):
        return f'"{value}"'
    return str(value)


def variable_name(path: tuple[str, ...]) -> str:
    return ENV_PREFIX + "__".join(part.upper() for part in path)


def walk(model: type[BaseModel], path: tuple[str, ...], settable: bool,
         kind: str = "") -> Iterator[KeyDoc]:
    """Every key of ``model`` under ``path``, depth first, tables after their own keys."""
    nested: list[tuple[str, FieldInfo]] = []
    for name, field in model.model_fields.items():
        annotation, _ = without_none(field.annotation)
        if is_model(annotation) or union_members(annotation) or model_list_item(annotation):
            nested.append((name, field))
            continue
        text, unit = split_unit(field.description or "")
        key_path = (*path, name)
        yield KeyDoc(
            key=".".join(key_path),
            type=type_name(field.annotation),
            default=default_text(field),
            unit=unit,
            allowed=allowed_values(field),
            description=text,
            variable=variable_name(key_path) if settable else "",
            kind=kind,
        )
    for name, field in nested:
        annotation, _ = without_none(field.annotation)
        item = model_list_item(annotation)
        if item is not None:
            yield from _walk_members((*path, f"{name}[]"), item, field, False, kind)
        else:
            yield from _walk_members((*path, name), annotation, field, settable, kind)


def _walk_members(path: tuple[str, ...], annotation: Any, field: FieldInfo,
                  settable: bool, kind: str = "") -> Iterator[KeyDoc]:
    members = union_members(annotation)
    if not members:
        yield from walk(annotation, path, settable, kind)
        return
    discriminator = str(field.discriminator or "type")
    for member in members:
        tag = f'{".".join((*path, discriminator))} = "{tag_of(member, discriminator)}"'
        yield from walk(member, path, settable, f"{kind}, {tag}" if kind else tag)


def reference_markdown() -> str:
    """The whole reference page: one table per TOML table (and per kind of a union)."""
    lines = [
        "# Configuration reference",
        "",
        "Generated from the pydantic models by `aural-servo config --reference` (a test fails",
        "when this file is stale); the prose is in [configuration.md](configuration.md). Every key",
        "can be set in the TOML file or by its environment variable, which wins over the file.",
        "A list or a table given in one variable is JSON: "
        "`AURAL_SERVO__BUS__CONNECT='[\"tcp/127.0.0.1:7447\"]'`.",
        "Keys inside an array of tables (`source.sources[]`) are set in the file only.",
    ]
    group: tuple[str, str] | None = None
    for doc in walk(ServiceConfig, (), settable=True):
        table = doc.key.rsplit(".", 1)[0] if "." in doc.key else ""
        if (table, doc.kind) != group:
            group = (table, doc.kind)
            title = f"`[{table}]`" if table else "top level"
            lines += ["", f"## {title}" + (f" with `{doc.kind}`" if doc.kind else ""), "",
                      "| key | type | default | unit | allowed | description | variable |",
                      "|---|---|---|---|---|---|---|"]
        cells = [f"`{doc.key.rsplit('.', 1)[-1]}`", doc.type, f"`{doc.default}`", doc.unit,
                 doc.allowed, doc.description, f"`{doc.variable}`" if doc.variable else ""]
        lines.append("| " + " | ".join(c.replace("|", "\\|") if "`" not in c else c
                                         for c in cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m service.config_reference",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="exit 1 when the committed reference is stale, write nothing")
    parser.add_argument("--out", type=Path, default=REFERENCE_PATH)
    args = parser.parse_args(argv)
    text = reference_markdown()
    if args.check:
        current = args.out.read_text(encoding="utf-8") if args.out.exists() else ""
        if current != text:
            print(f"{args.out} is stale: run python -m service.config_reference", file=sys.stderr)
            return 1
        return 0
    args.out.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
