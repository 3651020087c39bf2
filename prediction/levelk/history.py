"""Helpers of the online predictor's per-vehicle history: quantiles of a short list of speeds with
NumPy's numbers and without its per-call overhead."""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["quantile_linear", "quantile_sorted"]


def quantile_linear(values: Sequence[float], q: float) -> float:
    """``np.quantile(values, q)`` (its default ``"linear"`` method, with NumPy's arithmetic, so the
    same number) for a short list of floats, without NumPy's per-call overhead; NaN if any is NaN."""
    s = sorted(float(v) for v in values)
    if any(v != v for v in s):
        if not 0.0 <= q <= 1.0:
            raise ValueError(f"quantile_linear: need q in [0, 1], got {q!r}")
        return math.nan
    return quantile_sorted(s, q)


def quantile_sorted(s: Sequence[float], q: float) -> float:
    """:func:`quantile_linear` of values already sorted (no NaN)."""
    if not s or not 0.0 <= q <= 1.0:
        raise ValueError(f"quantile_linear: need values and q in [0, 1], got {len(s)} values, q={q!r}")
    n = len(s)
    vi = (n - 1) * q
    if vi >= n - 1:
        return s[-1]
    lo = math.floor(vi)
    a, b = s[lo], s[lo + 1]
    g = vi - lo
    d = b - a
    return b - d * (1.0 - g) if g >= 0.5 else a + d * g
