"""A push's tau rates, worked out once for all the hops the push completes (``TdoaTracker``)."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


class Rates:
    """A push's tau rates: the given ones ``given`` (n,) [s/s] (NaN: not known), as float64;
    u, the known ones or 0 (``ul``), and which are known (``kl``), as lists, worked out when
    first asked (the fused hop reads ``given`` only)."""

    __slots__ = ("_lists", "given")

    def __init__(self, given: FloatArray) -> None:
        self.given = given
        self._lists: tuple[list[float], list[bool]] | None = None

    @classmethod
    def of(cls, given: FloatArray) -> Rates:
        return cls(given)

    def _worked_out(self) -> tuple[list[float], list[bool]]:
        if self._lists is None:
            values = self.given.tolist()
            kl = [math.isfinite(v) for v in values]
            ul = [v if k else 0.0 for v, k in zip(values, kl, strict=True)]
            self._lists = ul, kl
        return self._lists

    @property
    def ul(self) -> list[float]:
        return self._worked_out()[0]

    @property
    def kl(self) -> list[bool]:
        return self._worked_out()[1]

    @property
    def any_known(self) -> bool:
        return any(self._worked_out()[1])
