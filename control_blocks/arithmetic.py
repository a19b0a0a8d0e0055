"""Small signal blocks the chain needs to join the seed's blocks: weighted sum, saturation."""

from __future__ import annotations

from collections.abc import Sequence

from control_blocks.validation import ParameterError, check_range


class WeightedSum:
    """y = sum_i w_i x_i: joins the control-law terms (feedforward, feedback, anti-swing, ...)."""

    outputs = ("y",)

    def __init__(self, weights: Sequence[float]) -> None:
        if not weights:
            raise ParameterError("parameter 'weights' must have at least one entry")
        self.weights = tuple(check_range(f"weights[{i}]", w) for i, w in enumerate(weights))
        self.inputs = tuple(f"x{i}" for i in range(len(self.weights)))

    def reset(self) -> None:
        pass

    def step(self, *xs: float) -> float:
        y = 0.0
        for w, x in zip(self.weights, xs, strict=True):
            y += w * x
        return y


class Saturation:
    """y = clamp(x, lower, upper); the valve command limit at the end of the chain."""

    inputs = ("x",)
    outputs = ("y",)
    tunable = ("lower", "upper")

    def __init__(self, lower: float = -1.0, upper: float = 1.0) -> None:
        self.lower = check_range("lower", lower)
        self.upper = check_range("upper", upper)
        if not self.lower < self.upper:
            raise ParameterError(f"parameter 'lower' ({lower}) must be below 'upper' ({upper})")

    def reset(self) -> None:
        pass

    def step(self, x: float) -> float:
        if x > self.upper:
            return self.upper
        if x < self.lower:
            return self.lower
        return x
