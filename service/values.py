"""Frozen dataclasses that are cheap to build: the values a real-time hop makes several of.

A frozen dataclass's generated ``__init__`` sets each field through ``object.__setattr__``
(~0.1 us a field); a hop of the servo stage builds a handful of such values (~30 fields).
``quick_init`` gives a frozen dataclass an ``__init__`` with the same signature, defaults and
factories that fills the instance's ``__dict__`` directly. Everything else (immutability,
equality, hashing, repr, pickling) stays the dataclass's own.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

T = TypeVar("T")

_MISSING = object()  # "argument not given" for a field with a default factory


def quick_init(cls: type[T]) -> type[T]:
    """Replace the ``__init__`` of ``cls``, a frozen dataclass without ``__post_init__``,
    init-only or keyword-only fields, or slots (each would need the generated one)."""
    params = getattr(cls, "__dataclass_params__", None)
    if not (dataclasses.is_dataclass(cls) and params is not None and params.frozen):
        raise TypeError(f"{cls.__name__} is not a frozen dataclass")
    if hasattr(cls, "__post_init__") or hasattr(cls, "__slots__"):
        raise TypeError(f"{cls.__name__} needs the dataclass's own __init__")
    namespace: dict[str, Any] = {"_MISSING": _MISSING}
    arguments, lines = [], []
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        if f.kw_only:
            raise TypeError(f"{cls.__name__}.{f.name}: keyword-only fields are not supported")
        value = f.name
        if f.default_factory is not dataclasses.MISSING:
            namespace[f"_factory_{f.name}"] = f.default_factory
            value = f"_factory_{f.name}()"
            if f.init:
                value = f"{value} if {f.name} is _MISSING else {f.name}"
                arguments.append(f"{f.name}=_MISSING")
        elif not f.init:
            raise TypeError(f"{cls.__name__}.{f.name}: init=False needs a default factory")
        elif f.default is not dataclasses.MISSING:
            namespace[f"_default_{f.name}"] = f.default
            arguments.append(f"{f.name}=_default_{f.name}")
        else:
            arguments.append(f.name)
        lines.append(f"    values[{f.name!r}] = {value}\n")
    source = f"def __init__(self, {', '.join(arguments)}):\n    values = self.__dict__\n"
    exec(source + "".join(lines), namespace)  # as dataclasses does: from the field names only
    init = namespace["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__doc__ = cls.__init__.__doc__
    cls.__init__ = init  # type: ignore[misc]
    return cls
