"""Summary statistics of metric columns, as the project's tables use them
(pure Python; lists, tuples or numpy arrays of numbers).

Missing values are NaN and None: every function skips them. Infinities are
values (a run that never recovered has recovery time inf and ranks last),
except in :func:`mean`, which averages the finite values only. A value that
is not a number (a str, a bool) raises TypeError: a column of strings is
not silently summarised as empty.
"""

from __future__ import annotations

import math
import numbers
from typing import Iterable, List

__all__ = ["finite", "mean", "median", "quantile"]


def _numbers(values: Iterable, what: str) -> List:
    out = []
    for x in values:
        if x is None:
            continue
        if isinstance(x, bool) or not isinstance(x, numbers.Real):
            raise TypeError(f"{what}: {x!r} is not a number")
        if not math.isnan(x):
            out.append(x)
    return out


def finite(values: Iterable) -> List:
    """The finite values (NaN, None and +-inf dropped), in their order."""
    return [x for x in _numbers(values, "finite") if math.isfinite(x)]


def mean(values: Iterable) -> float:
    """Arithmetic mean of the finite values; NaN if there are none."""
    v = finite(values)
    return sum(v) / len(v) if v else float("nan")


def median(values: Iterable) -> float:
    """Median of the values (NaN and None skipped, inf kept): the middle one,
    or the mean of the two middle ones; NaN if there are none."""
    v = sorted(_numbers(values, "median"))
    if not v:
        return float("nan")
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def quantile(values: Iterable, q: float) -> float:
    """Nearest-rank q-quantile (0 <= q <= 1) of the values (NaN and None
    skipped, inf kept): the ceil(q n)-th smallest, the smallest for q = 0;
    NaN if there are none."""
    if not 0.0 <= q <= 1.0:
        raise ValueError(f"quantile: q = {q} must be in [0, 1]")
    v = sorted(_numbers(values, "quantile"))
    if not v:
        return float("nan")
    k = max(0, min(len(v) - 1, int(math.ceil(q * len(v))) - 1))
    return v[k]
