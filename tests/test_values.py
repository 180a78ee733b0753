"""quick_init: the same values as the dataclass's own __init__, still frozen."""

from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest

from service.messages import ControlDiagnostics, Twist2D, VelocityCommand
from service.values import quick_init


@dataclasses.dataclass(frozen=True)
class Plain:
    a: int
    b: float = 2.0
    c: dict = dataclasses.field(default_factory=dict)
    d: list = dataclasses.field(default_factory=list, init=False, compare=False)


Quick = quick_init(dataclasses.make_dataclass(
    "Quick", [("a", int), ("b", float, dataclasses.field(default=2.0)),
              ("c", dict, dataclasses.field(default_factory=dict)),
              ("d", list, dataclasses.field(default_factory=list, init=False, compare=False))],
    frozen=True,
))


@pytest.mark.parametrize(("args", "kwargs"), [((1,), {}), ((1, 3.0), {}), ((1,), {"c": {"x": 1}}),
                                              ((), {"a": 4, "b": 5.0, "c": {}})])
def test_the_same_fields_defaults_and_factories(args, kwargs) -> None:
    plain, quick = Plain(*args, **kwargs), Quick(*args, **kwargs)
    assert vars(quick) == vars(plain)
    assert quick.d == [] and quick.d is not Quick(*args, **kwargs).d  # a fresh factory value


def test_still_frozen_comparable_and_picklable() -> None:
    twist = Twist2D(0.1, 0.2, 0.3, 4.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        twist.linear_x = 1.0  # type: ignore[misc]
    assert twist == Twist2D(0.1, 0.2, 0.3, 4.0) and hash(twist) == hash(Twist2D(0.1, 0.2, 0.3, 4.0))
    assert pickle.loads(pickle.dumps(twist)) == twist
    assert Twist2D(1.0, 2.0, 3.0).stamp == 0.0
    diagnostics = ControlDiagnostics(3, (1.0, 0.5), 2.0, False, True, 1e-5, 0.8)
    command = VelocityCommand(np.zeros(3), np.ones(3), diagnostics)
    again = VelocityCommand(np.zeros(3), np.ones(3), diagnostics)
    assert command.extra == {} and command.extra is not again.extra  # one dict each
    assert repr(diagnostics).startswith("ControlDiagnostics(rank=3, singular_values=(1.0, 0.5)")


def test_refuses_what_needs_the_generated_init() -> None:
    @dataclasses.dataclass(frozen=True)
    class Checked:
        a: int

        def __post_init__(self) -> None:
            pass

    with pytest.raises(TypeError):
        quick_init(Checked)
    with pytest.raises(TypeError):
        quick_init(dataclasses.make_dataclass("Mutable", [("a", int)]))
