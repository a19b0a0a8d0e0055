"""Parameter checks shared by every block: an error names the parameter and the allowed range."""

from __future__ import annotations

import math


class ParameterError(ValueError):
    """A block parameter is outside its allowed range."""


def check_range(
    name: str,
    value: float,
    lo: float = -math.inf,
    hi: float = math.inf,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> float:
    """Return ``value`` as float if ``lo <=/< value <=/< hi``, else raise ParameterError."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"parameter '{name}' must be a number, got {value!r}") from None
    below = v <= lo if lo_open else v < lo
    above = v >= hi if hi_open else v > hi
    if math.isnan(v) or below or above:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        raise ParameterError(
            f"parameter '{name}' must be in {left}{lo:g}, {hi:g}{right}, got {value!r}"
        )
    return v


def check_positive(name: str, value: float) -> float:
    """Return ``value`` if it is a finite number > 0."""
    return check_range(name, value, 0.0, math.inf, lo_open=True, hi_open=True)


def check_sample_time(ts: float) -> float:
    """Sample times from 10 us to 1 s are accepted (the seed uses Ts = 0.01 s)."""
    return check_range("ts", ts, 1e-5, 1.0)
