"""A push's tau rates, worked out once for all the hops the push completes (``TdoaTracker``)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


class Rates(NamedTuple):
    """A push's tau rates, worked out once for all its hops: the given ones (n,) [s/s]
    (NaN: not known), as float64; u, the known ones or 0, and which are known, as lists."""

    given: FloatArray
    ul: list[float]
    kl: list[bool]
    any_known: bool

    @classmethod
    def of(cls, given: FloatArray) -> Rates:
        values = given.tolist()
        kl = [math.isfinite(v) for v in values]
        ul = [v if k else 0.0 for v, k in zip(values, kl, strict=True)]
        return cls(given, ul, kl, any(kl))
