"""A multilayer perceptron with one hidden layer, evaluated in numpy (thesis sec. 2.6, Paper F
sec. 3.6): the deflection estimator's network, loaded from a plain weights file.

Forward propagation with the seed's input and output scaling:

  sx = (x - x_min) (s_max - s_min) / (x_max - x_min) + s_min,  s_min = -1, s_max = 1
                                                      (Eq. 2.129-2.133; Paper F Eq. 30-34)
  h  = tanh(W_h sx + b_h)                             (Eq. 2.134-2.135; Paper F Eq. 35-36)
  y  = f(W_y h + b_y)                                 (Eq. 2.136-2.137; Paper F Eq. 37-38)
  sy = (y - y_min) (s_max - s_min) / (y_max - y_min) + s_min,  y_min = -1, y_max = 1,
       s_min = min(y_training), s_max = max(y_training)   (Eq. 2.138-2.142; Paper F Eq. 39-43)

f is tanh in the seed (Eq. 2.137). A network trained with an identity output layer (what
scikit-learn's MLPRegressor has) says ``output_activation: identity`` and is evaluated so; the
scaling is the seed's either way. x_min / x_max are the training inputs' range: an input
outside it is clamped to it, and ``evaluate`` says so (the caller flags it), because a tanh
network extrapolates without any warning of its own.

The weights file (YAML, written by ``crane deflection train``) is checked whole on load:
every key present, every array of the shape the others imply, every number finite, every
range non-empty; a fault raises ``WeightsError`` naming the key. Only numpy is used here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

ACTIVATIONS = ("tanh", "identity")
KEYS = (
    "inputs",
    "outputs",
    "hidden_activation",
    "output_activation",
    "input_min",
    "input_max",
    "output_min",
    "output_max",
    "w_hidden",
    "b_hidden",
    "w_out",
    "b_out",
)
OPTIONAL_KEYS = ("kind", "training", "note")


class WeightsError(ValueError):
    """A weights mapping that is not a usable network; ``key`` names where it is wrong."""

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        super().__init__(f"{key}: {message}" if key else message)


def _array(data: Mapping[str, Any], key: str, shape: tuple[int, ...]) -> np.ndarray:
    raw = data[key]
    try:
        arr = np.array(raw, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise WeightsError(key, f"expected numbers of shape {shape}, got {raw!r:.80}") from None
    if arr.shape != shape:
        raise WeightsError(key, f"expected shape {shape}, got {arr.shape}")
    bad = np.argwhere(~np.isfinite(arr))
    if len(bad):
        where = "".join(f"[{i}]" for i in bad[0])
        raise WeightsError(f"{key}{where}", f"not a finite number ({arr[tuple(bad[0])]!r})")
    return arr


def _names(data: Mapping[str, Any], key: str) -> tuple[str, ...]:
    raw = data[key]
    if not isinstance(raw, list) or not raw or not all(isinstance(n, str) for n in raw):
        raise WeightsError(key, f"expected a non-empty list of names, got {raw!r:.80}")
    return tuple(raw)


@dataclass(frozen=True)
class MlpNetwork:
    """One hidden layer of tanh units; see the module docstring for the equations."""

    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    input_min: np.ndarray
    input_max: np.ndarray
    output_min: np.ndarray
    output_max: np.ndarray
    w_hidden: np.ndarray  # (hidden, inputs)
    b_hidden: np.ndarray  # (hidden,)
    w_out: np.ndarray  # (outputs, hidden)
    b_out: np.ndarray  # (outputs,)
    output_activation: str = "tanh"

    @property
    def shape(self) -> tuple[int, int, int]:
        """(inputs, hidden, outputs): 3-10-2 for the seed's estimator."""
        return self.w_hidden.shape[1], self.w_hidden.shape[0], self.w_out.shape[0]

    @classmethod
    def from_mapping(cls, data: Any) -> MlpNetwork:
        """Build from a weights mapping (a loaded weights file); raises WeightsError."""
        if not isinstance(data, Mapping):
            raise WeightsError("", f"expected a mapping of the network's keys, got {data!r:.80}")
        missing = [k for k in KEYS if k not in data]
        if missing:
            raise WeightsError(missing[0], f"missing (a weights file has {', '.join(KEYS)})")
        unknown = [k for k in data if k not in KEYS and k not in OPTIONAL_KEYS]
        if unknown:
            raise WeightsError(str(unknown[0]), "unknown key")
        inputs, outputs = _names(data, "inputs"), _names(data, "outputs")
        if data["hidden_activation"] != "tanh":
            raise WeightsError(
                "hidden_activation", f"must be tanh, got {data['hidden_activation']!r}"
            )
        act = data["output_activation"]
        if act not in ACTIVATIONS:
            raise WeightsError("output_activation", f"must be one of {ACTIVATIONS}, got {act!r}")
        n_in, n_out = len(inputs), len(outputs)
        b_hidden = np.array(data["b_hidden"], dtype=object)
        if b_hidden.ndim != 1 or not len(b_hidden):
            raise WeightsError(
                "b_hidden", f"expected a list of numbers, got {data['b_hidden']!r:.80}"
            )
        n_hid = len(b_hidden)
        arrays = {
            "input_min": _array(data, "input_min", (n_in,)),
            "input_max": _array(data, "input_max", (n_in,)),
            "output_min": _array(data, "output_min", (n_out,)),
            "output_max": _array(data, "output_max", (n_out,)),
            "w_hidden": _array(data, "w_hidden", (n_hid, n_in)),
            "b_hidden": _array(data, "b_hidden", (n_hid,)),
            "w_out": _array(data, "w_out", (n_out, n_hid)),
            "b_out": _array(data, "b_out", (n_out,)),
        }
        for lo, hi in (("input_min", "input_max"), ("output_min", "output_max")):
            a, b = arrays[lo], arrays[hi]
            bad = np.flatnonzero(~(b > a))
            if len(bad):
                i = int(bad[0])
                raise WeightsError(f"{hi}[{i}]", f"{b[i]!r} is not above {lo}[{i}] = {a[i]!r}")
        return cls(inputs=inputs, outputs=outputs, output_activation=act, **arrays)

    def to_mapping(self) -> dict[str, Any]:
        """The weights file's keys (plain lists of floats: YAML writes them exactly)."""
        return {
            "kind": "mlp",
            "inputs": list(self.inputs),
            "outputs": list(self.outputs),
            "hidden_activation": "tanh",
            "output_activation": self.output_activation,
            **{
                k: getattr(self, k).tolist()
                for k in KEYS[4:]  # the arrays
            },
        }

    def __post_init__(self) -> None:
        # the scalings as one multiply and add each (Eq. 2.129 and 2.138), computed once
        object.__setattr__(self, "_in_gain", 2.0 / (self.input_max - self.input_min))
        object.__setattr__(self, "_out_gain", 0.5 * (self.output_max - self.output_min))
        # for the loop's one-sample path: the range as floats, an input buffer
        object.__setattr__(self, "_lo", tuple(float(v) for v in self.input_min))
        object.__setattr__(self, "_hi", tuple(float(v) for v in self.input_max))
        object.__setattr__(self, "_x", np.zeros(len(self.input_min)))

    # ---- inference ----
    def predict(self, x: np.ndarray) -> np.ndarray:
        """Outputs for a batch (n, inputs) -> (n, outputs), inputs clamped to the training
        range (tools and tests; the loop calls ``evaluate``)."""
        x = np.clip(np.atleast_2d(np.asarray(x, dtype=float)), self.input_min, self.input_max)
        sx = (x - self.input_min) * self._in_gain - 1.0
        h = np.tanh(sx @ self.w_hidden.T + self.b_hidden)
        y = h @ self.w_out.T + self.b_out
        if self.output_activation == "tanh":
            y = np.tanh(y)
        return (y + 1.0) * self._out_gain + self.output_min

    def evaluate(self, x: Sequence[float]) -> tuple[np.ndarray, bool]:
        """One sample: (outputs, clamped). ``clamped`` is True when an input lay outside the
        training range and was clamped to it (or was not a finite number: then the outputs
        are NaN and the caller must not use them)."""
        v = self._x
        clamped = False
        for i, (xi, lo, hi) in enumerate(zip(x, self._lo, self._hi, strict=True)):
            if not lo <= xi <= hi:  # NaN too
                clamped = True
                xi = lo if xi < lo else hi if xi > hi else xi
            v[i] = xi
        np.subtract(v, self.input_min, out=v)
        np.multiply(v, self._in_gain, out=v)
        np.subtract(v, 1.0, out=v)
        h = np.tanh(self.w_hidden @ v + self.b_hidden)
        y = self.w_out @ h + self.b_out
        if self.output_activation == "tanh":
            np.tanh(y, out=y)
        np.add(y, 1.0, out=y)
        np.multiply(y, self._out_gain, out=y)
        np.add(y, self.output_min, out=y)
        return y, clamped


def finite(values: Sequence[float]) -> bool:
    """True when every value is a finite number (the loop's inputs before the network)."""
    return all(math.isfinite(v) for v in values)
